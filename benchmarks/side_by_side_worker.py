"""The worker side of benchmarks/side_by_side.py: the JSON-lines protocol both workers speak
(`serve`, `timed`; stdlib only, so that side_by_side_jax.py loads it in the JAX venv too) and
our worker, which this file runs as a script: `python side_by_side_worker.py [--pin CORE]`."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import traceback
from pathlib import Path

OBS_DIM, ACT_DIM, BATCH = 302, 2, 128
REPO = Path(__file__).resolve().parents[1]
PUBLIC_CFG = {"sac": "sac.yaml", "ebsac": "example_based_sac.yaml", "dredq": "dredq.yaml"}


def serve(handlers: dict) -> None:
    """Answer JSON commands from stdin on the original stdout; everything else printed goes to
    stderr (libraries' chatter must not corrupt the protocol)."""
    proto = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    state: dict = {}
    for line in sys.stdin:
        cmd = json.loads(line)
        if cmd["cmd"] == "quit":
            break
        try:
            reply = handlers[cmd["cmd"]](state, cmd)
        except Exception as err:
            traceback.print_exc()
            reply = {"error": f"{type(err).__name__}: {err}"[:300]}
        proto.write(json.dumps(reply) + "\n")


def timed(step, seconds: float, min_reps: int) -> dict:
    """Run `step()` (one update, synchronised) until `seconds` have passed and at least
    `min_reps` updates were made."""
    reps, start = 0, time.perf_counter()
    while reps < min_reps or time.perf_counter() - start < seconds:
        step()
        reps += 1
    return {"reps": reps, "elapsed": time.perf_counter() - start}


def pin(core: int | None) -> None:
    if core is not None:
        os.sched_setaffinity(0, {core})


def tuned_malloc() -> bool:
    """glibc: keep large blocks on the heap, untrimmed (what shared/rl/perf.py does for ours)."""
    import ctypes

    libc = ctypes.CDLL("libc.so.6")
    return libc.mallopt(-4, 0) == 1 and libc.mallopt(-1, 2**31 - 1) == 1


def ours_worker(core: int | None) -> None:
    """Our side: an agent built by `make_agent`, `agent.update(batch)` timed."""
    pin(core)
    sys.path.insert(0, str(REPO))
    import torch

    torch.set_num_threads(1)
    from benchmarks.learner import random_batch
    from shared.rl.agents import make_agent
    from shared.rl.config import agent_config
    from shared.rl.perf import tune_allocator

    def setup(state, cmd):
        start = time.perf_counter()
        tune_allocator(True)  # as benchmarks/learner.py and the trainers do
        cfg = agent_config(
            cmd["agent"],
            cmd["profile"],
            device="cpu",
            compile=cmd["variant"].startswith("compile"),
            amp="bf16" if cmd["variant"].endswith("bf16") else "off",
        )
        agent = make_agent(cfg, OBS_DIM, ACT_DIM, seed=0)
        batch = random_batch(torch.device("cpu"))
        kwargs = {"examples": batch.obs.clone()} if cmd["agent"] == "ebsac" else {}
        for _ in range(3 if cfg.compile else 1):  # compile / warm caches
            agent.update(batch, **kwargs)
        state.update(step=lambda: agent.update(batch, **kwargs))
        numels = {
            net: sorted(p.numel() for p in agent.nets[net].parameters())
            for net in ("actor", "critic")
        }
        return {
            "setup_s": time.perf_counter() - start,
            "config": cfg.model_dump(mode="json"),
            "numels": numels,
            "versions": f"torch {torch.__version__}, threads {torch.get_num_threads()}",
        }

    def run(state, cmd):
        return timed(state["step"], cmd["seconds"], cmd["min_reps"])

    serve({"setup": setup, "time": run})


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description="our side of benchmarks/side_by_side.py")
    parser.add_argument("--pin", type=int, default=None, help="pin to this core")
    parser.add_argument("--jax-tuned-malloc", action="store_true", help=argparse.SUPPRESS)
    # not this folder's modules (transport.py, services.py, …) as top-level names
    here = Path(__file__).resolve().parent
    sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != here]
    ours_worker(parser.parse_args().pin)
