"""Post-training heat maps, as the public code draws them (`train_jax_srrl.py`,
`final_evaluation`), from a run folder's latest checkpoint (`srrl plot heatmap DIR`).

A grid of start poses over the corridor (x = −22, −21, …, 22 m; y = −1, 0, 1 m; θ ~ U(±10°)
from a seeded generator): from each, the forward agent drives one deterministic episode (its
step limit, or a violation); then, with no env call (a soft reset), the reset agent drives from
where the forward agent stopped until a violation, its step limit, or T. The forward panel
shows the forward return at each start pose (colour range −1…15, as the public code); the reset
panel shows the reset return at each reset start pose (the forward episode's end), summed with
the run's own reset reward (`reset_reward`: sparse, or dense towards its target), for EBSAC and
LNT alike. T is drawn on both. A forward episode that ends in a violation has no reset episode.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger(__name__)

X_RANGE, Y_RANGE = (-22.0, 22.0), (-1.0, 1.0)  # the public grid: arange(-22, 23), arange(-1, 2)
THETA_MAX = math.radians(10)  # θ ~ U(±10°) per start pose
FORWARD_RANGE = (-1.0, 15.0)  # the public code's colour range


BAY = "srrl/ChargingBay-v0"


def _agents(run_dir: Path):
    """(run fields, {role: agent}) from the folder's config.yaml and latest checkpoint."""
    from shared.config import files
    from shared.rl.agents import make_agent
    from shared.rl.envs import make_env, space_dims
    from shared.storage.run_folder import RunFolder

    from .runs import run_kind

    config = RunFolder(run_dir).config
    if not config.is_file():
        raise ValueError(f"{run_dir} has no config.yaml: the heat map needs a run folder")
    srrl = run_kind(run_dir) == "srrl"
    if srrl:
        run, forward, reset = files.read_srrl_config(config)
        configs = {"forward": forward, "reset": reset}
    else:
        run, agent = files.read_config(config)
        configs = {"forward": agent}
    if run.get("env_id") != BAY:
        raise ValueError(
            f"{run_dir} is a run on {run.get('env_id')}: the heat map needs a {BAY} run"
        )
    weights = _weights(Path(run_dir), srrl)
    env = make_env(run["env_id"], run.get("env_kwargs") or {})
    obs_dim, act_dim, _ = space_dims(env)
    agents = {}
    for role, cfg in configs.items():
        if cfg is None or role not in weights:
            continue
        agent = make_agent(cfg.model_copy(update={"device": "cpu"}), obs_dim, act_dim, 0)
        agent.load_state_dict(weights[role])
        agents[role] = agent
    return run, agents


def _weights(run_dir: Path, srrl: bool) -> dict[str, Any]:
    """{role: agent weights}: from the trainer's checkpoint (`srrl train`), or from the learners'
    (`srrl up`: RUN/checkpoints/learner-<role>.ckpt)."""
    from shared.storage import checkpoint
    from shared.storage.run_folder import RunFolder

    folder = RunFolder(run_dir)
    if folder.latest.exists() or folder.step_checkpoints():
        state, _ = checkpoint.load_trainer(run_dir)  # CheckpointError (a ValueError) names it
        return state["agent"] if srrl else {"forward": state["agent"]}
    learners = {r: folder.learner_checkpoint(r) for r in ("forward", "reset")}
    if srrl and learners["forward"].exists():
        return {
            r: checkpoint.load(p, "learner")["agent"] for r, p in learners.items() if p.exists()
        }
    raise ValueError(
        f"{run_dir} has no checkpoint: the heat map needs a run folder of srrl train "
        f"({folder.latest}) or of srrl up ({learners['forward']})"
    )


def reset_reward_of(run: dict[str, Any]):
    """The run's reset reward as a function of (violation, info), as the loop pays LNT."""
    from shared.srrl.config import SRRLRunConfig
    from shared.srrl.lnt import reset_reward_fn

    fields = {k: v for k, v in run.items() if k in SRRLRunConfig.model_fields}
    fields["steps"] = max(1, int(fields.get("steps", 1)))
    return reset_reward_fn(SRRLRunConfig(**fields))


def episodes(envs, agent, obs, steps: int, reset_reward=None):
    """Deterministic episodes of every env at once (one batched action per step): (returns,
    last obs, last infos, violated). Forward (`reset_reward` None): the env's reward until a
    violation or `steps`; reset: `reset_reward` summed until a violation, `steps` or T."""
    n = len(envs)
    totals, violated, active = np.zeros(n), np.zeros(n, bool), np.ones(n, bool)
    obs, infos = list(obs), [{} for _ in range(n)]
    for _ in range(steps):
        idx = np.flatnonzero(active)
        if not idx.size:
            break
        batch = np.stack([np.asarray(obs[i], np.float32).reshape(-1) for i in idx])
        actions = agent.act(batch, deterministic=True)
        for a, i in zip(actions, idx, strict=True):
            obs[i], reward, terminated, _, infos[i] = envs[i].step(a)
            violated[i] = bool(terminated)
            r = float(reward) if reset_reward is None else reset_reward(violated[i], infos[i])
            totals[i] += r
            if violated[i] or (reset_reward is not None and infos[i]["in_reset_set"]):
                active[i] = False
    return totals, obs, infos, violated


