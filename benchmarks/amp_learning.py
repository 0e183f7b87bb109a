"""Does a distributional agent learn alike with its critics' big layers in bf16 (`amp=bf16`)?

Run (from the repository root, with our venv):

    python benchmarks/amp_learning.py [--agent dredq] [--seeds 0 1 2] [--steps 15000]

Per seed, two runs side by side, one process per core: `amp=off` on core 0 and `amp=bf16` on
core 1. Each is the captured update (`compile=true`), profile `small`, UTD 1, on gymnasium's
Pendulum-v1, evaluated every 500 steps (5 deterministic episodes), as in
tests/integration/test_learning.py, but without its early stop. Prints, per seed, the first
evaluation at or above the test's bar (−300), the best one and the mean of the last five.
Run folders: `--out` (default /tmp/amp-learning).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BAR = -300.0


def one_run(agent: str, amp: str, seed: int, steps: int, out: Path) -> None:
    """A single training run, in this process (the child side)."""
    import torch

    from shared.rl.config import TrainConfig, agent_config
    from shared.train.standalone import train

    torch.set_num_threads(1)
    run = TrainConfig(
        env_id="Pendulum-v1",
        steps=steps,
        seed=seed,
        eval_every=500,
        eval_episodes=5,
        checkpoint_every=steps,
        log_every=5_000,
    )
    train(run, agent_config(agent, "small", utd=1, compile=True, amp=amp), out)


def summary(folder: Path) -> dict:
    lines = [json.loads(x) for x in (folder / "metrics.jsonl").read_text().splitlines()]
    curve = [(e["step"], e["return_mean"]) for e in lines if e["kind"] == "eval"]
    return {
        "first": next((s for s, r in curve if r >= BAR), None),
        "best": max(r for _, r in curve),
        "last5": sum(r for _, r in curve[-5:]) / len(curve[-5:]),
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--agent", default="dredq", choices=("dredq", "dsac", "wcsac"))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--steps", type=int, default=15_000)
    parser.add_argument("--out", type=Path, default=Path("/tmp/amp-learning"))
    parser.add_argument("--child", nargs=2, metavar=("AMP", "SEED"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        amp, seed = args.child
        return one_run(args.agent, amp, int(seed), args.steps, args.out / f"{amp}-{seed}")
    cores = sorted(os.sched_getaffinity(0))
    rows = []
    for seed in args.seeds:
        procs = []
        for i, amp in enumerate(("off", "bf16")):
            folder = args.out / f"{amp}-{seed}"
            if folder.exists():
                raise SystemExit(f"{folder} exists: remove it or give another --out")
            cmd = [sys.executable, __file__, "--agent", args.agent, "--steps", str(args.steps)]
            cmd += ["--out", str(args.out), "--child", amp, str(seed)]
            env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=str(REPO))
            core = {cores[i % len(cores)]}
            procs.append(
                subprocess.Popen(cmd, env=env, preexec_fn=lambda c=core: os.sched_setaffinity(0, c))
            )
        if any([p.wait() for p in procs]):  # (a list: wait for both, even if one failed)
            raise SystemExit(f"seed {seed}: a run failed (see its output above)")
        rows.append((seed, summary(args.out / f"off-{seed}"), summary(args.out / f"bf16-{seed}")))
    print(f"\n{args.agent} small, Pendulum-v1, {args.steps} steps; fp32 / bf16")
    print("| seed | first eval ≥ −300 | best eval | mean of the last 5 evals |")
    print("| --- | --- | --- | --- |")
    for seed, a, b in rows:
        print(
            f"| {seed} | {a['first']} / {b['first']} | {a['best']:.1f} / {b['best']:.1f} "
            f"| {a['last5']:.1f} / {b['last5']:.1f} |"
        )


if __name__ == "__main__":
    main()
