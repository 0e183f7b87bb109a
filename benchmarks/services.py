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
import bisect
import contextlib
import json
import os
import platform
import re
import resource
import shlex
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from shared.runtime.net import fetch_json as fetch_status
from shared.runtime.net import free_port

NO_WARMUP_END = 10**9  # warm-ups longer than any run: no updates at all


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


# --- the runs ------------------------------------------------------------------------------------
def train_args(steps: int, out: Path, sets: list[str]) -> list[str]:
    args = ["--framework", "srrl", "--profile", "small", "--steps", str(steps), "--out", str(out)]
    args += ["--seed", "0"]
    for pair in sets:
        args += ["--set", pair]
    return args


def run_inprocess(
    name: str, out: Path, steps: int, sets: list[str], profiled: bool = False
) -> dict[str, Any]:
    if steps > 1000:  # no eval or checkpoint inside the loop (the services do neither)
        sets = [*sets, f"eval_every={steps}", f"checkpoint_every={steps}"]
    if profiled:
        cmd = [sys.executable, __file__, "--_profiled-train", *train_args(steps, out, sets)]
    else:
        cmd = [*srrl_command(), "train", *train_args(steps, out, sets)]
    sampler = CpuSampler(children=False)

    def during(proc: subprocess.Popen) -> None:
        sampler.attach(proc.pid)
        while proc.poll() is None:
            sampler.sample()
            time.sleep(0.1)

    r = run_process(name, cmd, out.parent / f"{out.name}.log", 3600, during)
    r.update(folder=out, window=loop_window(out), profile=read_json(out / "profile.json"))
    r["cpu_loop"] = sampler.during(r["window"])
    done = re.search(r"done: (\{.*\})", Path(r["log"]).read_text(errors="replace"))
    r["summary"] = json.loads(done.group(1)) if done else {}
    r["updates"] = _inprocess_updates(out)
    return r


def _inprocess_updates(out: Path) -> int | None:
    """Total updates at the last progress line (its `update` metrics line)."""
    last = None
    with contextlib.suppress(OSError):
        for line in (out / "metrics.jsonl").read_text().splitlines():
            row = json.loads(line)
            if row.get("kind") == "update":
                last = int(row["updates"])
    return last


def up_args(pacing: str, steps: int, out: Path, port: int, sets: list[str], seed: bool) -> list:
    args = ["up", "--pacing", pacing, "--profile", "small", "--max-steps", str(steps)]
    args += ["--auto-ack", "--out", str(out), "--http-port", str(port)]
    args += ["--seed", "0"] if seed else []
    for pair in sets:
        args += ["--set", pair]
    return args + UP_FLAGS


UP_FLAGS: list[str] = []  # --up-flag: extra `srrl up` flags for every services run


def run_services(
    name: str,
    out: Path,
    steps: int,
    sets: list[str],
    pacing: str = "lockstep",
    tap: bool = False,
    poll_s: float | None = None,
    timeout: float = 3600,
) -> dict[str, Any]:
    port = free_port()
    cmd = [*srrl_command(), *up_args(pacing, steps, out, port, sets, seed=pacing == "lockstep")]
    url = f"http://127.0.0.1:{port}/api/status"
    polls: list[dict[str, Any]] = []
    taps: list[Tap] = []
    tap_failed: list[Exception] = []
    sampler = CpuSampler(children=True)

    def during(proc: subprocess.Popen) -> None:
        sampler.attach(proc.pid)
        next_poll = 0.0
        while proc.poll() is None:
            sampler.sample()
            if (
                tap
                and not taps
                and not tap_failed
                and (endpoint := _supervisor_endpoint(out)) is not None
            ):
                try:
                    taps.append(Tap(endpoint))
                except Exception as err:  # no breakdown, the run goes on
                    print(f"{name}: bus tap failed: {err}", file=sys.stderr)
                    tap_failed.append(err)
            if poll_s is not None and time.monotonic() >= next_poll:
                next_poll = time.monotonic() + poll_s
                status = fetch_status(url)
                if status is not None:
                    polls.append({"t": time.time(), **status})
            time.sleep(0.25)
        for t in taps:
            t.close()

    r = run_process(name, cmd, out.parent / f"{out.name}-up.log", timeout, during)
    r.update(folder=out, window=loop_window(out), polls=polls)
    r["cpu_loop"] = sampler.during(r["window"])
    r["tap"] = taps[0].segments() if taps else None
    r["sim"] = read_json(out / "sim-r0.json")
    r["summary"] = read_json(out / "summary.json")
    r["learners"] = {role: read_json(out / f"learner-{role}.json") for role in ("forward", "reset")}
    r["served"] = {}
    for role in ("forward", "reset"):
        text = (out / "logs" / f"actor-{role}-r0.log").read_text(errors="replace")
        m = re.search(r"stopped \((\d+) requests served", text)
        r["served"][role] = int(m.group(1)) if m else None
    r["warnings"] = _log_problems(out / "logs")
    return r


