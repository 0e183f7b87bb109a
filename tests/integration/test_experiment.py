"""`srrl experiment` end to end (issue 10): a small plan of 2 configurations × 2 seeds through
the CLI, interrupted once and resumed, then reported; and one job through submitit's local
executor (the path a SLURM cluster takes)."""

from __future__ import annotations

import csv
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from shared.eval import experiment
from shared.eval.plan import jobs, load_plan
from shared.eval.provenance import run_version

PENDULUM = {"warmup_steps": 100, "eval_episodes": 1, "hidden": [16, 16]}
PLAN = {
    "seeds": [0, 1],
    "steps": 600,
    "runs": {
        "sac": {
            "agent": "sac",
            "profile": "small",
            "env": "Pendulum-v1",
            "set": {**PENDULUM, "eval_every": 300, "checkpoint_every": 150},
        },
        "external": {
            "framework": "external",
            "forward": "sac",
            "profile": "small",
            "set": {"forward_step_limit": 50, "eval_every": 300, "checkpoint_every": 150},
            "env_set": {"lidar_rays": 8},
        },
    },
}


def _experiment(plan: Path, out: Path, *more: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "shared.cli", "experiment", str(plan), "--out", str(out)]
    cmd += ["--progress-every", "1", *more]
    return subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)


def _lines(folder: Path) -> list[dict]:
    return [json.loads(x) for x in (folder / "metrics.jsonl").read_text().splitlines()]


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_small_experiment_interrupted_once_resumes_and_reports(tmp_path):
    plan_file, out = tmp_path / "plan.yaml", tmp_path / "out"
    plan_file.write_text(yaml.safe_dump(PLAN, sort_keys=False))
    all_jobs = jobs(load_plan(plan_file), out)
    proc = _experiment(plan_file, out)
    try:  # interrupt once some run has a checkpoint but has not finished
        deadline = time.monotonic() + 120
        while not any((j.folder / "checkpoints" / "latest.pt").is_file() for j in all_jobs):
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.05)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    assert not all(j.done for j in all_jobs)
    cut = [j.folder for j in all_jobs if j.folder.exists() and not j.done]  # stopped mid-run
    proc = _experiment(plan_file, out, "--archive", str(tmp_path / "kept"))
    _, err = proc.communicate(timeout=180)
    assert proc.returncode == 0, err
    kept = sorted(
        p.parent.relative_to(tmp_path / "kept").as_posix()
        for p in (tmp_path / "kept").glob("*/seed-*/done.json")
    )
    assert kept == ["external/seed-0", "external/seed-1", "sac/seed-0", "sac/seed-1"]
    assert "runs done" in err and "steps/s" in err and "ETA" in err
    for job in all_jobs:
        assert job.done
        steps = [r["step"] for r in _lines(job.folder) if r["kind"] == "eval"]
        assert steps == [300, 600]  # resumed exactly: no line twice, none missing
    # done.json says which attempt its wall time covers: a resumed run took 2, from a checkpoint.
    done = [json.loads((j.folder / "done.json").read_text()) for j in all_jobs]
    assert all(d["attempts"] in (1, 2) and d["from_step"] in (0, 150, 300, 450) for d in done)
    assert any(d["attempts"] == 2 and d["from_step"] > 0 for d in done), done
    assert all(d["attempts"] == 2 for d in done if d["from_step"] > 0), done
    cut_done = [d for j, d in zip(all_jobs, done, strict=True) if j.folder in cut]
    assert cut_done and all(d["attempts"] == 2 for d in cut_done), done  # a start over counts
    assert all(d["code"] == [run_version()] for d in done), done  # one code version
    # A finished plan is not rerun.
    assert experiment.run_local(all_jobs) == []
    from shared import cli

    assert cli.main(["report", str(out), "--reps", "100"]) == 0
    with (out / "report" / "summary.csv").open() as f:
        rows = {(r["run"], r["metric"]): r for r in csv.DictReader(f)}
    assert rows[("external", "hard_resets")]["n"] == "2"
    assert rows[("sac", "return_mean")]["n"] == "2"
    assert f"Code: {run_version()} (every seed)." in (out / "report" / "report.md").read_text()
    assert (out / "report" / "fig4.png").is_file() and (out / "report" / "table2.md").is_file()
    # The public code's post-training heat map, from a run folder's checkpoint.
    heat = ["plot", "heatmap", str(out / "external" / "seed-0"), "--nx", "3", "--ny", "2"]
    assert cli.main([*heat, "--steps", "10"]) == 0
    assert (out / "external" / "seed-0" / "heatmap.png").is_file()


@pytest.mark.timeout(180)
def test_submitit_local_executor_runs_a_job(tmp_path):
    plan = dict(PLAN, seeds=[3], steps=200, runs={"sac": PLAN["runs"]["sac"]})
    plan["runs"]["sac"] = {**plan["runs"]["sac"], "set": {**PENDULUM, "eval_every": 200}}
    plan_file = tmp_path / "plan.yaml"
    plan_file.write_text(yaml.safe_dump(plan))
    (job,) = jobs(load_plan(plan_file), tmp_path / "out")
    params = {"timeout_min": 5, "cpus_per_task": 1}
    assert experiment.run_submitit([job], tmp_path / "out", "local", params, 1.0) == []
    assert job.done
    assert [r["step"] for r in _lines(job.folder) if r["kind"] == "eval"] == [200]
    done = json.loads((job.folder / "done.json").read_text())
    assert (done["attempts"], done["from_step"], done["steps"]) == (1, 0, 200)
