"""Faults in realtime: how fast the robot is stopped, and how fast the run goes on by itself.

Run: `python benchmarks/faults.py [--out DIR] [--gap 20]`.
`srrl up --pacing realtime --profile small --auto-ack`, then, `--gap` seconds apart, SIGKILL:
the active actor, the sim (the robot's driver), the forward learner, the supervisor; `srrl up`
restarts each. A passive Zenoh peer on the run's mesh (services.py's Tap) timestamps every robot
command; the kill is timed on the same clock. Per fault, printed:
- the robot stopped: for the actor, the first `hold` command after the kill (the supervisor's
  request found no answer within 2 control periods); for the supervisor, the robot's own deadman
  (no command within 2 periods of the last one); the sim's own stop is its death;
- the largest gap between two commands (of any kind: each feeds the robot's deadman) from 5 s
  before the kill to 15 s after it: the outage; a learner's kill must not show one (in realtime
  the robot does not wait for a learner);
- back: the first step command after the kill (the restarted process started, reconnected, and
  the supervisor found every process needed alive again).
Then `srrl inspect` over the whole run (lost or duplicated transitions) and the sim's deadman count.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks.services import Tap, _supervisor_endpoint, fetch_status, free_port, srrl_command

DT = 0.05  # the charging bay's control period (20 Hz)
FAULTS = ("actor", "sim", "learner-forward", "supervisor")
HEAD = (
    "| SIGKILL of | robot stopped after the kill | largest gap between commands (kill − 5 s"
    " … + 15 s) | first step after the kill (after the stop) |\n|---|---:|---:|---:|"
)


def pid_of(out: Path, what: str, role: str = "") -> int | None:
    """The pid of one service of this run (actors carry no --out: found by the endpoint)."""
    endpoint = _supervisor_endpoint(out)
    module = f"services.{what}".encode()
    for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
        try:
            argv = cmdline.read_bytes().split(b"\0")
        except OSError:
            continue
        if module not in argv or (role and role.encode() not in argv):
            continue
        mine = str(out).encode() in argv or (endpoint is not None and endpoint.encode() in argv)
        if mine:
            return int(cmdline.parent.name)
    return None


def wait_status(url: str, ok: Any, timeout: float) -> dict[str, Any]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        status = fetch_status(url)
        if status is not None and ok(status):
            return status
        time.sleep(0.05)
    raise TimeoutError(f"no fitting /api/status in {timeout:.0f} s")


def commands(tap: Tap) -> list[tuple[float, str, int]]:
    """(arrival time, kind, seq) of each command's first send, in arrival order."""
    from shared.wire import Command, Decoder

    decoder, seen, out = Decoder(), set(), []
    for t, tag, raw in list(tap.inbox.items):
        if tag == "cmd" and (m := decoder(raw, Command)) is not None and m.seq not in seen:
            seen.add(m.seq)
            out.append((t, m.kind, m.seq))
    return out


def analyse(cmds: list, fault: str, t_kill: float, t_next: float) -> dict[str, Any]:
    before = [t for t, kind, _ in cmds if kind == "step" and t < t_kill]
    steps = [t for t, kind, _ in cmds if kind == "step" and t_kill <= t < t_next]
    holds = [t for t, kind, _ in cmds if kind == "hold" and t_kill <= t < t_next]
    row: dict[str, Any] = {"fault": fault, "stopped_ms": None}
    if fault == "actor" and holds:
        row["stopped_ms"] = (holds[0] - t_kill) * 1e3
        steps = [t for t in steps if t > holds[0]]  # (the step of an action asked for before)
    elif fault == "supervisor" and before:
        row["stopped_ms"] = (before[-1] + 2 * DT - t_kill) * 1e3  # the robot's deadman
    every = [t for t, _, _ in cmds]  # any command (a hold, a hard reset's) feeds the deadman
    around = [t for t in every if t_kill - 5 <= t <= t_kill + 15]
    gaps = [b - a for a, b in itertools.pairwise(around)]
    row["max_step_gap_ms"] = max(gaps) * 1e3 if gaps else None
    row["back_s"] = steps[0] - t_kill if steps else None
    return row


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", type=Path, default=None, help="run folder (default: a temp dir)")
    p.add_argument("--gap", type=float, default=20.0, help="seconds between faults (20)")
    args = p.parse_args()
    out = (args.out or Path(tempfile.mkdtemp(prefix="srrl-faults-"))) / "run"
    out.parent.mkdir(parents=True, exist_ok=True)
    port = free_port()
    url = f"http://127.0.0.1:{port}/api/status"
    cmd = [*srrl_command(), "up", "--pacing", "realtime", "--profile", "small", "--auto-ack"]
    cmd += ["--max-steps", "1000000", "--out", str(out), "--http-port", str(port)]
    print("faults:", " ".join(cmd), flush=True)
    log = open(out.parent / "up.log", "w")  # noqa: SIM115 (open until the run ends)
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    tap, kills = None, []
    try:
        wait_status(url, lambda s: s.get("steps", 0) >= 100, 240)
        endpoint = _supervisor_endpoint(out)
        if endpoint is None:
            raise RuntimeError("the supervisor's endpoint was not found")
        tap = Tap(endpoint)
        for fault in FAULTS:
            status = wait_status(url, lambda s: s.get("mode") in ("forward", "reset"), 120)
            time.sleep(args.gap)
            if fault == "actor":
                status = wait_status(url, lambda s: s.get("mode") in ("forward", "reset"), 120)
                pid = pid_of(out, "actor", status["mode"])
            elif fault == "learner-forward":
                pid = pid_of(out, "learner", "forward")
            else:
                pid = pid_of(out, fault)
            if pid is None:
                raise RuntimeError(f"no process for {fault}")
            t_kill = time.monotonic()
            os.kill(pid, signal.SIGKILL)
            kills.append((fault, t_kill))
            steps = status.get("steps", 0)
            wait_status(url, lambda s, n=steps: s.get("steps", 0) >= n + 100, 180)
        time.sleep(2.0)
        status = fetch_status(url) or {}
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(timeout=30)
    finally:
        if tap is not None:
            cmds = commands(tap)
            tap.close()
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        log.close()
    ends = [t for _, t in kills[1:]] + [float("inf")]
    rows = [analyse(cmds, f, t, end) for (f, t), end in zip(kills, ends, strict=True)]
    print(f"\nsrrl up: exit {rc}; run {out}; {len(cmds)} commands tapped\n")
    print(HEAD)
    for r in rows:
        stopped = r.get("stopped_ms")
        how = "—" if stopped is None else f"{stopped:.0f} ms"
        if r["fault"] == "supervisor" and stopped is not None:
            how += " (deadman)"
        gap, back = r["max_step_gap_ms"], r["back_s"]
        gap = "—" if gap is None else f"{gap:.0f} ms"
        back = "—" if back is None else f"{back:.1f} s"
        print(f"| {r['fault']} | {how} | {gap} | {back} |")
    inspect = subprocess.run(
        [*srrl_command(), "inspect", str(out), "--json"], capture_output=True, text=True
    )
    verdict = json.loads(inspect.stdout) if inspect.stdout.strip() else {}
    for role, v in verdict.get("roles", {}).items():
        print(
            f"\ninspect {role}: executed {v['executed']}, replay rows {v['replay_rows']}, "
            f"missing {v['missing']}, duplicates {v['duplicates']}"
        )
    print(
        f"inspect exit {inspect.returncode}; robot deadman count (this sim process): "
        f"{status.get('deadman')}; steps {status.get('steps')}"
    )
    return 0 if rc == 0 and inspect.returncode == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