def _log_problems(logs: Path) -> dict[str, list[str]]:
    found: dict[str, list[str]] = {}
    for path in sorted(logs.glob("*.log")):
        lines = [
            ln
            for ln in path.read_text(errors="replace").splitlines()
            if " WARNING " in ln or " ERROR " in ln or "Traceback" in ln
        ]
        if lines:
            found[path.stem] = lines
    return found


def _supervisor_endpoint(out: Path) -> str | None:
    """The supervisor's pinned loopback endpoint (its --listen), read from its command line."""
    for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
        with contextlib.suppress(OSError, ValueError, IndexError):
            argv = cmdline.read_bytes().split(b"\0")
            if b"services.supervisor" in argv and str(out).encode() in argv:
                return argv[argv.index(b"--listen") + 1].decode()
    return None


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


class _Stamped:
    """An inbox for Bus.subscribe that timestamps each sample on arrival (weights: time only)."""

    def __init__(self) -> None:
        self.items: list[tuple[float, str, bytes | None]] = []

    def put(self, item: tuple[str, str, bytes]) -> None:
        tag, _, raw = item
        self.items.append((time.monotonic(), tag, None if tag == "weights" else raw))


class Tap:
    """A passive Zenoh peer on the run's mesh: commands, observations and weights, timestamped."""

    def __init__(self, endpoint: str, robot: str = "r0", prefix: str = "srrl"):
        from shared.transport.bus import Bus, session_config
        from shared.transport.keys import Keys

        keys = Keys(robot, prefix)
        config = session_config("peer", listen=["tcp/127.0.0.1:0"], connect=[endpoint])
        self.bus, self.inbox = Bus("bench-tap", config), _Stamped()
        self.bus.subscribe(keys.cmd(), self.inbox, "cmd")
        self.bus.subscribe(keys.obs(), self.inbox, "obs")
        for role in ("forward", "reset"):
            self.bus.subscribe(keys.weights(role), self.inbox, "weights")

    def close(self) -> None:
        self.bus.close()

    def segments(self) -> dict[str, Any]:
        """Per executed step: the robot (step command → its observation), the updates
        (observation → first weights out, on steps with updates) and the rest (→ next command)."""
        from shared.transport.messages import Command, Decoder, Observation

        decoder, cmds, obs, weights = Decoder(), {}, {}, []
        for t, tag, raw in list(self.inbox.items):
            if tag == "weights":
                weights.append(t)
            elif tag == "cmd" and (m := decoder(raw, Command)) is not None:
                cmds.setdefault(m.seq, (t, m.kind))  # the first send (not a resend)
            elif tag == "obs" and (m := decoder(raw, Observation)) is not None:
                obs.setdefault(m.seq, t)
        weights.sort()
        s = dict(robot=0.0, updates=0.0, rest_update_steps=0.0, rest_other_steps=0.0)
        s.update(not_step=0.0, steps=0, update_steps=0)
        for seq in sorted(cmds):
            t_cmd, kind = cmds[seq]
            if seq not in obs or seq + 1 not in cmds:
                continue
            t_obs, t_next = obs[seq], cmds[seq + 1][0]
            if kind == "start":  # before the loop (S*, the metrics writer)
                continue
            if kind != "step":  # a hard reset, a hold
                s["not_step"] += t_next - t_cmd
                continue
            s["steps"] += 1
            s["robot"] += t_obs - t_cmd
            i = bisect.bisect_right(weights, t_obs)
            if i < len(weights) and weights[i] < t_next:
                s["update_steps"] += 1
                s["updates"] += weights[i] - t_obs
                s["rest_update_steps"] += t_next - weights[i]
            else:
                s["rest_other_steps"] += t_next - t_obs
        return s


