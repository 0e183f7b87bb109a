"""`srrl archive DIR --out DEST`: an experiment's finished seeds, small enough for git.

A run folder holds checkpoints (MB each), TensorBoard files and the full metrics.jsonl; the report
needs only each seed's configuration and `eval` lines. The archive keeps, per finished seed
(`done.json` present), `config.yaml`, `done.json` and the eval lines of `metrics.jsonl` (a few KB),
plus the plan. `srrl report ARCHIVE` reads it as it reads the run folder, and copied back into an
`--out` folder the same `srrl experiment` command runs only the seeds still missing — a session
that loses its disk loses no finished seed (Table 1's CPU runs of 2026-12-18 lost their curves so).
Unfinished seeds are left out: without their checkpoints they could not resume.
"""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

from ..storage.run_folder import RunFolder
from .runs import eval_records


@dataclasses.dataclass(frozen=True)
class Archived:
    """What one archive call did: seeds written now, already there (unchanged), and unfinished."""

    written: list[str]
    kept: list[str]
    unfinished: list[str]


def eval_lines(metrics: Path) -> str:
    """The `eval` lines of a metrics.jsonl, as they are (a torn or foreign line is skipped)."""
    return "".join(text + "\n" for text, _ in eval_records(metrics))


def archive(out: Path, dest: Path) -> Archived:
    """Copy out's plan and its finished seeds' config, done.json and eval lines to dest."""
    out, dest = Path(out), Path(dest)
    if not out.is_dir():
        raise ValueError(f"{out} is not a folder")
    if dest.resolve() == out.resolve():
        raise ValueError("the archive must be another folder than the experiment's")
    written, kept, unfinished = [], [], []
    for seed_dir in sorted(out.glob("*/seed-*")):
        name = f"{seed_dir.parent.name}/{seed_dir.name}"
        src = RunFolder(seed_dir)
        if not src.done.is_file() or not src.config.is_file():
            unfinished.append(name)
            continue
        target = RunFolder(dest / name)
        files = {
            target.config: src.config.read_text(),
            target.done: src.done.read_text(),
            target.metrics: eval_lines(src.metrics),
        }
        if all(p.is_file() and p.read_text() == text for p, text in files.items()):
            kept.append(name)
            continue
        target.root.mkdir(parents=True, exist_ok=True)
        for path, text in files.items():
            path.write_text(text)
        written.append(name)
    if not written and not kept:
        raise ValueError(f"{out} holds no finished seed (DIR/<name>/seed-<s>/done.json)")
    if (out / "plan.yaml").is_file():
        shutil.copyfile(out / "plan.yaml", dest / "plan.yaml")
    return Archived(written, kept, unfinished)
