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
    roles = [r for rs in report.get("robots", {"": report["roles"]}).values() for r in rs.values()]
    bad = any(r["missing"] or r["duplicates"] or r["sent_duplicates"] for r in roles)
    if args.json:
        print(json.dumps({**report, "ok": not bad}, indent=1))
        return 1 if bad else 0
    fleet = "robots" in report
    who = f"a fleet of {len(report['robots'])} robots" if fleet else f"robot {args.robot}"
    print(f"run {run} ({who})")
    print("| robot | role | executed | bridges | replay rows | duplicates | missing | weights |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    per = report.get("robots", {})
    lines = [(rb, role, r) for rb, roles in per.items() for role, r in roles.items()]
    lines = lines if fleet else [(args.robot, role, r) for role, r in report["roles"].items()]
    if fleet:
        lines += [("all", role, r) for role, r in report["roles"].items()]
    for robot, role, r in lines:
        print(
            f"| {robot} | {role} | {r['executed']} | {r['bridges']} | {r.get('replay_rows')} | "
            f"{r['duplicates']} | {r['missing']} | {r.get('weights_version')} |"
        )
    print("NOT OK: experience missing or duplicated" if bad else "ok: nothing lost, nothing twice")
    return 1 if bad else 0


def add_inspect(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("inspect", help="a run's integrity: transitions sent vs in the learners")
    p.add_argument("run_dir", metavar="RUN_DIR", help="a run folder of `srrl up`")
    p.add_argument("--robot", default="r0", help="robot id (r0; a fleet's run: every robot)")
    p.add_argument("--json", action="store_true", help="machine-readable, per role")
    p.set_defaults(func=cmd_inspect)
