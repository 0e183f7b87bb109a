"""The figure, report, experiment and eval commands' refusals as a user met them (a review,
2026-12-24): bad flags at the argparse level naming the flag, a folder of the wrong kind in one
line with exit status 2, before anything starts and with nothing left behind."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from shared import cli
from shared.config import resolve_srrl, resolve_train
from shared.config.files import srrl_config_dict, standalone_config_dict, write_config
from shared.storage import checkpoint
from shared.storage.run_folder import RunFolder


def refused_by_argparse(argv: list[str], capsys) -> str:
    with pytest.raises(SystemExit) as exit_:
        cli.build_parser().parse_args(argv)
    assert exit_.value.code == 2
    return capsys.readouterr().err


def srrl_folder(path: Path, learners: bool = True) -> Path:
    """An `srrl up` run's folder: config.yaml, and its learners' checkpoints (empty files)."""
    from shared.config import RunRequest

    r = resolve_srrl(RunRequest(framework="srrl", profile="small", steps=9))
    path.mkdir(parents=True)
    write_config(path, srrl_config_dict(r.run, r.agent, r.reset))
    if learners:
        RunFolder(path).checkpoints.mkdir()
        for role in ("forward", "reset"):
            RunFolder(path).learner_checkpoint(role).write_bytes(b"")
    return path


@pytest.mark.parametrize(
    ("flag", "value"), [("--nx", "0"), ("--nx", "-3"), ("--ny", "0"), ("--steps", "0")]
)
def test_heatmap_grid_and_steps_are_checked_by_argparse(flag, value, capsys):
    err = refused_by_argparse(["plot", "heatmap", "R", flag, value], capsys)
    assert f"argument {flag}: must be >= 1" in err


def test_report_reps_below_one_is_refused(capsys):
    assert "argument --reps: must be >= 1" in refused_by_argparse(
        ["report", "X", "--reps", "0"], capsys
    )


def test_heatmap_of_a_run_off_the_bay_is_one_line(tmp_path, caplog):
    from shared.config import RunRequest

    r = resolve_train(RunRequest(agent="sac", env="Pendulum-v1", steps=9, out=tmp_path))
    write_config(tmp_path, standalone_config_dict(r.run, r.agent))
    assert cli.main(["plot", "heatmap", str(tmp_path)]) == 2
    assert "is a run on Pendulum-v1: the heat map needs a srrl/ChargingBay-v0 run" in caplog.text


def test_heatmap_reads_an_up_runs_learner_checkpoints(tmp_path, caplog):
    up = srrl_folder(tmp_path / "up", learners=False)
    assert cli.main(["plot", "heatmap", str(up)]) == 2
    assert "has no checkpoint: the heat map needs a run folder of srrl train" in caplog.text
    assert "resume" not in caplog.text
    RunFolder(up).checkpoints.mkdir()
    weights = {"forward": {"w": np.arange(3.0)}, "reset": {"w": np.ones(2)}}
    for role, agent in weights.items():
        checkpoint.save(RunFolder(up).learner_checkpoint(role), "learner", {"agent": agent})
    from shared.eval.heatmap import _weights

    got = _weights(up, srrl=True)
    assert set(got) == {"forward", "reset"}
    np.testing.assert_array_equal(got["forward"]["w"], np.arange(3.0))


@pytest.mark.parametrize("suffix", [".png", ".jpg"])
def test_render_writes_the_format_its_extension_names(tmp_path, suffix):
    from PIL import Image

    out = tmp_path / f"bay{suffix}"
    assert cli.main(["render", "--seed", "0", "--out", str(out)]) == 0
    assert Image.open(out).format == {".png": "PNG", ".jpg": "JPEG"}[suffix]


def test_render_refuses_a_name_that_is_no_image(tmp_path, caplog):
    assert cli.main(["render", "--out", str(tmp_path / "bay.txt")]) == 2
    assert "expected an image file name" in caplog.text and not (tmp_path / "bay.txt").exists()


# --- srrl experiment -------------------------------------------------------------------------
def plan_file(tmp_path: Path, runs: str, name: str = "plan.yaml") -> Path:
    path = tmp_path / name
    path.write_text(f"seeds: [0]\nsteps: 10\nruns: {runs}\n")
    return path


@pytest.mark.parametrize(
    ("runs", "message"),
    [
        # each run's own `srrl train` command line, refused as `srrl train` refuses it
        ("{a: {agent: bogus}}", "run a: argument --agent: invalid choice: 'bogus'"),
        ("{b: {agent: sac, set: {utdd: 2}}}", "run b: --set: unknown key(s) ['utdd'] (did you"),
        ("{c: {framework: srrl, set: {forward.utdd: 2}}}", "run c: forward agent"),
        ("{d: {agent: sac, env_set: {nosuch: 1}}}", "run d: invalid charging-bay configuration"),
        ("{e: {framework: srrl, env: Pendulum-v1}}", "run e: env 'Pendulum-v1' takes no keyword"),
        ("{f: {agent: sac, env: NoSuchEnv-v0}}", "run f: cannot make env 'NoSuchEnv-v0'"),
    ],
)
def test_dry_run_resolves_every_run(tmp_path, caplog, capsys, runs, message):
    path = plan_file(tmp_path, runs)
    assert cli.main(["experiment", str(path), "--out", str(tmp_path / "d"), "--dry-run"]) == 2
    assert message in caplog.text and capsys.readouterr().out == ""
    assert cli.main(["experiment", str(path), "--out", str(tmp_path / "d")]) == 2
    assert not (tmp_path / "d").exists()  # nothing started


def test_plan_errors_are_one_line(tmp_path, caplog):
    path = plan_file(tmp_path, "{a: {agent: sac, stepz: 3}}")
    assert cli.main(["experiment", str(path), "--out", str(tmp_path / "d"), "--dry-run"]) == 2
    assert "runs.a.stepz: unknown key; did you mean 'steps'?" in caplog.text
    assert "errors.pydantic.dev" not in caplog.text and "\n" not in caplog.messages[-1]


def test_workers_must_not_be_negative(capsys):
    err = refused_by_argparse(["experiment", "p", "--out", "d", "--workers", "-2"], capsys)
    assert "argument --workers: must be >= 0" in err
    assert cli.build_parser().parse_args(["experiment", "p", "--out", "d", "--workers", "0"])


def test_slurm_without_slurm_is_one_line(tmp_path, caplog, monkeypatch):
    pytest.importorskip("submitit")
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    out = tmp_path / "d"
    argv = ["experiment", str(plan_file(tmp_path, "{a: {agent: sac}}")), "--out", str(out)]
    assert cli.main([*argv, "--executor", "slurm"]) == 2
    assert "--executor slurm needs SLURM (no srun on PATH)" in caplog.text
    assert not out.exists()
    assert cli.main([*argv, "--executor", "slurm", "--dry-run"]) == 0  # a listing runs nothing
    assert not out.exists()


def test_a_plan_may_be_edited_until_a_run_started(tmp_path, caplog):
    out = tmp_path / "d"
    out.mkdir()
    (out / "plan.yaml").write_text("seeds: [0]\nsteps: 10\nruns: {a: {agent: sca}}\n")
    fixed = plan_file(tmp_path, "{a: {agent: sac}}", "fixed.yaml")
    assert cli.main(["experiment", str(fixed), "--out", str(out), "--dry-run"]) == 0
    (out / "a" / "seed-0").mkdir(parents=True)
    (out / "a" / "seed-0" / "metrics.jsonl").write_text("")
    (out / "plan.yaml").write_text("seeds: [0]\nsteps: 10\nruns: {a: {agent: redq}}\n")
    assert cli.main(["experiment", str(fixed), "--out", str(out), "--dry-run"]) == 2
    assert "another plan (a differ)" in caplog.text


# --- srrl eval --------------------------------------------------------------------------------
def eval_argv(run: Path, *extra: str) -> list[str]:
    return ["eval", "--run", str(run), "--auto-ack", *extra]


def test_eval_of_a_folder_without_learner_checkpoints_starts_nothing(tmp_path, caplog):
    run = srrl_folder(tmp_path / "R", learners=False)
    assert cli.main(eval_argv(run)) == 2
    assert "learner-forward.ckpt: srrl eval needs the folder of an srrl up run" in caplog.text
    assert [p.name for p in run.iterdir()] == ["config.yaml"]  # no eval-sim-* folder


def test_eval_of_a_fleet_reads_the_fleets_learners(tmp_path, caplog):
    """FLEET or FLEET/robots/<id>: a robot's config.yaml, the fleet's learners (FLEET/checkpoints:
    one learner per role for every robot); here none yet, so refused naming where it looked."""
    fleet = tmp_path / "fleet"
    srrl_folder(fleet / "robots" / "r0", learners=False)
    (fleet / "checkpoints").mkdir()
    for run in (fleet, fleet / "robots" / "r0"):
        caplog.clear()
        assert cli.main(eval_argv(run)) == 2
        assert f"no {fleet / 'checkpoints' / 'learner-forward.ckpt'}" in caplog.text
        config, checkpoints, robot = RunFolder(run).trained()
        assert (config, checkpoints, robot) == (
            fleet / "robots" / "r0" / "config.yaml", fleet / "checkpoints", "r0")  # fmt: skip
    assert not list(fleet.rglob("eval-*"))


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--episodes", "0"], "argument --episodes: must be >= 1"),
        (
            ["--http-port", "99999"],
            "argument --http-port: '99999': a port is 0 (any free one) to 65535",
        ),
    ],
)
def test_eval_flags_are_checked_by_argparse(tmp_path, capsys, extra, message):
    assert message in refused_by_argparse(eval_argv(tmp_path, *extra), capsys)
