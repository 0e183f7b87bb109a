"""done.json's `attempts` and `from_step` (shared/eval/experiment.py), on run folders made by hand:
a run that starts over keeps its train.log, so its earlier attempts still count; a resume names
the step it resumes from, and says when it cannot tell."""

import json

import pytest

from shared.eval import experiment
from shared.eval.plan import jobs, load_plan
from shared.eval.provenance import UNRECORDED, run_version


@pytest.fixture
def job(tmp_path):
    path = tmp_path / "plan.yaml"
    path.write_text("seeds: [0]\nsteps: 600\nruns: {sac: {agent: sac, profile: small}}\n")
    (job,) = jobs(load_plan(path), tmp_path / "out")
    return job


def _done(job) -> dict:
    return json.loads((job.folder / "done.json").read_text())


def test_a_first_attempt_starts_from_step_0(job):
    argv, from_step = experiment.start_attempt(job)
    assert argv == job.argv and from_step == 0
    experiment.mark_done(job, 12.5, from_step)
    assert _done(job) | {"wall_s": 0} == {
        "name": "sac", "seed": 0, "steps": 600, "wall_s": 0, "from_step": 0, "attempts": 1,
        "code": [run_version()],
    }  # fmt: skip


def test_a_start_over_keeps_the_earlier_attempts_output(job):
    experiment.start_attempt(job)
    with (job.folder / "train.log").open("a") as log:
        log.write("the first attempt's output\n")
    (job.folder / "metrics.jsonl").write_text('{"kind": "step", "step": 10}\n')
    argv, from_step = experiment.start_attempt(job)  # killed before its first checkpoint
    assert argv == job.argv and from_step == 0
    assert not (job.folder / "metrics.jsonl").exists()  # the run itself starts over
    log = (job.folder / "train.log").read_text()
    assert "the first attempt's output" in log and log.count(experiment.ATTEMPT) == 2
    experiment.mark_done(job, 1.0, from_step)
    assert _done(job)["attempts"] == 2 and _done(job)["from_step"] == 0


def test_a_resume_starts_from_the_newest_step_file(job):
    experiment.start_attempt(job)
    checkpoints = job.folder / "checkpoints"
    checkpoints.mkdir()
    for name in ("step_150.pt", "step_300.pt", "latest.pt"):  # latest.pt: step_300's copy
        (checkpoints / name).write_bytes(b"")
    argv, from_step = experiment.start_attempt(job)
    assert argv == job.resume_argv() and from_step == 300
    experiment.mark_done(job, 1.0, from_step)
    assert _done(job)["attempts"] == 2 and _done(job)["from_step"] == 300


def test_latest_pt_alone_resumes_from_a_step_this_cannot_tell(job):
    (job.folder / "checkpoints").mkdir(parents=True)
    (job.folder / "checkpoints" / "latest.pt").write_bytes(b"")
    argv, from_step = experiment.start_attempt(job)
    assert argv == job.resume_argv() and from_step is None
    assert f"{experiment.ATTEMPT}? at" in (job.folder / "train.log").read_text()
    experiment.mark_done(job, 1.0, from_step)
    assert _done(job)["from_step"] is None


def test_done_json_names_every_code_version_the_attempts_ran(job):
    job.folder.mkdir(parents=True)
    with (job.folder / "train.log").open("w") as log:  # an attempt from before codes were noted,
        log.write(f"{experiment.ATTEMPT}0 at 2026-12-23 10:00:00\n")  # then one with another code
        log.write(f"{experiment.ATTEMPT}0 at 2026-12-23 11:00:00{experiment.CODE}0123456789ab\n")
    experiment.start_attempt(job)
    assert (
        (job.folder / "train.log")
        .read_text()
        .splitlines()[-1]
        .endswith(f"{experiment.CODE}{run_version()}")
    )
    experiment.mark_done(job, 1.0, 0)
    assert _done(job)["attempts"] == 3
    assert _done(job)["code"] == [UNRECORDED, "0123456789ab", run_version()]
