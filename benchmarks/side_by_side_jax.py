"""The JAX side of benchmarks/side_by_side.py: a worker process, run by the JAX venv's interpreter,
that builds one public agent (github.com/tgottwald/srrl: `src/SAC.py`, `src/ExampleBasedSAC.py`,
`src/DREDQ.py`) from the public `cfg/*.yaml` with our sizes and times its jitted `_train_step`.
The driver (side_by_side.py) starts it as `python side_by_side_jax.py --jax-repo DIR [--pin C]
[--jax-tuned-malloc]` and talks JSON lines with it; see the driver's docstring for what is timed.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import time
from pathlib import Path

_spec = importlib.util.spec_from_file_location(
    "side_by_side_worker", Path(__file__).resolve().parent / "side_by_side_worker.py"
)
_driver = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_driver)  # the protocol, stdlib only: safe in the JAX venv
serve, timed, pin, tuned_malloc = _driver.serve, _driver.timed, _driver.pin, _driver.tuned_malloc
OBS_DIM, ACT_DIM, BATCH, PUBLIC_CFG = (
    _driver.OBS_DIM,
    _driver.ACT_DIM,
    _driver.BATCH,
    _driver.PUBLIC_CFG,
)


def _stub_public_imports(repo: Path) -> None:
    """No-op stand-ins for what the public agents import only to log and plot."""
    import types

    class SummaryWriter:
        def __init__(self, *args, **kwargs):
            pass

        def __getattr__(self, name):
            return lambda *args, **kwargs: None

    mods = {name: types.ModuleType(name) for name in ("torch", "torch.utils", "tqdm")}
    board = types.ModuleType("torch.utils.tensorboard")
    board.SummaryWriter = SummaryWriter
    mods["torch"].utils = mods["torch.utils"]
    mods["torch.utils"].tensorboard = board
    mods["torch.utils.tensorboard"] = board
    mods["tqdm"].tqdm = lambda iterable, **kwargs: iterable
    for name, mod in mods.items():
        sys.modules.setdefault(name, mod)
    sys.path.insert(0, str(repo))
    import src  # the public package (an empty __init__)

    logging_util = types.ModuleType("src.logging_util")
    logging_util.prefix_string = lambda s: "" if s is None else str(s)  # BaseAgent's run name
    src.logging_util = sys.modules["src.logging_util"] = logging_util


class _Widths:
    """The public module file's `nn` (flax.linen) with `nn.Dense(256, …)` (positional width)
    built at our width: the public networks hard-code 256."""

    def __init__(self, linen, mapping: dict[int, int]):
        self._linen, self._mapping = linen, mapping

    def __getattr__(self, name):
        return getattr(self._linen, name)

    def Dense(self, *args, **kwargs):  # flax.linen's name
        if args and args[0] in self._mapping:
            args = (self._mapping[args[0]], *args[1:])
        return self._linen.Dense(*args, **kwargs)


def _set_public_widths(agent: str, ours: dict) -> None:
    import flax.linen as linen
    import src.ActorNetwork as actor_net
    import src.CriticNetwork as critic_net
    import src.DistributionalCriticNetwork as dist_net

    hidden = tuple(ours["hidden"])
    if len(hidden) != 2 or hidden[0] != hidden[1]:
        raise NotImplementedError(f"the public MLPs have two equal hidden layers, not {hidden}")
    if hidden[0] != 256:
        actor_net.nn = _Widths(linen, {256: hidden[0]})
        critic_net.nn = _Widths(linen, {256: hidden[0]})
    if agent == "dredq":
        first, merge = ours["critic_hidden"], ours["merge_hidden"]
        if first != 256:
            if ours["embedding_dim"] == 256:
                raise NotImplementedError("critic_hidden ≠ 256 with embedding 256")
            original = dist_net.PyTorchDense

            def pytorch_dense(features, *args, **kwargs):  # IQN's first layer: PyTorchDense(256)
                return original(first if features == 256 else features, *args, **kwargs)

            dist_net.PyTorchDense = pytorch_dense
        if merge != 256:  # the merge layer nn.Dense(256, …); PyTorchDense passes features=
            dist_net.nn = _Widths(linen, {256: merge})


def _public_config(repo: Path, agent: str, ours: dict, rnd: bool):
    """The public cfg/*.yaml with our sizes and hyper-parameters; and what could not match."""
    from omegaconf import OmegaConf

    cfg = OmegaConf.load(repo / "cfg" / PUBLIC_CFG[agent])
    n, m = ours["n_critics"], ours["target_subset"]
    values = {
        "seed": 0,
        "experiment_meta.track": False,
        "batch_size": ours["batch_size"],
        "update_to_data_ratio": 1,
        "gamma": ours["gamma"],
        "actor.policy_lr": ours["actor_lr"],
        "critic.q_lr": ours["critic_lr"],
        "critic.tau": ours["tau"],
        "critic.ensemble_size": n,
        "critic.ensemble_sample_size": m,
        "entropy_coeff": "auto" if ours["autotune_alpha"] else ours["init_alpha"],
    }
    if agent == "ebsac":
        values["critic.success_target_scaling"] = ours["success_target"]
        values["rnd.beta"] = cfg.rnd.beta if rnd else 0.0
    if agent == "dredq":
        values["critic.num_iota_samples"] = ours["n_quantiles"]
        values["critic.embedding_dim"] = ours["embedding_dim"]
        values["critic.quantile_huber_loss_kappa"] = ours["kappa"]
        values["confidence_level"] = ours["risk_param"]
    for key, value in values.items():
        OmegaConf.update(cfg, key, value, force_add=True)
    # What the public code fixes and ours makes a field: report where they differ.
    fixed = {
        "optimizer": "adabelief",
        "alpha_optimizer": "adam",
        "init": "public",
        "actor_reduce": "mean" if n > 2 or m > 2 else "min",
        "alpha_lr": ours["critic_lr"],
        "log_std_min": -5.0,
        "log_std_max": 2.0,
    }
    if agent in ("sac", "ebsac"):
        fixed.update(td_loss="huber", huber_delta=1.0)
    if agent == "ebsac":
        fixed["violation_value"] = -1.0
    if agent == "dredq":
        fixed.update(
            risk_measure="cvar",
            n_target_quantiles=ours["n_quantiles"],
            n_actor_quantiles=ours["n_quantiles"],
        )
    differ = [f"{k}: ours {ours[k]!r}, public {v!r}" for k, v in fixed.items() if ours[k] != v]
    if rnd and agent == "ebsac":
        differ.append("RND bonus on (public only)")
    return cfg, differ


def jax_worker(args) -> None:
    pin(args.pin)
    if args.jax_tuned_malloc:
        tuned_malloc()
    import flax
    import gymnasium as gym
    import jax
    import jax.numpy as jnp
    import jaxlib
    import numpy as np
    import optax

    repo = Path(args.jax_repo).resolve()
    _stub_public_imports(repo)  # after the libraries: none of them may see the stand-ins

    class Env:  # what the agents' __init__ reads of an environment
        observation_space = gym.spaces.Box(-1.0, 1.0, (OBS_DIM,), np.float32, seed=0)
        action_space = gym.spaces.Box(-1.0, 1.0, (ACT_DIM,), np.float32, seed=0)

        def get_success_examples(self, mode):
            return self.observation_space.sample()

    def batch_arrays(rng, extra: bool):
        obs = rng.uniform(-1, 1, (BATCH, OBS_DIM)).astype(np.float32)
        act = rng.uniform(-1, 1, (BATCH, ACT_DIM)).astype(np.float32)
        rew = (rng.uniform(0, 1, BATCH) * 0.05).astype(np.float32)
        next_obs = rng.uniform(-1, 1, (BATCH, OBS_DIM)).astype(np.float32)
        done = (rng.uniform(0, 1, BATCH) < 0.01).astype(np.float32)
        arrays = (obs, act, rew, np.zeros(BATCH, np.float32), next_obs, done)
        return tuple(jnp.asarray(a) for a in (arrays if extra else arrays[:3] + arrays[4:]))

    def setup(state, cmd):
        start = time.perf_counter()
        agent, ours, utd = cmd["agent"], cmd["ours_config"], cmd["utd"]
        _set_public_widths(agent, ours)
        cfg, differ = _public_config(repo, agent, ours, cmd["rnd"])
        env = Env()
        rng = np.random.default_rng(0)
        if agent == "sac":
            from src.SAC import SAC, _train_step

            algo = SAC(cfg, env, env)
            batches = [batch_arrays(rng, False) for _ in range(utd)]
            extra = ()
        elif agent == "ebsac":
            from src.ExampleBasedSAC import ExampleBasedSAC, _train_step

            algo = ExampleBasedSAC(cfg, env, env)
            batches = [batch_arrays(rng, True) for _ in range(utd)]
            examples = [batch_arrays(rng, False) for _ in range(utd)]
            extra = (algo.rnd,)
        elif agent == "dredq":
            from src.DREDQ import DREDQ, _train_step

            algo = DREDQ(cfg, env, env)
            batches = [batch_arrays(rng, False) for _ in range(utd)]
            extra = ()
        else:
            raise ValueError(f"no public agent for {agent!r}")
        split = jax.jit(lambda k: jax.random.split(k))
        s = {"key": jax.random.PRNGKey(0), "nets": (algo.actor, algo.critic, algo.alpha)}

        def step():
            s["key"], key = split(s["key"])
            tail = (batches, examples) if agent == "ebsac" else (batches,)
            out = _train_step(key, *s["nets"], *extra, *tail)
            s["nets"] = out[:3]
            jax.block_until_ready(out)

        for _ in range(3):  # the first call compiles
            step()
        state.update(step=step, utd=utd)
        leaves = jax.tree_util.tree_leaves
        numels = {
            "actor": sorted(int(x.size) for x in leaves(algo.actor.params)),
            "critic": sorted(int(x.size) for x in leaves(algo.critic.params)),
        }
        versions = (
            f"jax {jax.__version__}, jaxlib {jaxlib.__version__}, flax {flax.__version__}, "
            f"optax {optax.__version__}, numpy {np.__version__}"
        )
        return {
            "setup_s": time.perf_counter() - start,
            "numels": numels,
            "differ": differ,
            "versions": versions,
        }

    def run(state, cmd):
        out = timed(state["step"], cmd["seconds"], cmd["min_reps"])
        out["reps"] *= state["utd"]  # updates, not calls
        return out

    serve({"setup": setup, "time": run})


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--jax-repo", type=Path, required=True)
    parser.add_argument("--pin", type=int, default=None)
    parser.add_argument("--jax-tuned-malloc", action="store_true")
    args = parser.parse_args()
    here = Path(__file__).resolve().parent  # not this folder's modules as top-level names
    sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != here]
    jax_worker(args)


if __name__ == "__main__":
    main()
