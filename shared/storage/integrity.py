"""Did a run lose or duplicate experience? Per role, from the run folder alone: what the
supervisor sent (`outbox/<role>.idx`, one line "seq rows bridges" per transitions message:
executed steps and bridging rows) against what the learner holds in its newest checkpoint
(`checkpoints/learner-<role>.ckpt`: the seqs it stored, the rows, its weights version).
`missing`: messages sent that the learner does not hold (sent after its last stored seq, or
skipped by it in realtime); `duplicates`: rows it holds beyond the rows of the messages it holds.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .outbox import read_index
from .run_folder import RunFolder


def inspect_role(run: Path, role: str, robot: str, fleet: bool = False) -> dict[str, Any] | None:
    """One robot's transitions of `role`: its outbox (a fleet's: RUN/robots/<robot>/outbox)
    against the role's learner checkpoint (RUN/checkpoints: the fleet's one learner)."""
    from . import checkpoint  # (torch, for a learner's checkpoint: only when one is read)

    folder = RunFolder(run)
    sent = read_index((folder.robot(robot) if fleet else folder).outbox_index(role))
    ckpt_path = folder.learner_checkpoint(role)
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
    if "robots" in state:  # per robot (learner state version 2); one robot: the same totals
        counts = state["robots"].get(robot, dict.fromkeys(counts, 0))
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
    if fleet:  # the learner's replay holds every robot's rows: this robot's are what it stored
        out["buffer_rows"], out["replay_rows"] = out["replay_rows"], stored
    return out


def roles_in(run: Path) -> list[str]:
    """The roles a run folder has records of (an outbox index or a learner checkpoint)."""
    folder = RunFolder(run)
    sent = {p.stem for p in folder.outbox.glob("*.idx")}
    for robot in folder.robots():
        sent |= {p.stem for p in folder.robot(robot).outbox.glob("*.idx")}
    held = {p.stem.removeprefix("learner-") for p in folder.checkpoints.glob("learner-*.ckpt")}
    return sorted(sent | held)


def inspect_run(run: Path, robot: str = "r0") -> dict[str, Any]:
    """One robot's accounting per role; a fleet's run (RUN/robots/…) adds `robots`: every
    robot's, per role, and `roles` sums them."""
    fleet = RunFolder(run).fleet_of()
    if fleet is not None:  # one robot's folder of a fleet: that robot, against its learners
        name = Path(run).resolve().name
        roles = {r: v for r in roles_in(fleet.root)
                 if (v := inspect_role(fleet.root, r, name, True)) is not None}  # fmt: skip
        return {"run": str(run), "robot": name, "roles": roles}
    robots = RunFolder(run).robots()
    if not robots:
        roles = {r: v for r in roles_in(run) if (v := inspect_role(run, r, robot)) is not None}
        return {"run": str(run), "robot": robot, "roles": roles}
    per = {
        rb: {r: v for r in roles_in(run) if (v := inspect_role(run, r, rb, True)) is not None}
        for rb in robots
    }
    roles: dict[str, dict[str, Any]] = {}
    for accounts in per.values():
        for role, v in accounts.items():
            total = roles.setdefault(role, {})
            for k, n in v.items():
                if k in ("weights_version", "checkpoint", "buffer_rows"):
                    total[k] = n  # the one learner's
                elif isinstance(n, int) and k != "learner_last_seq":
                    total[k] = total.get(k, 0) + n
    return {"run": str(run), "robot": None, "robots": per, "roles": roles}
