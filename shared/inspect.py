"""`srrl inspect RUN_DIR [--json]`: did the run lose or duplicate experience?

Per role, from the run folder alone: what the supervisor sent (`outbox/<role>.idx`, one line
"seq rows bridges" per transitions message: executed steps and bridging rows) against what the
learner holds in its newest checkpoint (`checkpoints/learner-<role>.ckpt`: the seqs it stored,
the rows, its weights version). `missing`: messages sent that the learner does not hold (sent
after its last stored seq, or skipped by it in realtime); `duplicates`: rows it holds beyond the
rows of the messages it holds. Exit 1 when anything is missing or duplicated, 2 when the folder
holds no run.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

ROLES = ("forward", "reset")


def read_index(path: Path) -> list[tuple[int, int, int]]:
    """(seq, rows, bridges) per line; a torn last line (a crash mid-write) is skipped."""
    out = []
    if not path.exists():
        return out
    for line in path.read_text().splitlines():
        parts = line.split()
        if len(parts) == 3 and all(p.isdigit() for p in parts):
            out.append((int(parts[0]), int(parts[1]), int(parts[2])))
    return out


def inspect_role(run: Path, role: str, robot: str) -> dict[str, Any] | None:
    from . import checkpoint  # torch: not at import (`srrl --help` stays fast)

    sent = read_index(run / "outbox" / f"{role}.idx")
    ckpt_path = run / "checkpoints" / f"learner-{role}.ckpt"
    if not sent and not ckpt_path.exists():
        return None
    out: dict[str, Any] = {
        "messages": len(sent),
        "executed": sum(rows - bridges for _, rows, bridges in sent),
        "bridges": sum(bridges for _, _, bridges in sent),
    }
    seqs = [seq for seq, _, _ in sent]
    out["sent_duplicates"] = len(seqs) - len(set(seqs))
    if not ckpt_path.exists():
        out.update(replay_rows=None, duplicates=0, missing=len(sent), weights_version=None)
        out["checkpoint"] = "none"
        return out
    state = checkpoint.load(ckpt_path, "learner")
    last = int(state["last_seq"].get(robot, 0))
    counts = state["counts"]
    held_rows = sum(rows for seq, rows, _ in sent if seq <= last)
    stored = int(counts["received"])
    skipped = int(counts["missing"])  # realtime: seqs it never got (lockstep refuses gaps)
    out.update(
        replay_rows=int(state["buffer"]["size"]),
        stored_rows=stored,
        learner_last_seq=last,
        missing=max(0, len(sent) - last) + skipped,
        duplicates=max(0, stored - held_rows) if not skipped else 0,
        weights_version=int(state["agent"]["updates"]),
        resends_refused=int(counts["duplicates"]),
        checkpoint=str(ckpt_path),
    )
    return out


def inspect_run(run: Path, robot: str = "r0") -> dict[str, Any]:
    roles = {r: v for r in ROLES if (v := inspect_role(run, r, robot)) is not None}
    return {"run": str(run), "robot": robot, "roles": roles}


def cmd_inspect(args: argparse.Namespace) -> int:
    from . import checkpoint

    run = Path(args.run_dir)
    try:
        report = inspect_run(run, args.robot)
    except checkpoint.CheckpointError as err:
        print(f"srrl inspect: {err}")
        return 2
    if not report["roles"]:
        print(f"srrl inspect: {run} holds no outbox and no learner checkpoint")
        return 2
    roles = report["roles"].values()
    bad = any(r["missing"] or r["duplicates"] or r["sent_duplicates"] for r in roles)
    if args.json:
        print(json.dumps({**report, "ok": not bad}, indent=1))
        return 1 if bad else 0
    print(f"run {run} (robot {args.robot})")
    print("| role | executed | bridges | replay rows | duplicates | missing | weights version |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for role, r in report["roles"].items():
        print(
            f"| {role} | {r['executed']} | {r['bridges']} | {r['replay_rows']} | "
            f"{r['duplicates']} | {r['missing']} | {r['weights_version']} |"
        )
    print("NOT OK: experience missing or duplicated" if bad else "ok: nothing lost, nothing twice")
    return 1 if bad else 0


def add_inspect(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("inspect", help="a run's integrity: transitions sent vs in the learners")
    p.add_argument("run_dir", metavar="RUN_DIR", help="a run folder of `srrl up`")
    p.add_argument("--robot", default="r0", help="robot id (r0)")
    p.add_argument("--json", action="store_true", help="machine-readable, per role")
    p.set_defaults(func=cmd_inspect)
