"""A fleet's speed on this machine, as a printed table (ratios within one run are what count).

Run: `python benchmarks/fleet.py [--robots 1 2 4 8] [--seconds 30] [--transport-only]`.

(a) `srrl up --robots N --pacing realtime --profile small --auto-ack` for each N: after every
    robot stepped, a window of `--seconds`: transitions/s reaching each learner, its updates/s,
    the policy lag (steps), the action latency p50/p99 at the robots (observation → next step
    command, the sims' own measure), missed deadlines (deadman stops) per robot, CPU per process
    kind (% of one core), the hard resets per robot and per 10 000 fleet steps.
(b) Transport into one learner-like subscriber from 8 publisher processes (each its own Zenoh
    session, spawn not fork): one-row Transitions of the small profile sent one per message, and
    batched (TransitionsBatch of 50, as the supervisor sends what is due together); the
    subscriber decodes every message and item as the learner does. And the decode cost per
    transition in one process.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import numpy as np

SRRL = str(Path(sys.executable).with_name("srrl"))
OBS_DIM, ACT_DIM = 302, 2  # the charging bay (300 rays + v, β), every profile


def fetch(url: str) -> dict:
    try:
        with urllib.request.urlopen(url, timeout=2.0) as r:
            return json.loads(r.read())
    except (OSError, ValueError):
        return {}


def children_cpu(parent: int) -> dict[int, tuple[str, float]]:
    """pid → (kind, CPU seconds so far) of every child of `parent` (`srrl up`'s processes)."""
    out, tick = {}, os.sysconf("SC_CLK_TCK")
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            words = [w.decode() for w in (proc / "cmdline").read_bytes().split(b"\0") if w]
            fields = (proc / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) != parent:
            continue
        module = next((w for w in words if w.startswith(("services.", "shared.cli"))), "?")
        kind = {"services.supervisor.fleet": "operator", "shared.cli": "router"}.get(
            module, module.split(".")[-1]
        )
        role = words[words.index("--role") + 1] if "--role" in words else ""
        out[int(proc.name)] = (f"{kind} {role}".strip(), (int(fields[11]) + int(fields[12])) / tick)
    return out


def fleet(n: int, seconds: float) -> dict:
    from shared.runtime.net import free_port

    port = free_port()
    run = Path(tempfile.mkdtemp(prefix=f"fleet{n}-"))
    cmd = [SRRL, "--log-level", "WARNING", "up", "--robots", str(n), "--pacing", "realtime"]
    cmd += ["--profile", "small"]
    cmd += ["--auto-ack", "--max-steps", "10000000", "--out", str(run / "run")]
    cmd += ["--http-port", str(port)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}/api/status"

    def status() -> dict:
        s = fetch(url)
        if s and "robots" not in s:  # one robot: its supervisor's own page
            one = {**s, "deadman_stops": s.get("deadman", 0), **(s.get("sim") or {})}
            s["robots"] = {s["robot"]: one}
        return s

    try:
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline:
            s = status()
            if len(s.get("robots", {})) == n and all(r["steps"] > 20 for r in s["robots"].values()):
                break
            time.sleep(1.0)
        else:
            raise RuntimeError(f"{n} robots did not all step within 180 s")
        s0, cpu0, t0 = status(), children_cpu(proc.pid), time.monotonic()
        time.sleep(seconds)
        s1, cpu1, t1 = status(), children_cpu(proc.pid), time.monotonic()
    finally:
        proc.terminate()
        proc.wait(30)
    dt = t1 - t0
    row = {"robots": n, "window_s": dt}
    for role in ("forward", "reset"):
        a, b = s0["learner"].get(role, {}), s1["learner"].get(role, {})
        row[f"{role}_upd_s"] = (b.get("updates", 0) - a.get("updates", 0)) / dt
        row[f"{role}_lag"] = b.get("policy_lag_steps")
    steps = sum(r["steps"] for r in s1["robots"].values()) - sum(
        r["steps"] for r in s0["robots"].values()
    )
    row["steps_s"] = steps / dt  # every executed step is one transition to one learner
    p50 = [r.get("latency_ms_p50") for r in s1["robots"].values() if r.get("latency_ms_p50")]
    p99 = [r.get("latency_ms_p99") for r in s1["robots"].values() if r.get("latency_ms_p99")]
    row["latency_p50_ms"] = float(np.median(p50)) if p50 else None
    row["latency_p99_ms"] = max(p99) if p99 else None
    row["missed"] = {r: x["deadman_stops"] for r, x in s1["robots"].items()}
    hr = {r: x["hard_resets"] for r, x in s1["robots"].items()}
    total = sum(r["steps"] for r in s1["robots"].values())
    row["hard_resets"] = hr
    row["hard_resets_per_10k"] = 1e4 * sum(hr.values()) / max(total, 1)
    kinds: dict[str, float] = {}
    for pid, (kind, used) in cpu1.items():
        if pid in cpu0:
            kinds[kind] = kinds.get(kind, 0.0) + 100 * (used - cpu0[pid][1]) / dt
    row["cpu_pct"] = {k: round(v, 1) for k, v in sorted(kinds.items())}
    return row


# --- (b) transport ---------------------------------------------------------------------------
def _transitions(seq: int, robot: str):
    from shared.transport.messages import Transitions

    rng = np.random.default_rng(seq)
    obs = rng.uniform(-1, 1, (2, OBS_DIM)).astype(np.float32)
    return Transitions(
        robot=robot, seq=seq, obs=obs[:1],
        action=rng.uniform(-1, 1, (1, ACT_DIM)).astype(np.float32),
        reward=np.zeros(1, np.float32), next_obs=obs[1:], done=np.zeros(1, np.float32),
        cost=np.zeros(1, np.float32), policy_version=np.zeros(1, np.int64), role="forward",
        train=True, role_steps=seq,
    )  # fmt: skip


def _publisher(endpoint: str, robot: str, count: int, batch: int, ready, go) -> None:
    from shared.transport.bus import Bus, session_config
    from shared.transport.keys import Keys
    from shared.transport.messages import TransitionsBatch, encode

    bus = Bus(f"pub-{robot}", session_config("peer", [], [endpoint]))
    pub = bus.publisher(Keys(robot, "bench").transitions("forward"), "data")
    raws = [encode(_transitions(s, robot)) for s in range(1, count + 1)]
    while not pub.matching:
        time.sleep(0.01)
    ready.set()
    go.wait()
    for i in range(0, count, batch):
        part = raws[i : i + batch]
        if batch == 1:
            pub.put(part[0])
        else:
            items = {str(i + k + 1): r for k, r in enumerate(part)}
            pub.put(encode(TransitionsBatch(robot=robot, seq=i + 1, role="forward", items=items)))
    time.sleep(1.0)
    bus.close()


def transport(publishers: int, count: int, batch: int) -> dict:
    import queue

    from shared.runtime.net import free_port
    from shared.transport.bus import Bus, session_config
    from shared.transport.keys import Keys
    from shared.transport.messages import Decoder, Transitions, TransitionsBatch

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    bus = Bus("sub", session_config("peer", [endpoint], []))
    inbox = bus.subscribe(Keys("r0", "bench").transitions("forward"), queue.Queue())
    ctx = mp.get_context("spawn")
    go = ctx.Event()
    readies = [ctx.Event() for _ in range(publishers)]
    procs = [
        ctx.Process(target=_publisher, args=(endpoint, f"r{k}", count, batch, readies[k], go))
        for k in range(publishers)
    ]
    for p in procs:
        p.start()
    for r in readies:
        r.wait(60)
    decoder, got, t0 = Decoder(), 0, time.perf_counter()
    go.set()
    last = t0
    while got < publishers * count:
        try:
            _, _, raw = inbox.get(timeout=3.0)
        except queue.Empty:
            break
        msg = decoder(raw, Transitions, TransitionsBatch)
        if isinstance(msg, TransitionsBatch):
            got += sum(decoder(v, Transitions) is not None for v in msg.items.values())
        elif msg is not None:
            got += 1
        last = time.perf_counter()
    for p in procs:
        p.join(10)
    bus.close()
    return {"publishers": publishers, "batch": batch, "received": got,
            "sent": publishers * count, "per_s": got / max(last - t0, 1e-9)}  # fmt: skip


def decode_cost(batch: int, n: int = 20000) -> float:
    """µs per transition to decode (one-row Transitions, alone or in a batch of `batch`)."""
    from shared.transport.messages import Transitions, TransitionsBatch, decode, encode

    raws = [encode(_transitions(s, "r0")) for s in range(1, batch + 1)]
    items = {str(k + 1): r for k, r in enumerate(raws)}
    batched = TransitionsBatch(robot="r0", seq=1, role="forward", items=items)
    blob = raws[0] if batch == 1 else encode(batched)
    t0 = time.perf_counter()
    for _ in range(n // batch):
        msg = decode(blob, Transitions, TransitionsBatch)
        if batch > 1:
            for v in msg.items.values():
                decode(v, Transitions)
    return 1e6 * (time.perf_counter() - t0) / (n // batch * batch)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--robots", type=int, nargs="+", default=[1, 2, 4, 8])
    p.add_argument("--seconds", type=float, default=30.0)
    p.add_argument("--transport-only", action="store_true")
    p.add_argument("--json", type=Path, default=None, help="also write the rows here")
    args = p.parse_args()
    rows: dict = {"fleet": [], "transport": [], "decode_us": {}}
    if not args.transport_only:
        head = ["robots", "steps/s", "fwd upd/s", "reset upd/s", "lag fwd/reset (steps)",
                "latency p50/p99 ms", "missed", "hr per 10k", "CPU % by process kind"]  # fmt: skip
        print("| " + " | ".join(head) + " |")
        print("|" + "---:|" * 4 + "---|---|---:|---:|---|")
        for n in args.robots:
            r = fleet(n, args.seconds)
            rows["fleet"].append(r)
            cells = [
                n, f"{r['steps_s']:.1f}", f"{r['forward_upd_s']:.0f}", f"{r['reset_upd_s']:.0f}",
                f"{r['forward_lag'] or 0:.1f} / {r['reset_lag'] or 0:.1f}",
                f"{r['latency_p50_ms'] or 0:.1f} / {r['latency_p99_ms'] or 0:.1f}",
                sum(r["missed"].values()), f"{r['hard_resets_per_10k']:.1f}", r["cpu_pct"],
            ]  # fmt: skip
            print("| " + " | ".join(map(str, cells)) + " |", flush=True)
    print("\n| publishers | batch | transitions/s into one subscriber | received/sent |")
    print("|---:|---:|---:|---|")
    for batch in (1, 50):
        t = transport(8, 20000 if batch > 1 else 5000, batch)
        rows["transport"].append(t)
        print(
            f"| {t['publishers']} | {batch} | {t['per_s']:,.0f} | {t['received']}/{t['sent']} |",
            flush=True,
        )
    for batch in (1, 50):
        rows["decode_us"][batch] = decode_cost(batch)
    alone, batched = rows["decode_us"][1], rows["decode_us"][50]
    print(f"\ndecode per transition: {alone:.1f} µs alone, {batched:.1f} µs in a batch of 50")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
