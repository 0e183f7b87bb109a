"""`srrl train --framework srrl|external --config RUN/config.yaml`: an SRRL run's file gives every
field (to run an archived seed again); --set and the flags go on top; a flag that contradicts
the file is an error (until 2026-12-24 the file was silently ignored and the defaults ran)."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from shared import cli
from shared.cli.train import request_of
from shared.config import ConfigError, resolve_srrl
from shared.config.files import srrl_config_dict, write_config


def resolve(*argv: str):
    return resolve_srrl(request_of(cli.build_parser().parse_args(["train", *argv])))


def cli_file(path: Path) -> dict:
    return yaml.safe_load(path.read_text())


@pytest.fixture
def archived(tmp_path) -> Path:
    """The config.yaml of a small SAC + EBSAC run with a few fields off their defaults."""
    r = resolve(
        "--framework", "srrl", "--forward", "sac", "--profile", "small", "--steps", "1500",
        "--seed", "2", "--out", "x", "--set", "q_min=0.2", "--set", "forward.warmup_steps=300",
    )  # fmt: skip
    folder = tmp_path / "seed-2"
    folder.mkdir()
    write_config(folder, srrl_config_dict(r.run, r.agent, r.reset))
    return folder / "config.yaml"


def test_the_file_gives_every_field(archived):
    r = resolve("--framework", "srrl", "--config", str(archived), "--out", "again")
    assert srrl_config_dict(r.run, r.agent, r.reset) == cli_file(archived)
    assert (r.run.steps, r.run.seed, r.run.q_min) == (1500, 2, 0.2)
    assert (r.agent.agent, r.agent.hidden, r.agent.warmup_steps) == ("sac", (128, 128), 300)
    assert r.reset.agent == "ebsac" and r.folder == Path("again") and not r.resume


def test_set_and_flags_go_on_top_of_the_file(archived):
    r = resolve(
        "--framework", "srrl", "--config", str(archived), "--out", "again", "--steps", "900",
        "--seed", "5", "--set", "q_min=0.3", "--set", "reset.batch_size=32",
        "--env-set", "preset=paper",
    )  # fmt: skip
    assert (r.run.steps, r.run.seed, r.run.q_min) == (900, 5, 0.3)
    assert r.reset.batch_size == 32 and r.agent.warmup_steps == 300
    assert r.run.env_kwargs == {"preset": "paper"}


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--framework", "external"], "is a --framework srrl run, not external"),
        (["--framework", "srrl", "--forward", "dredq"], "--forward dredq: .* has sac"),
        (["--framework", "srrl", "--reset", "lnt"], "--reset lnt: .* has ebsac"),
        (["--framework", "srrl", "--profile", "small"], "--profile does not apply"),
        (["--framework", "srrl", "--set", "forward.utd=0"], "forward agent"),
        (["--framework", "srrl", "--set", "nonsense=1"], "--set nonsense: unknown"),
    ],
)
def test_a_flag_against_the_file_is_an_error(archived, argv, message):
    with pytest.raises(ConfigError, match=message):
        resolve(*argv, "--config", str(archived), "--out", "again")


def test_resume_refuses_another_file(archived):
    with pytest.raises(ConfigError, match="drop --config"):
        resolve("--resume", str(archived.parent), "--config", str(archived))


def test_resume_validates_the_device_it_sets(archived):
    folder = str(archived.parent)
    r = resolve("--resume", folder, "--set", "forward.device=cpu", "--set", "reset.device=cpu")
    assert r.resume and (r.agent.device, r.reset.device) == ("cpu", "cpu")
    assert r.agent.model_dump(mode="json") == {**cli_file(archived)["forward"], "device": "cpu"}
    with pytest.raises(ConfigError, match=r"reset agent: .* device 'gpu'"):
        resolve("--resume", folder, "--set", "reset.device=gpu")


def test_a_file_that_is_not_an_srrl_run_is_named(tmp_path):
    flat = tmp_path / "flat.yaml"
    flat.write_text("batch_size: 64\n")
    with pytest.raises(ConfigError, match="not an SRRL run configuration"):
        resolve("--framework", "srrl", "--config", str(flat), "--out", "again")
    with pytest.raises(ConfigError, match="cannot read"):
        resolve("--framework", "srrl", "--config", str(tmp_path / "none.yaml"), "--out", "x")


def test_the_command_runs_the_file_not_the_defaults(archived, tmp_path, caplog):
    """The bug as a user met it: `srrl train` with an archived seed's config.yaml."""
    out = tmp_path / "again"
    argv = ["train", "--framework", "srrl", "--config", str(archived), "--out", str(out)]
    assert cli.main([*argv, "--steps", "400", "--set", "eval_every=400"]) == 0
    ran = cli_file(out / "config.yaml")
    assert ran["forward"]["agent"] == "sac" and ran["forward"]["hidden"] == [128, 128]
    assert ran["run"]["q_min"] == 0.2 and ran["run"]["steps"] == 400
