"""The system as services against the in-process trainer, on this machine.

Run: `python benchmarks/services.py [--steps 1000] [--realtime-steps 10000]
     [--only lockstep|realtime] [--no-breakdown] [--work DIR] [--idle-wait S]`.

lockstep: the same run (`--profile small --seed 0`, N steps) in-process (`srrl train --framework
    srrl`) and as services (`srrl up --pacing lockstep`), one after the other. Steps/s over the
    control loop alone: from the first step to step N, timed by the run's own TensorBoard speed
    scalars (both write them per `log_every` steps, with a wall time): the loop starts where the
    first interval of `perf/steps_per_s` begins (the metrics writer is made just after the robot's
    start) and ends at the progress line of the last logged step. Excluded: process start-up
    (imports, envs, agents, S*; for the services also the Zenoh sessions and the wait for every
    service), the in-process trainer's final eval and checkpoint (past 1000 steps both are moved
    to step N with `--set eval_every/checkpoint_every=N`, so none falls inside the loop), and
    shutdown. Wall time with all of it is shown too. The goal is services/in-process ≥ 0.7.
    Where the rest goes (unless --no-breakdown): (i) a profiled in-process run (its backend calls
    timed) and a services run with a passive bus tap (a Zenoh peer that timestamps every command,
    observation and weights message) split each executed step into the robot step, the updates
    (through the weights going out) and the rest (act/score, the machine, the metrics), per step
    the tap saw (it joins the mesh a moment after the start: the first steps may be missed);
    (ii) the same pair with both warm-ups longer than the run (no updates: pure messaging per step),
    divided by the bus round trips per step counted from the counters and the actors' logs.
realtime: `srrl up --pacing realtime` for M steps at 1/dt = 20 Hz with both learners training on
    the same cores; the robot's obs→command latency and deadman count (sim-r0.json), the achieved
    control rate, the learners' updates/s, and /api/status polled every few seconds (the
    supervisor-side latency, the forward policy lag).

Every run also reports the CPU the rest of the machine used meanwhile (busy cores outside this
benchmark's processes): timings taken while something else runs on the 2 cores are not clean, so
each run first waits (up to --idle-wait seconds) for the machine to be idle.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import tempfile
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repo (run as a script)

from benchmarks.service_procs import IDLE
from benchmarks.service_report import (
    machine_line,
    print_lockstep,
    print_problems,
    print_realtime,
)
from benchmarks.service_runs import UP_FLAGS, profiled_train, run_inprocess, run_services

NO_WARMUP_END = 10**9  # warm-ups longer than any run: no updates at all


# --- main ----------------------------------------------------------------------------------------
def lockstep(work: Path, steps: int, breakdown: bool, pairs: int) -> dict[str, dict[str, Any]]:
    runs = {
        "inprocess": run_inprocess("in-process", work / "inprocess", steps, []),
        "services": run_services("services", work / "services", steps, []),
    }
    for i in range(2, pairs + 1):  # alternating: this VM's speed drifts by ±30 % within minutes
        name = f"#{i}"
        runs[f"inprocess{name}"] = run_inprocess(f"in-process {name}", work / f"ip-{i}", steps, [])
        runs[f"services{name}"] = run_services(f"services {name}", work / f"srv-{i}", steps, [])
    if breakdown:
        runs["inprocess_profiled"] = run_inprocess(
            "in-process, profiled", work / "inprocess-profiled", steps, [], profiled=True
        )
        runs["services_profiled"] = run_services(
            "services, bus tap", work / "services-tap", steps, [], tap=True
        )
        no_learn = [f"forward.warmup_steps={NO_WARMUP_END}", f"reset.warmup_steps={NO_WARMUP_END}"]
        runs["inprocess_nolearn"] = run_inprocess(
            "in-process, no updates", work / "inprocess-nolearn", steps, no_learn
        )
        runs["services_nolearn"] = run_services(
            "services, no updates", work / "services-nolearn", steps, no_learn
        )
    return runs


def main() -> int:
    if len(sys.argv) > 1 and sys.argv[1] == "--_profiled-train":
        return profiled_train(sys.argv[2:])
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--steps", type=int, default=1000, help="lockstep run length N (1000)")
    parser.add_argument(
        "--realtime-steps", type=int, default=10_000, help="realtime run length M (10000)"
    )
    parser.add_argument("--only", choices=("lockstep", "realtime"), default=None)
    parser.add_argument(
        "--no-breakdown",
        action="store_true",
        help="lockstep: skip the profiled/tapped and no-update runs",
    )
    parser.add_argument(
        "--pairs",
        type=int,
        default=1,
        help="lockstep: K in-process/services pairs, alternating; the median ratio (1)",
    )
    parser.add_argument(
        "--up-flag",
        action="append",
        default=[],
        metavar="FLAG",
        help="an extra `srrl up` flag for the services runs (repeatable: --up-flag=--x)",
    )
    parser.add_argument("--poll-s", type=float, default=3.0, help="realtime /api/status poll (3)")
    parser.add_argument(
        "--idle-wait",
        type=float,
        default=120.0,
        help="before each run, wait up to this many seconds for other load to stop (120)",
    )
    parser.add_argument(
        "--work", type=Path, default=None, help="folder for the runs (a new one under /tmp)"
    )
    args = parser.parse_args()
    IDLE["wait_s"] = args.idle_wait
    UP_FLAGS.extend(args.up_flag)
    work = args.work or Path(tempfile.mkdtemp(prefix="srrl-bench-services-"))
    work.mkdir(parents=True, exist_ok=True)
    runs: dict[str, dict[str, Any]] = {}
    if args.only in (None, "lockstep"):
        runs.update(lockstep(work, args.steps, not args.no_breakdown, args.pairs))
    if args.only in (None, "realtime"):
        m = args.realtime_steps
        runs["realtime"] = run_services(
            "realtime",
            work / "realtime",
            m,
            [],
            pacing="realtime",
            poll_s=args.poll_s,
            timeout=m * 0.05 * 3 + 300,
        )
    print(machine_line())
    print(f"runs: {work}")
    for r in runs.values():
        print(f"- {r['name']}: `{shlex.join(r['cmd'])}`")
    if "services" in runs:
        print_lockstep(runs, args.steps)
    if "realtime" in runs:
        print_realtime(runs["realtime"], args.realtime_steps)
    print_problems(runs)
    return 1 if any(r["rc"] for r in runs.values()) else 0


if __name__ == "__main__":
    raise SystemExit(main())
