"""`srrl inspect RUN_DIR [--json]`: did the run lose or duplicate experience (the accounting is
shared/storage/integrity.py)? Exit 1 when anything is missing or duplicated, 2 when the folder
holds no run."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def cmd_inspect(args: argparse.Namespace) -> int:
    from shared.storage import checkpoint
    from shared.storage.integrity import inspect_run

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
