"""`srrl train`'s refusals as a user meets them: flags that contradict --config or --resume, a
missing --steps, an --out that is a file, an env that refuses a keyword, Ctrl-C — each one line
with exit status 2 (130 for Ctrl-C), nothing trained, no traceback (a user review, 2026-12-24)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from shared import cli
from shared.cli.train import request_of
from shared.config import ConfigError, resolve_srrl, resolve_train
from shared.config.files import srrl_config_dict, standalone_config_dict, write_config
from shared.train import standalone

PENDULUM = ["train", "--agent", "sac", "--profile", "small", "--env", "Pendulum-v1"]


def request(*argv: str):
    return request_of(cli.build_parser().parse_args(["train", *argv]))


@pytest.fixture
def sac_run(tmp_path) -> Path:
    """A standalone SAC run's folder: its config.yaml alone."""
    r = resolve_train(request(*PENDULUM[1:], "--steps", "300", "--out", "x"))
    folder = tmp_path / "sac"
    folder.mkdir()
    write_config(folder, standalone_config_dict(r.run, r.agent))
    return folder


@pytest.fixture
def srrl_run(tmp_path) -> Path:
    r = resolve_srrl(request("--framework", "srrl", "--profile", "small", "--steps", "9"))
    folder = tmp_path / "srrl"
    folder.mkdir()
    write_config(folder, srrl_config_dict(r.run, r.agent, r.reset))
    return folder


def test_agent_against_the_files_agent_is_refused(sac_run):
    with pytest.raises(ConfigError, match=r"--agent redq: .* is a sac run"):
        resolve_train(request("--config", str(sac_run / "config.yaml"), "--agent", "redq",
                              "--out", "y"))  # fmt: skip
    same = resolve_train(request("--config", str(sac_run / "config.yaml"), "--agent", "sac",
                                 "--out", "y"))  # fmt: skip
    assert same.agent.agent == "sac"


@pytest.mark.parametrize("profile", ["paper", "small"])
def test_any_explicit_profile_with_an_srrl_file_is_refused(srrl_run, profile):
    argv = ["--framework", "srrl", "--config", str(srrl_run / "config.yaml"), "--out", "a2"]
    with pytest.raises(ConfigError, match="--profile does not apply"):
        resolve_srrl(request(*argv, "--profile", profile))
    assert resolve_srrl(request(*argv)).agent.hidden == (128, 128)  # the file's, small


def test_standalone_profile_then_file_then_set(tmp_path):
    flat = tmp_path / "flat.yaml"
    flat.write_text("batch_size: 32\nutd: 3\n")
    argv = ["--agent", "sac", "--env", "Pendulum-v1", "--steps", "9", "--out", "x"]
    r = resolve_train(request(*argv, "--profile", "small", "--config", str(flat), "--set", "utd=2"))
    assert r.agent.hidden == (128, 128)  # the profile's
    assert (r.agent.batch_size, r.agent.utd) == (32, 2)  # the file's, then --set's
    assert resolve_train(request(*argv)).agent.hidden == (256, 256)  # no --profile: paper


@pytest.mark.parametrize(
    "extra", [["--profile", "paper"], ["--framework", "standalone"], ["--framework", "srrl"]]
)
def test_resume_refuses_profile_and_framework(sac_run, srrl_run, caplog, extra):
    for folder in (sac_run, srrl_run):
        caplog.clear()
        assert cli.main(["train", "--resume", str(folder), *extra]) == 2
        assert "--resume takes only --steps and --set" in caplog.text
        assert extra[0] in caplog.text


def test_resume_of_an_srrl_run_refuses_the_other_flags(srrl_run):
    with pytest.raises(ConfigError, match=r"--resume takes only .*--seed"):
        resolve_srrl(request("--resume", str(srrl_run), "--seed", "3"))


