"""benchmarks/services.py's tables: lockstep steps/s, where the time goes per step, the
messaging cost, the realtime run."""

from __future__ import annotations

import contextlib
import os
import platform
from pathlib import Path
from typing import Any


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