# --- the in-process trainer, profiled (a hidden mode of this script) -----------------------------
def profiled_train(argv: list[str]) -> int:
    """`srrl train argv…` with the in-process backend's calls timed; writes OUT/profile.json."""
    import shared.train.srrl as trainer
    from shared.cli import main as cli_main

    totals: dict[str, list[float]] = {}

    def add(name: str, seconds: float) -> None:
        entry = totals.setdefault(name, [0.0, 0])
        entry[0] += seconds
        entry[1] += 1

    def timed(name: str, fn):
        def wrapper(*args, **kwargs):
            t = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                add(name, time.perf_counter() - t)

        return wrapper

    def timed_learn(fn):
        def wrapper(self, role, role_steps):
            before, t = sum(a.updates for a in self.agents.values()), time.perf_counter()
            try:
                return fn(self, role, role_steps)
            finally:
                did = sum(a.updates for a in self.agents.values()) > before
                add("learn_update_steps" if did else "learn_other_steps", time.perf_counter() - t)

        return wrapper

    cls = trainer.SRRLTrainer
    for name in ("step_robot", "reset_robot", "act", "score", "store"):
        setattr(cls, name, timed(name, getattr(cls, name)))
    cls.learn = timed_learn(cls.learn)
    cls.step = timed("loop_step", cls.step)
    rc = cli_main(["train", *argv])
    out = Path(argv[argv.index("--out") + 1])
    (out / "profile.json").write_text(json.dumps(totals, indent=1))
    return rc


# --- reports -------------------------------------------------------------------------------------
def _f(value: float | None, fmt: str = ".1f") -> str:
    return "-" if value is None else format(value, fmt)


def cpu_line(r: dict[str, Any]) -> str:
    """CPU of each process during the control loop: ms per executed step (cores)."""
    w, cpu = r.get("window"), r.get("cpu_loop") or {}
    if not w or not cpu:
        return "-"
    parts = [
        f"{name} {1e3 * sec / w['steps']:.2f} ({sec / w['loop_s']:.2f})"
        for name, sec in sorted(cpu.items(), key=lambda kv: -kv[1])
    ]
    total = sum(cpu.values())
    parts.append(f"all {1e3 * total / w['steps']:.2f} ({total / w['loop_s']:.2f})")
    return ", ".join(parts)


def loop_rate(r: dict[str, Any]) -> float | None:
    w = r.get("window")
    return None if not w else w["steps"] / w["loop_s"]


def startup_s(r: dict[str, Any]) -> float | None:
    w = r.get("window")
    return None if not w else w["start"] - r["launched"]


def round_trips(r: dict[str, Any]) -> dict[str, float]:
    """Bus round trips of a lockstep services run, per executed step (from its own counts)."""
    s, steps = r["summary"], max(int(r["summary"].get("steps", 0)), 1)
    commands = steps + int(s.get("hard_resets", 0)) + 2  # + start, + the final hold
    queries = sum(v or 0 for v in r["served"].values())  # act (both actors) and score
    rows = sum(int(v.get("received", 0)) for v in r["learners"].values())  # ≥ transition queries
    pushes = sum(int(v.get("updates", 0)) for v in r["learners"].values())  # UTD 1: one per step
    return {
        "commands": commands / steps,
        "act_score": queries / steps,
        "transitions": rows / steps,
        "weights": pushes / steps,
        "total": (commands + queries + rows) / steps,
    }


def print_lockstep(runs: dict[str, dict[str, Any]], steps: int) -> None:
    inp, srv = runs["inprocess"], runs["services"]
    print(f"\n### lockstep, {steps} steps (`--profile small --seed 0`)\n")
    print(
        "| run | loop steps/s | loop s | start-up s | wall s (all) | updates | "
        "CPU ours / others (cores) |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|")
    for key in ("inprocess", "services"):
        r = runs[key]
        w = r.get("window") or {}
        updates = r.get("updates") if key == "inprocess" else r["summary"].get("updates")
        print(
            f"| {key} | {_f(loop_rate(r))} | {_f(w.get('loop_s'), '.2f')} | "
            f"{_f(startup_s(r))} | {r['wall_s']:.1f} | {_f(updates, 'd')} | "
            f"{r['cpu_ours']:.2f} / {r['cpu_others']:.2f} |"
        )
    a, b = loop_rate(inp), loop_rate(srv)
    if a and b:
        print(
            f"| **services / in-process** | **{b / a:.2f}** (goal ≥ 0.7) | | | "
            f"{inp['wall_s'] / srv['wall_s']:.2f} (wall) | | |"
        )
    ratios = []
    for i in range(1, 1 + sum(k.startswith("services") and "_" not in k for k in runs)):
        suffix = "" if i == 1 else f"#{i}"
        a, b = loop_rate(runs[f"inprocess{suffix}"]), loop_rate(runs[f"services{suffix}"])
        if a and b:
            ratios.append((a, b))
    if len(ratios) > 1:
        print("\npairs (in-process → services loop steps/s, ratio), run alternately:")
        for i, (a, b) in enumerate(ratios, 1):
            print(f"- pair {i}: {a:.1f} → {b:.1f}: {b / a:.2f}")
        print(f"- **median ratio {_median([b / a for a, b in ratios]):.2f}** (goal ≥ 0.7)")
    keys = ("executed_steps", "hard_resets", "forward_episodes", "forward_return_mean_last100")
    same = all(inp["summary"].get(k) == srv["summary"].get(k) for k in keys)
    print(f"\nsame run (steps, hard resets, episodes, mean return): {'yes' if same else 'NO'}")
    print("\nCPU during the loop, ms per executed step (cores):\n")
    print(f"- in-process: {cpu_line(inp)}")
    print(f"- services: {cpu_line(srv)}")
    if "services_profiled" in runs and "inprocess_profiled" in runs:
        print_breakdown(runs["inprocess_profiled"], runs["services_profiled"])
    if "services_nolearn" in runs and "inprocess_nolearn" in runs:
        print_messaging(runs["inprocess_nolearn"], runs["services_nolearn"], srv)