def test_reset_settings_without_a_reset_agent_are_refused():
    """--framework external has none: reset.* is refused (at `small` let through: the shipped
    small plans give every pairing one cadence, reset.* included, through one YAML anchor)."""
    argv = ["--framework", "external", "--steps", "10", "--out", "x"]
    with pytest.raises(ConfigError, match="no reset agent: drop --reset and reset"):
        resolve_srrl(request(*argv, "--set", "reset.utd=2"))
    assert resolve_srrl(request(*argv)).reset is None
    small = resolve_srrl(request(*argv, "--profile", "small", "--set", "reset.utd=2"))
    assert small.reset is None


@pytest.mark.parametrize(
    "setting, hint",
    [
        ("forwrd.batch_size=64", "(did you mean 'forward.batch_size'?)"),
        ("eval_ever=100", "(did you mean 'eval_every'?)"),
        ("forward.batchsize=64", "forward agent: invalid dredq configuration: batchsize: unknown "
                                 "key; did you mean 'batch_size'?"),
    ],
)  # fmt: skip
def test_an_srrl_runs_mistyped_setting_names_the_key_it_resembles(setting, hint):
    argv = ["--framework", "srrl", "--steps", "10", "--out", "x", "--set", setting]
    with pytest.raises(ConfigError) as err:
        resolve_srrl(request(*argv))
    assert hint in str(err.value), str(err.value)


def test_missing_steps_is_named(tmp_path, caplog):
    assert cli.main(["train", "--agent", "sac", "--env", "Pendulum-v1", "--out", "ns"]) == 2
    assert "train needs --steps N" in caplog.text


def test_an_out_that_is_a_file_is_refused(tmp_path, caplog):
    out = tmp_path / "c.yaml"
    out.write_text("x: 1\n")
    assert cli.main([*PENDULUM, "--steps", "100", "--out", str(out)]) == 2
    assert "is a file, not a folder" in caplog.text
    caplog.clear()
    srrl = ["train", "--framework", "srrl", "--profile", "small", "--steps", "100"]
    assert cli.main([*srrl, "--out", str(out)]) == 2
    assert "is a file, not a folder" in caplog.text


def test_a_keyword_the_env_refuses_is_named(tmp_path, caplog):
    out = tmp_path / "x7"
    argv = [*PENDULUM, "--steps", "100", "--out", str(out), "--env-set", "foo=5.0"]
    assert cli.main(argv) == 2
    assert "env 'Pendulum-v1' takes no keyword argument 'foo'" in caplog.text
    assert not out.exists()


def test_an_srrl_run_on_an_env_without_step_limit_is_refused(tmp_path, caplog):
    out = tmp_path / "s"
    argv = ["train", "--framework", "srrl", "--profile", "small", "--env", "Pendulum-v1"]
    assert cli.main([*argv, "--steps", "100", "--out", str(out)]) == 2
    assert "takes no keyword argument 'step_limit': SRRL runs pass step_limit=None" in caplog.text
    assert not out.exists()


def evals(folder: Path) -> list[dict]:
    lines = [json.loads(t) for t in (folder / "metrics.jsonl").read_text().splitlines()]
    return [{k: v for k, v in x.items() if "wall" not in k} for x in lines if x["kind"] == "eval"]


def test_ctrl_c_is_one_line_and_the_resume_is_the_uninterrupted_run(tmp_path, caplog, monkeypatch):
    argv = [*PENDULUM, "--steps", "300", "--set", "warmup_steps=100", "--set", "eval_every=300"]
    argv += ["--set", "checkpoint_every=100", "--set", "eval_episodes=1"]
    assert cli.main([*argv, "--out", str(tmp_path / "whole")]) == 0
    step = standalone.Trainer.step

    def interrupt_at_250(self):
        if self.p.step == 250:
            raise KeyboardInterrupt
        return step(self)

    monkeypatch.setattr(standalone.Trainer, "step", interrupt_at_250)
    cut = tmp_path / "cut"
    assert cli.main([*argv, "--out", str(cut)]) == 130
    assert f"the last checkpoint is at step 200: resume with srrl train --resume {cut}" in (
        caplog.text
    )
    assert "Traceback" not in caplog.text
    monkeypatch.setattr(standalone.Trainer, "step", step)
    assert cli.main(["train", "--resume", str(cut)]) == 0
    assert evals(cut) == evals(tmp_path / "whole")
