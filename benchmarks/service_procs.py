"""benchmarks/services.py's processes and clocks: run a command with a timeout, the CPU the
rest of the machine uses, each service's CPU time sampled through a run."""

from __future__ import annotations

import bisect
import contextlib
import json
import os
import resource
import shlex
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any


# --- processes and clocks ------------------------------------------------------------------------
def srrl_command() -> list[str]:
    exe = Path(sys.executable).with_name("srrl")
    if exe.exists():
        return [str(exe)]
    return [sys.executable, "-c", "import sys; from shared.cli import main; sys.exit(main())"]


def _busy_seconds() -> float:
    """CPU seconds the whole machine has been busy (all cores; idle and iowait excluded)."""
    with open("/proc/stat") as f:
        fields = [int(v) for v in f.readline().split()[1:9]]
    return (sum(fields) - fields[3] - fields[4]) / os.sysconf("SC_CLK_TCK")


def _own_cpu() -> float:
    """CPU seconds of this process and its waited-for descendants (the runs, their children)."""
    total = 0.0
    for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN):
        r = resource.getrusage(who)
        total += r.ru_utime + r.ru_stime
    return total


class CpuMeter:
    """Busy cores during a run: ours (the run's processes) and everyone else's."""

    def __enter__(self) -> CpuMeter:
        self.t0, self.busy0, self.own0 = time.monotonic(), _busy_seconds(), _own_cpu()
        return self

    def __exit__(self, *_: Any) -> None:
        wall = max(time.monotonic() - self.t0, 1e-9)
        busy, own = _busy_seconds() - self.busy0, _own_cpu() - self.own0
        self.ours, self.others = own / wall, max(0.0, busy - own) / wall


IDLE = {"wait_s": 0.0}  # --idle-wait


def wait_for_idle(max_s: float, below: float = 0.15) -> float:
    """Wait (up to max_s) until the machine's busy cores over 1 s drop below `below`."""
    deadline, busy = time.monotonic() + max_s, 0.0
    while True:
        b0, t0 = _busy_seconds(), time.monotonic()
        time.sleep(1.0)
        busy = (_busy_seconds() - b0) / (time.monotonic() - t0)
        if busy < below or time.monotonic() >= deadline:
            return busy
        print(f"  waiting for the machine: {busy:.2f} cores busy elsewhere", file=sys.stderr)


def run_process(
    name: str, cmd: list[str], log_path: Path, timeout: float, during=None
) -> dict[str, Any]:
    """Run cmd (output to log_path); `during(proc)` runs in a thread meanwhile."""
    log_path.parent.mkdir(parents=True, exist_ok=True)
    if IDLE["wait_s"] > 0:
        wait_for_idle(IDLE["wait_s"])
    print(f"[{time.strftime('%H:%M:%S')}] {name}: {shlex.join(cmd)}", file=sys.stderr, flush=True)
    with CpuMeter() as cpu, open(log_path, "wb") as out:
        launched = time.time()
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        helper = None
        if during is not None:
            helper = threading.Thread(target=during, args=(proc,), daemon=True)
            helper.start()
        try:
            rc = proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.terminate()  # srrl up stops its children on SIGTERM
            rc = proc.wait(30)
            print(f"{name}: timed out after {timeout:.0f} s", file=sys.stderr)
        ended = time.time()
        if helper is not None:
            helper.join(10)
    if rc != 0:
        print(f"{name}: exit {rc}; see {log_path}", file=sys.stderr)
    return {
        "name": name,
        "cmd": cmd,
        "rc": rc,
        "launched": launched,
        "wall_s": ended - launched,
        "cpu_ours": cpu.ours,
        "cpu_others": cpu.others,
        "log": log_path,
    }


def loop_window(out: Path) -> dict[str, Any] | None:
    """(start, end, steps) of the control loop from the run's TensorBoard `perf/steps_per_s`."""
    from tensorboard.backend.event_processing.event_file_loader import RawEventFileLoader
    from tensorboard.compat.proto.event_pb2 import Event

    points = []
    for path in sorted((out / "tb").glob("events.out.tfevents.*")):
        for raw in RawEventFileLoader(str(path)).Load():
            event = Event.FromString(raw)
            for v in event.summary.value:
                if v.tag == "perf/steps_per_s":
                    points.append((event.step, event.wall_time, v.simple_value))
    if not points:
        return None
    points.sort()
    step0, wall0, sps0 = points[0]
    start = wall0 - step0 / max(sps0, 1e-9)  # the writer's clock starts at step 0
    step, end, _ = points[-1]
    return {"start": start, "end": end, "steps": step, "loop_s": end - start}


def read_json(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def _proc_cpu(pid: int) -> float | None:
    """CPU seconds (user + system) of one process so far."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _service_name(pid: int) -> str | None:
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace").split("\0")
    except OSError:
        return None
    kind = next((a.split(".", 1)[1] for a in argv if a.startswith("services.")), None)
    if kind is None:
        return None
    role = argv[argv.index("--role") + 1] if "--role" in argv else None
    return "-".join(p for p in (kind, role) if p)


class CpuSampler:
    """CPU time of a run's processes, sampled with wall times: the share of the control loop."""

    def __init__(self, children: bool):
        self.children, self.pid = children, None
        self.names: dict[int, str] = {}
        self.samples: list[tuple[float, dict[str, float]]] = []

    def attach(self, pid: int) -> None:
        self.pid = pid

    def sample(self) -> None:
        if self.pid is None:
            return
        if not self.children:
            self.names.setdefault(self.pid, "in-process")
        elif len(self.names) < 6:
            for stat in Path("/proc").glob("[0-9]*/stat"):
                with contextlib.suppress(OSError, IndexError, ValueError):
                    pid = int(stat.parent.name)
                    if (
                        pid not in self.names
                        and int(stat.read_text().rsplit(")", 1)[1].split()[1]) == self.pid
                    ):
                        name = _service_name(pid)
                        if name is not None:
                            self.names[pid] = name
        now, values = time.time(), {}
        for pid, name in self.names.items():
            cpu = _proc_cpu(pid)
            if cpu is not None:
                values[name] = cpu
        self.samples.append((now, values))

    def during(self, window: dict[str, Any] | None) -> dict[str, float]:
        """CPU seconds per process between the window's start and end (linear between samples)."""
        if not window or len(self.samples) < 2:
            return {}
        out = {}
        for name in {n for _, v in self.samples for n in v}:
            pts = [(t, v[name]) for t, v in self.samples if name in v]
            a, b = _interp(pts, window["start"]), _interp(pts, window["end"])
            if a is not None and b is not None:
                out[name] = b - a
        return out


def _interp(points: list[tuple[float, float]], t: float) -> float | None:
    if not points or t < points[0][0] - 1.0 or t > points[-1][0] + 1.0:
        return None
    times = [p[0] for p in points]
    i = bisect.bisect_left(times, t)
    if i == 0:
        return points[0][1]
    if i == len(points):
        return points[-1][1]
    (t0, v0), (t1, v1) = points[i - 1], points[i]
    return v0 + (v1 - v0) * (t - t0) / max(t1 - t0, 1e-9)