def print_breakdown(inp: dict[str, Any], srv: dict[str, Any]) -> None:
    p, t = inp.get("profile") or {}, srv.get("tap")
    wi, ws = inp.get("window"), srv.get("window")
    if not p or not t or not wi or not ws:
        print("\n(breakdown unavailable: a profiled run failed)")
        return
    n_i, n_s = wi["steps"], max(t["steps"], 1)

    def ms(name: str) -> float:
        return 1e3 * p.get(name, [0.0, 0])[0] / n_i

    robot_i = ms("step_robot")
    upd_i = ms("learn_update_steps")
    total_i = 1e3 * wi["loop_s"] / n_i
    tapped = t["robot"] + t["updates"] + t["rest_update_steps"] + t["rest_other_steps"]
    tapped += t["not_step"]
    robot_s, upd_s = 1e3 * t["robot"] / n_s, 1e3 * t["updates"] / n_s
    total_s = 1e3 * tapped / n_s
    rows = [
        ("robot step: env.step │ step command → observation", robot_i, robot_s),
        ("updates: learn() │ observation → weights out (steps with updates)", upd_i, upd_s),
        (
            "rest: act, score, store, machine, metrics │ + transitions ack, act/score queries, "
            "weights in",
            total_i - robot_i - upd_i,
            total_s - robot_s - upd_s,
        ),
        ("total per executed step", total_i, total_s),
    ]
    print(
        f"\nwhere the time goes, ms per executed step (profiled in-process run │ services run "
        f"with a bus tap; {t['update_steps']} of {t['steps']} tapped steps had updates; these "
        f"two runs ran at {_f(loop_rate(inp))} and {_f(loop_rate(srv))} steps/s):\n"
    )
    print("| segment | in-process | services | Δ |")
    print("|---|---:|---:|---:|")
    for label, a, b in rows:
        print(f"| {label} | {a:.2f} | {b:.2f} | {b - a:+.2f} |")
    act_i = ms("act") + ms("score")
    print(
        f"\n(in-process detail: act+score {act_i:.2f}, store {ms('store'):.2f}, learn without "
        f"updates {ms('learn_other_steps'):.2f}, hard resets {ms('reset_robot'):.2f} ms/step; "
        f"services: hard resets and other commands {1e3 * t['not_step'] / n_s:.2f} ms/step)"
    )


def print_messaging(inp: dict[str, Any], srv: dict[str, Any], trained: dict[str, Any]) -> None:
    a, b = loop_rate(inp), loop_rate(srv)
    if not a or not b:
        print("\n(no-update variant unavailable)")
        return
    rt, rt_train = round_trips(srv), round_trips(trained)
    delta = 1e3 / b - 1e3 / a
    print("\nmessaging alone (both warm-ups longer than the run: no updates, no weights):\n")
    print(
        "| run | in-process ms/step | services ms/step | Δ ms/step | round trips/step | "
        "Δ per round trip ms |"
    )
    print("|---|---:|---:|---:|---:|---:|")
    print(
        f"| no updates | {1e3 / a:.2f} | {1e3 / b:.2f} | {delta:+.2f} | {rt['total']:.2f} | "
        f"{delta / max(rt['total'], 1e-9):.2f} |"
    )
    print(
        f"\nround trips per executed step in the training run: {rt_train['commands']:.2f} "
        f"command→observation, {rt_train['act_score']:.2f} act/score queries, "
        f"≤ {rt_train['transitions']:.2f} transitions queries, {rt_train['weights']:.2f} weights "
        f"pushes (no-update run: {rt['commands']:.2f}, {rt['act_score']:.2f}, "
        f"≤ {rt['transitions']:.2f}, {rt['weights']:.2f})"
    )


