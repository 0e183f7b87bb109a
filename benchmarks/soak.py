"""Soak: `srrl up --pacing realtime --profile small` for a long time, a learner killed (SIGKILL)
every few minutes and restarted by `srrl up`; memory of every process sampled meanwhile.

Run: `python benchmarks/soak.py [--minutes 30] [--kill-every 180] [--out DIR]`.
Printed: per process its resident memory (first minute → last minute, max; a leak shows as a
rising line), the faults injected, and `srrl inspect`'s verdict over the whole run (transitions
executed, in the replays, lost, duplicated), missed deadlines (the sim's deadman count) and the
robot's obs→command latency, and the CPU time the VM's host stole (/proc/stat, every half second:
OUT/soak-steal.csv), with the steal near each missed deadline. Memory samples go to
OUT/soak-memory.csv.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks.service_procs import _service_name, srrl_command
from shared.runtime.net import free_port


def rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def children_of(pid: int) -> dict[int, str]:
    out = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid and (name := _service_name(int(stat.parent.name))):
            out[int(stat.parent.name)] = name
    return out


def steal_ticks() -> int:
    """Steal ticks of every CPU since boot, from /proc/stat: the time the hypervisor ran
    someone else while this VM had work (a stall no code here can prevent)."""
    fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]
    return int(fields[7]) if len(fields) > 7 else 0


class StealSampler(threading.Thread):
    """Steal time per half second, for the whole soak: is a missed deadline the VM's host?"""

    def __init__(self, t0: float):
        super().__init__(daemon=True)
        self.t0, self.samples, self.done = t0, [], threading.Event()
        self.ms_per_tick = 1000.0 / os.sysconf("SC_CLK_TCK")

    def run(self) -> None:
        last = steal_ticks()
        while not self.done.wait(0.5):
            now = steal_ticks()
            self.samples.append((time.monotonic() - self.t0, (now - last) * self.ms_per_tick))
            last = now

    def around(self, at: float) -> float:
        """The most steal (ms, all CPUs) in a half second within 2 s of `at`."""
        near = [ms for t, ms in self.samples if at - 2.0 <= t <= at + 2.0]
        return max(near, default=0.0)


def deadman_times(sim_log: Path, wall0: float) -> list[tuple[float, str]]:
    """(seconds since the soak began, the log's words) of each deadman stop in the sim's log
    (its lines begin HH:MM:SS, local time, of the day the soak began)."""
    out = []
    day = time.strftime("%Y-%m-%d", time.localtime(wall0))
    try:
        lines = sim_log.read_text().splitlines()
    except OSError:
        return out
    for line in lines:
        if "deadman: no command" in line:
            at = time.mktime(time.strptime(f"{day} {line[:8]}", "%Y-%m-%d %H:%M:%S"))
            out.append((at - wall0, line.split("deadman: ", 1)[1]))
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--minutes", type=float, default=30.0)
    p.add_argument("--kill-every", type=float, default=180.0, help="seconds between kills (180)")
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args()
    work = args.out or Path(tempfile.mkdtemp(prefix="srrl-soak-"))
    work.mkdir(parents=True, exist_ok=True)
    run, steps = work / "run", int(args.minutes * 60 * 20)
    cmd = [*srrl_command(), "up", "--pacing", "realtime", "--profile", "small", "--auto-ack"]
    cmd += ["--max-steps", str(steps), "--out", str(run), "--http-port", str(free_port())]
    cmd += ["--checkpoint-every", "30", "--max-restarts", "1000"]
    print(f"soak: {' '.join(cmd)}", file=sys.stderr)
    log = open(work / "up.log", "wb")  # noqa: SIM115
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    samples: list[tuple[float, str, float]] = []
    kills: list[tuple[float, str]] = []
    t0, next_kill, victim_role = time.monotonic(), time.monotonic() + args.kill_every, "forward"
    wall0 = time.time()
    steal = StealSampler(t0)
    steal.start()
    try:
        while proc.poll() is None:
            now = time.monotonic()
            kids = children_of(proc.pid)
            for pid, name in kids.items():
                if (mb := rss_mb(pid)) is not None:
                    samples.append((now - t0, name, mb))
            if now >= next_kill:
                name = f"learner-{victim_role}"
                victim = next((pid for pid, n in kids.items() if n == name), None)
                if victim is not None:
                    os.kill(victim, signal.SIGKILL)
                    kills.append((now - t0, f"learner-{victim_role}"))
                    victim_role = "reset" if victim_role == "forward" else "forward"
                next_kill = now + args.kill_every
            time.sleep(10.0)
    except KeyboardInterrupt:
        proc.send_signal(signal.SIGTERM)
    rc = proc.wait()
    steal.done.set()
    with open(work / "soak-steal.csv", "w") as f:
        f.write("t_s,steal_ms\n")
        f.writelines(f"{t:.1f},{ms:.0f}\n" for t, ms in steal.samples)
    with open(work / "soak-memory.csv", "w") as f:
        f.write("t_s,process,rss_mb\n")
        f.writelines(f"{t:.0f},{n},{mb:.1f}\n" for t, n, mb in samples)
    inspect = subprocess.run(
        [*srrl_command(), "inspect", str(run), "--json"], capture_output=True, text=True
    )
    sim = json.loads((run / "sim-r0.json").read_text()) if (run / "sim-r0.json").exists() else {}
    print(f"\nsoak: {args.minutes:.0f} min realtime, exit {rc}, run {run}")
    print(f"faults: {len(kills)} SIGKILLs at {', '.join(f'{t:.0f} s {n}' for t, n in kills)}")
    print("\n| process | RSS first minute MB | RSS last minute MB | max MB |\n|---|---:|---:|---:|")
    end = max((t for t, _, _ in samples), default=0.0)
    for name in sorted({n for _, n, _ in samples}):
        mine = [(t, mb) for t, n, mb in samples if n == name]
        first = [mb for t, mb in mine if t < 60] or [mine[0][1]]
        last = [mb for t, mb in mine if t > end - 60] or [mine[-1][1]]
        print(
            f"| {name} | {sum(first) / len(first):.0f} | {sum(last) / len(last):.0f} | "
            f"{max(mb for _, mb in mine):.0f} |"
        )
    print(f"\nsrrl inspect (exit {inspect.returncode}):\n{inspect.stdout}")
    lat = sim.get("commands_latency_ms", {})
    print(f"sim: steps {sim.get('steps')}, missed deadlines (deadman) {sim.get('deadman')}, {lat}")
    halves = sorted(ms for _, ms in steal.samples) or [0.0]
    total_ms = sum(halves)
    print(
        f"CPU steal (the VM's host): {total_ms / 1e3:.1f} s over the run, per half second "
        f"median {halves[len(halves) // 2]:.0f} ms, p99 {halves[int(len(halves) * 0.99)]:.0f} ms, "
        f"max {halves[-1]:.0f} ms (both CPUs)"
    )
    for at, seconds in deadman_times(run / "logs" / "sim-r0.log", wall0):
        after = [at - t for t, _ in kills if t <= at]
        since = f"{min(after):.0f} s after a kill" if after else "before any kill"
        near = f"steal within 2 s: up to {steal.around(at):.0f} ms per half second"
        print(f"  deadman at {at:.0f} s ({since}; {seconds}; {near})")
    return 0 if rc == 0 and inspect.returncode == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
