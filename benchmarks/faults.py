"""Faults in realtime: how fast the robot is stopped, and how fast the run goes on by itself.

Run: `python benchmarks/faults.py [--out DIR] [--gap 20]`.
`srrl up --pacing realtime --profile small --auto-ack`, then SIGKILL, each after `--gap` seconds
of steady running (and the recovery from the one before): the active actor, the sim (the robot's
driver), the forward learner, the supervisor; `srrl up` restarts each. A passive Zenoh peer on
the run's mesh (services.py's Tap) timestamps every robot command and observation; the kill is
timed on the same clock. Per fault, printed:
- the robot stopped: for the actor, the first `hold` command after the kill (the supervisor's
  request found no answer within 2 control periods); for the supervisor, when the robot's own
  deadman was due (2 periods after the observation of its last step; the sim wakes for it); the
  sim's own stop is its death;
- the outage: the largest gap between two commands (of any kind: each feeds the robot's
  deadman) from 5 s before the kill to the next fault; a learner's kill must show none (in
  realtime the robot does not wait for a learner);
- back: the first step command after the outage, counted from the kill (the restarted process
  started and reconnected, and the supervisor found every process it needs alive again).
Then `srrl inspect` over the whole run (lost or duplicated transitions) and the sim's deadman
firings (one per deadline without a command: a 7 s outage makes ~70). Exit 1 if a fault did
not show what it must.
"""

from __future__ import annotations

import argparse
import contextlib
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
from benchmarks.service_procs import srrl_command
from benchmarks.service_runs import Tap, _supervisor_endpoint
from benchmarks.soak import children_of
from shared.runtime.net import fetch_json as fetch_status
from shared.runtime.net import free_port

DT = 0.05  # the charging bay's control period (20 Hz)
FAULTS = ("actor", "sim", "learner-forward", "supervisor")
HEAD = (
    "| SIGKILL of | robot stopped after the kill | largest gap between commands | first step"
    " after the outage, from the kill |\n|---|---:|---:|---:|"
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


def tapped(tap: Tap) -> tuple[list[tuple[float, str, int]], dict[int, float]]:
    """(arrival time, kind, seq) of each command's first send, in arrival order; and the
    arrival time of each step's Observation by seq."""
    from shared.transport.messages import Command, Decoder, Observation

    decoder, seen, cmds, obs = Decoder(), set(), [], {}
    for t, tag, raw in list(tap.inbox.items):
        if tag == "cmd" and (m := decoder(raw, Command)) is not None and m.seq not in seen:
            seen.add(m.seq)
            cmds.append((t, m.kind, m.seq))
        elif tag == "obs" and (o := decoder(raw, Observation)) is not None and o.kind == "step":
            obs.setdefault(o.seq, t)
    return cmds, obs


def analyse(cmds: list, obs: dict, fault: str, t_kill: float, t_next: float) -> dict[str, Any]:
    """The outage is the largest gap between two commands of any kind (each feeds the robot's
    deadman) from 5 s before the kill to the next fault; "back" is the first step after it."""
    times = [t for t, _, _ in cmds if t_kill - 5 <= t < t_next]
    gaps = [(b - a, a, b) for a, b in itertools.pairwise(times)]
    if times and times[-1] < t_next < float("inf"):
        gaps.append((t_next - times[-1], times[-1], t_next))  # nothing came back before it
    gap, start, end = max(gaps) if gaps else (0.0, t_kill, t_kill)
    row: dict[str, Any] = {"fault": fault, "stopped_ms": None, "gap_ms": gap * 1e3}
    stopped = gap > 2 * DT
    back = next((t for t, kind, _ in cmds if kind == "step" and end <= t < t_next), None)
    row["back_s"] = back - t_kill if stopped and back is not None else None
    row["stopped"] = stopped
    if fault == "actor":
        hold = next((t for t, kind, _ in cmds if kind == "hold" and t >= t_kill), None)
        row["stopped_ms"] = None if hold is None else (hold - t_kill) * 1e3
    elif fault == "supervisor":  # the robot's deadman: due 2 periods after its last observation
        last = [seq for t, kind, seq in cmds if kind == "step" and t <= start]
        if last and last[-1] in obs:
            row["stopped_ms"] = (obs[last[-1]] + 2 * DT - t_kill) * 1e3
    return row


def ok(row: dict[str, Any]) -> bool:
    """What each fault must show: a learner's no stop; the others a stop and a return."""
    if row["fault"] == "learner-forward":
        return not row["stopped"]
    return row["back_s"] is not None and (row["fault"] != "actor" or row["stopped_ms"] is not None)


def stop_all(proc: subprocess.Popen) -> int | None:
    """SIGTERM `srrl up` (it stops its children); anything left after 30 s is SIGKILLed (the
    children run in their own sessions: found while `srrl up` lives)."""
    kids = children_of(proc.pid) if proc.poll() is None else {}
    rc = None
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            rc = proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
    else:
        rc = proc.returncode
    for pid in kids:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
    return rc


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
    tap, kills, cmds, obs, rc, status = None, [], [], {}, None, {}
    try:
        wait_status(url, lambda s: s.get("steps", 0) >= 100, 240)
        endpoint = _supervisor_endpoint(out)
        if endpoint is None:
            raise RuntimeError("the supervisor's endpoint was not found")
        tap = Tap(endpoint)
        for fault in FAULTS:
            wait_status(url, lambda s: s.get("mode") in ("forward", "reset"), 120)
            time.sleep(args.gap)
            status = wait_status(url, lambda s: s.get("mode") in ("forward", "reset"), 120)
            if fault == "actor":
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
    finally:
        if tap is not None:
            try:
                cmds, obs = tapped(tap)
            finally:
                tap.close()
        rc = stop_all(proc)
        log.close()
    ends = [t for _, t in kills[1:]] + [float("inf")]
    rows = [analyse(cmds, obs, f, t, end) for (f, t), end in zip(kills, ends, strict=True)]
    print(f"\nsrrl up: exit {rc}; run {out}; {len(cmds)} commands tapped\n")
    print(HEAD)
    for r in rows:
        stopped = r.get("stopped_ms")
        how = "—" if stopped is None else f"{stopped:.0f} ms"
        if r["fault"] == "supervisor" and stopped is not None:
            how += " (its deadman due)"
        back = (
            "no stop"
            if not r["stopped"]
            else "—"
            if r["back_s"] is None
            else f"{r['back_s']:.1f} s"
        )
        print(f"| {r['fault']} | {how} | {r['gap_ms']:.0f} ms | {back} |")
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
        f"inspect exit {inspect.returncode}; deadman firings (this sim process, since its "
        "restart; one per 100 ms without a command): "
        f"{status.get('deadman')}; steps {status.get('steps')}"
    )
    good = rc == 0 and inspect.returncode == 0 and all(ok(r) for r in rows)
    return 0 if good else 1


if __name__ == "__main__":
    raise SystemExit(main())