def print_realtime(r: dict[str, Any], steps: int) -> None:
    sim, w, polls = r["sim"], r.get("window"), r["polls"]
    lat = sim.get("commands_latency_ms", {})
    duration = w["loop_s"] if w else None
    executed = int(sim.get("steps", r["summary"].get("steps", 0)) or 0)
    print(f"\n### realtime, {steps} steps at 20 Hz, DREDQ + EBSAC learners on the same cores\n")
    print("| metric | value | goal |")
    print("|---|---:|---|")
    rate = executed / duration if duration else None
    print(
        f"| control rate: executed steps / loop duration | {executed} / {_f(duration)} s = "
        f"{_f(rate, '.2f')} Hz | 20 Hz |"
    )
    print(
        f"| obs→command at the robot p50 / p99 / max (ms, n={lat.get('latency_n', 0)}) | "
        f"{_f(lat.get('latency_ms_p50'), '.2f')} / {_f(lat.get('latency_ms_p99'), '.2f')} / "
        f"{_f(lat.get('latency_ms_max'), '.2f')} | p99 < 10 ms |"
    )
    print(f"| missed deadlines (deadman stops) | {sim.get('deadman', '-')} | 0 |")
    for role in ("forward", "reset"):
        updates = r["learners"][role].get("updates")
        ups = updates / duration if updates is not None and duration else None
        seen = [p["learner"][role]["updates_per_s"] for p in polls if role in p.get("learner", {})]
        peak = max(seen) if seen else None
        print(
            f"| {role} learner: updates / duration (peak updates/s in /api/status) | "
            f"{_f(updates, 'd')} / {_f(duration)} s = {_f(ups)} ({_f(peak)}) | |"
        )
    sup50 = [p["latency_ms_p50"] for p in polls if p.get("latency_ms_p50") is not None]
    sup99 = [p["latency_ms_p99"] for p in polls if p.get("latency_ms_p99") is not None]
    if sup99:
        print(
            f"| supervisor obs received→command sent, last 1000 (ms): p50 median of polls / "
            f"p99 median of polls / worst p99 | {_median(sup50):.2f} / {_median(sup99):.2f} / "
            f"{max(sup99):.2f} | |"
        )
    lag = [
        p["learner"]["forward"]["policy_lag_updates"]
        for p in polls
        if "policy_lag_updates" in p.get("learner", {}).get("forward", {})
    ]
    if lag:
        print(
            f"| forward policy lag (updates; mean of the last 100, median / max of polls) | "
            f"{_median(lag):.1f} / {max(lag):.1f} | |"
        )
    missed = max((p.get("missed_replies", 0) or 0 for p in polls), default=None)
    if not polls:
        missed = None
    print(f"| requests without an answer (supervisor `missed_replies`) | {_f(missed, 'd')} | 0 |")
    print(
        f"| wall incl. start-up (start-up) | {r['wall_s']:.1f} s ({_f(startup_s(r))} s) | |\n"
        f"| CPU ours / others (cores) | {r['cpu_ours']:.2f} / {r['cpu_others']:.2f} | |"
    )
    print(
        "\n(a learner gets UTD = 1 update per executed step of its role once past its warm-up: "
        "its updates/s cannot exceed the control rate)"
    )
    print(f"\nCPU during the loop, ms per executed step (cores): {cpu_line(r)}")
    print(f"\n{len(polls)} /api/status polls")


def _median(values: list[float]) -> float:
    v = sorted(values)
    return v[len(v) // 2] if len(v) % 2 else (v[len(v) // 2 - 1] + v[len(v) // 2]) / 2


def print_problems(runs: dict[str, dict[str, Any]]) -> None:
    for name, r in runs.items():
        problems = r.get("warnings") or {}
        if r.get("rc"):
            print(f"\n{name}: exit {r['rc']} (see {r['log']})")
        for service, lines in problems.items():
            print(f"\n{name} / {service}: {len(lines)} warnings or errors, first: {lines[0]}")


def machine_line() -> str:
    model = "?"
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    try:
        import torch

        gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "no GPU"
        torch_v = torch.__version__
    except ImportError:
        gpu, torch_v = "?", "?"
    return (
        f"machine: {os.cpu_count()} CPU cores ({model}), {gpu}; Python "
        f"{platform.python_version()}, torch {torch_v}"
    )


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
