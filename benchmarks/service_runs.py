"""benchmarks/services.py's runs: the in-process trainer (plain or profiled) and `srrl up`, each
with its CPU sampled, its status polled and (optionally) a passive bus tap."""

from __future__ import annotations

import bisect
import contextlib
import json
import re
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from benchmarks.service_procs import CpuSampler, loop_window, read_json, run_process, srrl_command
from shared.runtime.net import fetch_json as fetch_status
from shared.runtime.net import free_port

SCRIPT = Path(__file__).with_name("services.py")  # its hidden mode runs `profiled_train`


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
        cmd = [sys.executable, str(SCRIPT), "--_profiled-train", *train_args(steps, out, sets)]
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
