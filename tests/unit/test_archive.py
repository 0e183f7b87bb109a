"""`srrl archive DIR --out DEST`: finished seeds, small, restorable and reportable."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import yaml

from shared import cli
from shared.eval.plan import jobs, load_plan

PLAN = {"paper": "table1", "seeds": [0, 1], "steps": 200, "runs": {"sac": {"agent": "sac"}}}


def _experiment(root: Path) -> Path:
    """Seed 0 finished (with a checkpoint and TensorBoard files), seed 1 still running."""
    (root / "plan.yaml").parent.mkdir(parents=True)
    (root / "plan.yaml").write_text(yaml.safe_dump(PLAN, sort_keys=False))
    for seed, steps in ((0, (100, 200)), (1, (100,))):
        run = root / "sac" / f"seed-{seed}"
        (run / "checkpoints").mkdir(parents=True)
        (run / "checkpoints" / "step-100.pt").write_bytes(b"\0" * 4096)
        (run / "tb").mkdir()
        (run / "config.yaml").write_text(yaml.safe_dump({"run": {}, "agent": {"agent": "sac"}}))
        lines = []
        for step in steps:
            lines += [{"kind": "update", "step": step, "loss": 1.0}]
            lines += [{"kind": "eval", "step": step, "return_mean": 5.0 + seed, "violations": 2}]
        text = "".join(json.dumps(x) + "\n" for x in lines) + '{"kind": "ev'  # a torn last line
        (run / "metrics.jsonl").write_text(text)
    (root / "sac" / "seed-0" / "done.json").write_text('{"name": "sac", "seed": 0}')
    return root


def test_archive_keeps_config_done_and_eval_lines_of_finished_seeds(tmp_path):
    out = _experiment(tmp_path / "runs")
    dest = tmp_path / "docs" / "runs"
    assert cli.main(["archive", str(out), "--out", str(dest)]) == 0
    assert sorted(p.relative_to(dest).as_posix() for p in dest.rglob("*") if p.is_file()) == [
        "plan.yaml",
        "sac/seed-0/config.yaml",
        "sac/seed-0/done.json",
        "sac/seed-0/metrics.jsonl",
    ]  # no checkpoints, no TensorBoard, no unfinished seed
    lines = [json.loads(t) for t in (dest / "sac/seed-0/metrics.jsonl").read_text().splitlines()]
    assert [(x["kind"], x["step"]) for x in lines] == [("eval", 100), ("eval", 200)]
    # Again: nothing changes, and a report reads the archive as it reads the run folder.
    assert cli.main(["archive", str(out), "--out", str(dest)]) == 0
    assert cli.main(["report", str(dest), "--reps", "50"]) == 0
    assert "5.00" in (dest / "report" / "table1.md").read_text()


def test_an_archive_copied_back_resumes_only_the_missing_seeds(tmp_path):
    out = _experiment(tmp_path / "runs")
    dest = tmp_path / "archive"
    assert cli.main(["archive", str(out), "--out", str(dest)]) == 0
    shutil.rmtree(out)  # the session's disk is gone
    shutil.copytree(dest, out)
    plan = load_plan(out / "plan.yaml")
    assert [(j.name, j.seed, j.done) for j in jobs(plan, out)] == [
        ("sac", 0, True),
        ("sac", 1, False),
    ]


def test_archive_of_nothing_finished_or_into_itself_is_a_usage_error(tmp_path):
    out = _experiment(tmp_path / "runs")
    assert cli.main(["archive", str(out), "--out", str(out)]) == 2
    (out / "sac" / "seed-0" / "done.json").unlink()
    assert cli.main(["archive", str(out), "--out", str(tmp_path / "a")]) == 2
    assert not (tmp_path / "a").exists()
    assert cli.main(["archive", str(tmp_path / "nope"), "--out", str(tmp_path / "a")]) == 2
