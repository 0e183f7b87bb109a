"""The learners' updates/s before and after a change, in one run on one core (issue 21's table).

Run (from the repository root, with our venv):

    python benchmarks/before_after.py [--before 53f168a] [--after TREE_OR_REV] [--rounds 3]
        [--profiles small paper] [--agents sac ebsac dredq] [--before-variants fp32]
        [--after-variants compile-mkl compile] [--seconds 4] [--core 0]

`--before` (and `--after`) is a git revision, checked out into a temporary worktree that is
removed at the end, or a directory holding another checkout; each side runs its own
`benchmarks/learner.py --threads 1` with its tree first on PYTHONPATH (the venv is this one's).
The after side is this tree as it is, uncommitted changes included, unless `--after` names
another. Each round runs, per profile, the before side and then the after side, pinned to
`--core` with OMP_NUM_THREADS=1, so a VM whose speed drifts from minute to minute slows both
alike; machines here are shared, so compare only ratios measured in one such run. Prints each
side's updates/s in every round and the last after-variant / first before-variant per round.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
from collections import defaultdict
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

HERE = Path(__file__).resolve().parent.parent
# a learner.py result line: agent, variant, updates/s, GFLOP/update, GFLOP/s, % of the peak
ROW = re.compile(r"^(\w+)\s+(\S+)\s+([\d.]+)\s+([\d.]+)\s+([\d.]+)\s+(\d+)%$")

# (profile, side, agent, variant) → {round: updates/s}; a round that failed for one is missing
Rates = dict[tuple[str, str, str, str], dict[int, float]]


def parse(output: str) -> tuple[dict[tuple[str, str], float], list[str]]:
    """learner.py's table as {(agent, variant): updates/s}, and its peak and failure lines."""
    rates, notes = {}, []
    for line in output.splitlines():
        m = ROW.match(line.strip())
        if m:
            rates[(m.group(1), m.group(2))] = float(m.group(3))
        elif line.startswith("matmul peak") or " failed: " in line:
            notes.append(line.strip())
    return rates, notes


@contextmanager
def tree(spec: str | None) -> Iterator[Path]:
    """This checkout (None), a directory, or a revision checked out in a temporary worktree."""
    if spec is None:
        yield HERE
        return
    if Path(spec).is_dir():
        yield Path(spec).resolve()
        return
    rev = subprocess.run(["git", "-C", str(HERE), "rev-parse", "--verify", f"{spec}^{{commit}}"],
                         capture_output=True, text=True)  # fmt: skip
    if rev.returncode != 0:
        raise SystemExit(f"--before/--after {spec!r}: neither a directory nor a git revision")
    folder = Path(tempfile.mkdtemp(prefix="srrl-before-after-")) / "tree"
    subprocess.run(["git", "-C", str(HERE), "worktree", "add", "--detach", "-q", str(folder),
                    rev.stdout.strip()], check=True)  # fmt: skip
    try:
        yield folder
    finally:
        subprocess.run(["git", "-C", str(HERE), "worktree", "remove", "--force", str(folder)])
        shutil.rmtree(folder.parent, ignore_errors=True)


def run_side(root: Path, profile: str, agents, variants, seconds: float, core: int | None) -> str:
    env = dict(os.environ, PYTHONPATH=str(root), OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    cmd = [sys.executable, str(root / "benchmarks" / "learner.py"), "--threads", "1",
           "--seconds", str(seconds), "--profile", profile, "--agents", *agents,
           "--variants", *variants]  # fmt: skip
    pin = None if core is None else (lambda: os.sched_setaffinity(0, {core}))
    done = subprocess.run(cmd, cwd=root, env=env, capture_output=True, text=True, preexec_fn=pin)
    if done.returncode != 0:
        raise SystemExit(f"learner.py in {root} failed:\n{done.stdout}\n{done.stderr[-2000:]}")
    return done.stdout


def table(rates: Rates, profiles, agents, before_variant: str, after_variants) -> list[str]:
    """One row per profile and agent: each side's rounds, then after/before for each round both
    sides measured (a round one of them failed in is left out of the ratios, not misaligned)."""
    lines = ["| sizes | agent | before " + before_variant + " | "
             + " | ".join(f"after {v}" for v in after_variants)
             + f" | after {after_variants[-1]} / before (median) |",
             "| --- | --- | --- |" + " --- |" * (len(after_variants) + 1)]  # fmt: skip
    for profile in profiles:
        for agent in agents:
            before = rates.get((profile, "before", agent, before_variant), {})
            after = {v: rates.get((profile, "after", agent, v), {}) for v in after_variants}
            last = after[after_variants[-1]]
            both = sorted(before.keys() & last.keys())
            if not both:
                lines.append(f"| {profile} | {agent} | (no result: see the failures above) |")
                continue
            ratios = [last[r] / before[r] for r in both]
            cells = [" / ".join(f"{before[r]:.3g}" for r in sorted(before))]
            cells += [" / ".join(f"{x[r]:.3g}" for r in sorted(x)) for x in after.values()]
            cells.append(" / ".join(f"{r:.2f}" for r in ratios)
                         + f" ({statistics.median(ratios):.2f})")  # fmt: skip
            lines.append(f"| {profile} | {agent} | " + " | ".join(cells) + " |")
    return lines


def main() -> None:
    raw = argparse.RawDescriptionHelpFormatter
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=raw)
    parser.add_argument("--before", default="53f168a", help="revision or directory (53f168a: "
                        "the code issue 21 was filed against)")  # fmt: skip
    parser.add_argument("--after", default=None, help="revision or directory (default: this tree)")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--profiles", nargs="+", default=["small", "paper"])
    parser.add_argument("--agents", nargs="+", default=["sac", "ebsac", "dredq"])
    parser.add_argument("--before-variants", nargs="+", default=["fp32"])
    parser.add_argument("--after-variants", nargs="+", default=["compile-mkl", "compile"])
    parser.add_argument("--seconds", type=float, default=4.0, help="timing per agent and variant")
    parser.add_argument("--core", type=int, default=0, help="CPU to pin to (-1: no pinning)")
    args = parser.parse_args()
    if args.rounds < 1:
        parser.error("--rounds must be at least 1")
    core = None if args.core < 0 else args.core
    rates: Rates = defaultdict(dict)
    with tree(args.before) as before_root, tree(args.after) as after_root:
        sides = (("before", before_root, args.before_variants),
                 ("after", after_root, args.after_variants))  # fmt: skip
        print(f"before: {before_root}\nafter: {after_root}")
        for r in range(1, args.rounds + 1):
            for profile in args.profiles:
                for side, root, variants in sides:
                    out = run_side(root, profile, args.agents, variants, args.seconds, core)
                    got, notes = parse(out)
                    print(f"round {r} {profile} {side}: " + "; ".join(notes), flush=True)
                    for (agent, variant), rate in got.items():
                        rates[(profile, side, agent, variant)][r] = rate
    print()
    print("\n".join(table(rates, args.profiles, args.agents, args.before_variants[0],
                          args.after_variants)))  # fmt: skip


if __name__ == "__main__":
    main()