def grid_values(make_env, agents, run, nx: int, ny: int, bay_x: float, steps, seed: int):
    """Per start pose (x, y, θ): the forward return (ny × nx); per reset start: (x, y, return)."""
    xs, ys = np.linspace(*X_RANGE, nx), np.linspace(*Y_RANGE, ny)
    rng = np.random.default_rng(seed)
    limits = {r: run.get(f"{r}_step_limit", 300) for r in ("forward", "reset")}
    poses = [
        (float(x), float(y), float(rng.uniform(-THETA_MAX, THETA_MAX))) for x in xs for y in ys
    ]
    envs = [make_env() for _ in poses]
    obs = [
        env.reset(options={"pose": list(p), "bay_x": bay_x})[0]
        for env, p in zip(envs, poses, strict=True)
    ]
    forward, obs, infos, violated = episodes(
        envs, agents["forward"], obs, steps or limits["forward"]
    )
    resets: list[tuple[float, float, float]] = []
    if "reset" in agents:
        keep = np.flatnonzero(~violated)  # a violation ends the run there: no reset episode
        starts = [np.asarray(infos[i]["pose"])[:2] for i in keep]
        values, *_ = episodes(
            [envs[i] for i in keep],
            agents["reset"],
            [obs[i] for i in keep],
            steps or limits["reset"],
            reset_reward_of(run),
        )
        resets = [(float(p[0]), float(p[1]), float(v)) for p, v in zip(starts, values, strict=True)]
    return xs, ys, forward.reshape(nx, ny).T, resets


def heatmaps(
    run_dir: Path,
    out: Path | None = None,
    nx: int = 45,
    ny: int = 3,
    bay_x: float = -10.0,
    steps: int | None = None,
    seed: int = 0,
) -> Path:
    """Write the PNG (default run_dir/heatmap.png): the forward panel over the nx × ny grid,
    the reset panel at the reset start poses; the bay's left edge at `bay_x`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    from shared.env import ChargingBayEnv
    from shared.env.config import make_config

    run_dir = Path(run_dir)
    run, agents = _agents(run_dir)
    kwargs = {k: v for k, v in (run.get("env_kwargs") or {}).items() if k != "step_limit"}
    cfg = make_config(kwargs.pop("preset", "paper"), **kwargs, step_limit=None)
    xs, ys, forward, resets = grid_values(
        lambda: ChargingBayEnv(config=cfg), agents, run, nx, ny, bay_x, steps, seed
    )
    lo, hi = cfg.reset_x_offsets
    fig, axes = plt.subplots(len(agents), 1, figsize=(10, 2.4 * len(agents) + 0.6), dpi=110)
    axes = np.atleast_1d(axes)
    dx, dy = (xs[1] - xs[0] if nx > 1 else 1.0) / 2, (ys[1] - ys[0] if ny > 1 else 1.0) / 2
    im = axes[0].imshow(
        forward,
        origin="lower",
        aspect="auto",
        cmap="viridis",
        vmin=FORWARD_RANGE[0],
        vmax=FORWARD_RANGE[1],
        extent=(xs[0] - dx, xs[-1] + dx, ys[0] - dy, ys[-1] + dy),
    )
    fig.colorbar(im, ax=axes[0], label="forward return")
    axes[0].set_title(f"forward agent: return from each start pose (θ ~ U(±10°); bay at {bay_x:g})")
    if len(axes) > 1:
        ax = axes[1]
        if resets:
            rx, ry, rv = (np.array(c) for c in zip(*resets, strict=True))
            sc = ax.scatter(rx, ry, c=rv, cmap="viridis", vmin=-1.0, vmax=max(0.05, rv.max()))
            fig.colorbar(sc, ax=ax, label=f"reset return ({run.get('reset_reward', 'sparse')})")
        ax.set_xlim(axes[0].get_xlim())
        ax.set_ylim(
            min(ys[0] - dy, -cfg.reset_y_max - 0.2), max(ys[-1] + dy, cfg.reset_y_max + 0.2)
        )
        ax.set_title(f"reset agent: return from each reset start (n = {len(resets)})")
    for ax in axes:
        ax.add_patch(
            Rectangle(
                (bay_x + lo, -cfg.reset_y_max),
                hi - lo,
                2 * cfg.reset_y_max,
                fill=False,
                ec="white" if ax is axes[0] else "black",
                ls="--",
                label="T",
            )
        )
        ax.set_ylabel("y [m]")
    axes[-1].set_xlabel("x [m]")
    fig.tight_layout()
    out = run_dir / "heatmap.png" if out is None else Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out
