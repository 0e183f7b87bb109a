"""Post-training heat maps, as the public code draws them: the forward (and reset) agent's
deterministic return from each start pose of a grid over the corridor, from a run folder's
latest checkpoint (`srrl plot heatmap DIR`).

The reset agent's "return" is the sparse reset reward summed over its episode (−1 on a
violation, 0.05 per step inside T): EBSAC has no reward of its own, and this one reads the same
for EBSAC and LNT."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)


def _agents(run_dir: Path):
    """(run fields, {role: agent}) from the folder's config.yaml and latest checkpoint."""
    from shared.rl import run_files as files
    from shared.rl.agents import make_agent
    from shared.rl.trainer import make_env, space_dims
    from shared.srrl.run import read_srrl_config

    from .runs import run_kind

    state = files.load_checkpoint(run_dir)
    if run_kind(run_dir) == "srrl":
        run, forward, reset = read_srrl_config(run_dir / files.CONFIG_FILE)
        configs, weights = {"forward": forward, "reset": reset}, state["agent"]
    else:
        run, agent = files.read_config(run_dir / files.CONFIG_FILE)
        configs, weights = {"forward": agent}, {"forward": state["agent"]}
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


def episode_return(env, agent, pose, bay_x: float, steps: int, role: str) -> float:
    """One deterministic episode from `pose`: the task return (forward) or the sparse reset
    return (reset)."""
    obs, _ = env.reset(options={"pose": list(pose), "bay_x": bay_x})
    total = 0.0
    for _ in range(steps):
        a = agent.act(np.asarray(obs, np.float32).reshape(-1), deterministic=True)
        obs, reward, terminated, _, info = env.step(a)
        if role == "forward":
            total += float(reward)
        else:
            total += -1.0 if terminated else 0.05 * float(info["in_reset_set"])
        if terminated:
            break
    return total


def heatmaps(
    run_dir: Path,
    out: Path | None = None,
    nx: int = 12,
    ny: int = 5,
    bay_x: float = -10.0,
    steps: int | None = None,
) -> Path:
    """Write the PNG (default run_dir/heatmap.png): one panel per agent, return per start pose
    on an nx × ny grid of the corridor (θ = 0, v = 0), the bay's left edge at `bay_x`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from shared.env import ChargingBayEnv
    from shared.env.config import make_config

    run_dir = Path(run_dir)
    run, agents = _agents(run_dir)
    kwargs = {k: v for k, v in (run.get("env_kwargs") or {}).items() if k != "step_limit"}
    cfg = make_config(kwargs.pop("preset", "paper"), **kwargs, step_limit=None)
    env = ChargingBayEnv(config=cfg)
    margin = cfg.platform_length / 2 + 0.3  # start poses clear of the walls and the ends
    xs = np.linspace(cfg.corridor_x_min + margin, cfg.corridor_x_max - margin, nx)
    half = cfg.corridor_half_width - cfg.platform_width / 2 - 0.3
    ys = np.linspace(-half, half, ny)
    limits = {
        "forward": run.get("forward_step_limit", 300),
        "reset": run.get("reset_step_limit", 300),
    }
    fig, axes = plt.subplots(len(agents), 1, figsize=(10, 2.2 * len(agents) + 0.6), dpi=110)
    for ax, (role, agent) in zip(np.atleast_1d(axes), agents.items(), strict=True):
        n = steps or limits[role]
        grid = np.array(
            [[episode_return(env, agent, (x, y, 0.0), bay_x, n, role) for x in xs] for y in ys]
        )
        im = ax.imshow(
            grid,
            origin="lower",
            aspect="auto",
            cmap="viridis",
            extent=(xs[0], xs[-1], ys[0], ys[-1]),
        )
        ax.axvspan(bay_x, bay_x + cfg.bay_width, color="white", alpha=0.15, lw=0)
        fig.colorbar(im, ax=ax, label="return")
        ax.set_title(f"{role} agent: return from each start pose (θ = 0; bay at x = {bay_x:g}…)")
        ax.set_ylabel("y [m]")
    np.atleast_1d(axes)[-1].set_xlabel("x [m]")
    fig.tight_layout()
    out = run_dir / "heatmap.png" if out is None else Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out
