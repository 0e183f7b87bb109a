"""The standalone trainer and `srrl train` / `srrl config show`: short runs, files, CLI errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from shared import cli
from shared.cli.train import request_of
from shared.config import ConfigError, resolve_train
from shared.config.files import read_config
from shared.rl import config as rl_config
from shared.rl.config import TrainConfig, agent_config
from shared.rl.envs import ActionMap
from shared.storage import checkpoint
from shared.train.standalone import DELTAS, train

pytestmark = pytest.mark.xdist_group("trainer")  # its module fixture, built once

RUN = TrainConfig(
    env_id="Pendulum-v1",
    steps=300,
    seed=1,
    eval_every=150,
    eval_episodes=2,
    checkpoint_every=150,
    log_every=100,
)
AGENT = agent_config("sac", "small", warmup_steps=100)


def records(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]


@pytest.fixture(scope="module")
def pendulum_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("pendulum")
    return out, train(RUN, AGENT, out)


def test_run_writes_every_file(pendulum_run):
    out, summary = pendulum_run
    assert (out / "config.yaml").is_file()
    assert list((out / "tb").glob("events.out.tfevents.*"))
    names = {p.name for p in (out / "checkpoints").iterdir()}
    assert names == {"step_150.pt", "step_300.pt", "latest.pt"}
    assert summary["step"] == 300 and summary["updates"] == 200  # UTD 1 after 100 warm-up steps
    assert summary["episodes"] == 1 and summary["violations"] == 0


def test_metrics_lines(pendulum_run):
    out, _ = pendulum_run
    lines = records(out)
    assert {r["kind"] for r in lines} == {"episode", "update", "eval"}
    episodes = [r for r in lines if r["kind"] == "episode"]
    assert episodes == [
        {
            "kind": "episode",
            "step": 200,
            "return": episodes[0]["return"],
            "length": 200,
            "violation": False,
        }
    ]  # Pendulum truncates at 200 steps
    updates = [r for r in lines if r["kind"] == "update"]
    assert [r["step"] for r in updates] == [200, 300]  # none at step 100: still warming up
    assert {"updates", "critic_loss", "actor_loss", "alpha", "entropy"} <= set(updates[0])
    evals = [r for r in lines if r["kind"] == "eval"]
    assert [r["step"] for r in evals] == [150, 300]
    for r in evals:
        assert set(r) == {"kind", "step", "return_mean", "return_std", "episodes", "returns"}
        assert r["episodes"] == 2 and len(r["returns"]) == 2
        assert r["return_mean"] == pytest.approx(np.mean(r["returns"]))


def test_config_yaml_round_trips(pendulum_run):
    out, _ = pendulum_run
    run, agent = read_config(out / "config.yaml")
    assert TrainConfig(**run) == RUN
    assert agent == AGENT and type(agent) is type(AGENT)


def test_buffer_keeps_agent_actions_and_terminated_only(pendulum_run):
    out, _ = pendulum_run
    state = checkpoint.load(out / "checkpoints" / "latest.pt", checkpoint.TRAINER)
    actions = state["buffer"]["action"]
    assert actions.shape == (300, 1)
    assert np.abs(actions).max() <= 1.0 and np.abs(actions).max() > 0.9  # not Pendulum's ±2
    assert not state["buffer"]["done"].any()  # the step-200 truncation is no terminal


def test_action_map_is_linear_onto_the_bounds():
    amap = ActionMap(gym.spaces.Box(-2.0, 2.0, (1,), np.float32))
    for a, expected in [(-1.0, -2.0), (0.0, 0.0), (1.0, 2.0), (0.25, 0.5)]:
        np.testing.assert_allclose(amap(np.array([a], np.float32)), [expected], rtol=1e-6)
    skewed = ActionMap(
        gym.spaces.Box(np.array([0.0, -3.0]), np.array([1.0, 1.0]), dtype=np.float64)
    )
    np.testing.assert_allclose(skewed(np.array([-1.0, 1.0])), [0.0, 1.0])
    np.testing.assert_allclose(skewed(np.array([0.0, 0.0])), [0.5, -1.0])
    unit = ActionMap(gym.spaces.Box(-1.0, 1.0, (2,), np.float32))
    a = np.array([0.3, -0.7], np.float32)
    np.testing.assert_array_equal(unit(a), a)  # ±1 bounds: the agent's action, bit for bit


def test_spaces_and_examples_are_checked(tmp_path):
    with pytest.raises(ValueError, match="continuous Box"):
        train(RUN.model_copy(update={"env_id": "CartPole-v1"}), AGENT, tmp_path / "a")
    with pytest.raises(ValueError, match="sample_success_examples"):
        train(RUN, agent_config("ebsac", "small", warmup_steps=10), tmp_path / "b")
    with pytest.raises(ValueError, match="Nope-v0"):
        train(RUN.model_copy(update={"env_id": "Nope-v0"}), AGENT, tmp_path / "c")
    assert not any(tmp_path.iterdir())  # a run that cannot start leaves no folder behind


def test_train_config_is_strict():
    with pytest.raises(ValueError, match="eval_evry"):
        TrainConfig(env_id="Pendulum-v1", steps=10, eval_evry=5)
    with pytest.raises(ValueError, match="steps"):
        TrainConfig(env_id="Pendulum-v1", steps=0)


def test_existing_run_is_not_overwritten_and_resume_past_the_end_is_a_no_op(pendulum_run):
    out, _ = pendulum_run
    with pytest.raises(ValueError, match="already holds a run"):
        train(RUN, AGENT, out)
    before = (out / "metrics.jsonl").read_bytes()
    assert train(RUN, AGENT, out, resume=True)["step"] == 300
    assert (out / "metrics.jsonl").read_bytes() == before
    with pytest.raises(ValueError, match="seed"):
        train(RUN.model_copy(update={"seed": 2}), AGENT, out, resume=True)


def test_charging_bay_eval_reports_violations_and_deviations(tmp_path):
    out = tmp_path / "bay"
    argv = ["train", "--agent", "sac", "--profile", "small", "--env", "srrl/ChargingBay-v0"]
    argv += ["--steps", "80", "--seed", "3", "--out", str(out), "--env-set", "lidar_rays=24"]
    argv += ["--env-kwargs", '{"lidar_noise_std": 0.0}', "--set", "warmup_steps=40"]
    argv += ["--set", "eval_every=80", "--set", "eval_episodes=2", "--set", "hidden=[32, 32]"]
    assert cli.main(argv) == 0
    (ev,) = [r for r in records(out) if r["kind"] == "eval"]
    assert {"violations", "eval_violations", *DELTAS} <= set(ev)
    episodes = [r for r in records(out) if r["kind"] == "episode"]
    assert ev["violations"] == sum(r["violation"] for r in episodes)
    run, agent = read_config(out / "config.yaml")
    assert run["env_kwargs"] == {"lidar_noise_std": 0.0, "lidar_rays": 24}
    assert run["eval_every"] == 80 and agent.hidden == (32, 32) and agent.warmup_steps == 40


def test_ebsac_trains_on_success_examples(tmp_path):
    run = TrainConfig(
        env_id="srrl/ChargingBay-v0",
        env_kwargs={"lidar_rays": 24},
        steps=40,
        eval_every=40,
        eval_episodes=1,
        log_every=20,
    )
    cfg = agent_config("ebsac", "small", warmup_steps=20, n_examples=16, hidden=(32, 32))
    summary = train(run, cfg, tmp_path)
    assert summary["updates"] == 20
    update = [r for r in records(tmp_path) if r["kind"] == "update"][-1]
    assert "q_example_mean" in update  # EBSAC's critic saw the examples
    state = checkpoint.load(tmp_path / "checkpoints" / "latest.pt", checkpoint.TRAINER)
    assert state["examples"]["observations"].shape == (16, 26)


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--set", "bogus=1"], "unknown key(s) ['bogus']"),
        (["--set", "utd=zero"], "utd"),
        (["--set", "utd=0"], "utd"),
        (["--set", "utd"], "expects key=value"),
        (["--set", "eval_every=-1"], "eval_every"),
        (["--env-kwargs", "[1, 2"], "--env-kwargs"),
    ],
)
def test_cli_rejects_bad_settings(tmp_path, caplog, extra, message):
    argv = ["train", "--agent", "sac", "--env", "Pendulum-v1", "--steps", "10"]
    assert cli.main([*argv, "--out", str(tmp_path / "run"), *extra]) == 2
    assert message in caplog.text
    assert not (tmp_path / "run").exists()


def test_cli_unknown_key_lists_the_valid_ones(tmp_path, caplog):
    argv = ["train", "--agent", "dredq", "--env", "Pendulum-v1", "--steps", "10"]
    assert cli.main([*argv, "--out", str(tmp_path), "--set", "kapa=0.1"]) == 2
    assert "kappa" in caplog.text and "eval_every" in caplog.text


def test_cli_resume_takes_only_steps_and_set(tmp_path, caplog):
    assert cli.main(["train", "--resume", str(tmp_path), "--agent", "sac"]) == 2
    assert "--resume takes only" in caplog.text
    assert cli.main(["train", "--resume", str(tmp_path / "missing")]) == 2


def test_config_show_prints_the_table(capsys):
    assert cli.main(["config", "show", "--agent", "dredq", "--profile", "small"]) == 0
    rows = capsys.readouterr().out.splitlines()
    assert rows[0].split() == ["field", "value", "meaning"]
    (row,) = [r for r in rows if r.startswith("n_critics ")]
    assert row.split()[1] == "4"
    (row,) = [r for r in rows if r.startswith("kappa ")]
    assert row.split()[1] == "0.01" and "quantile Huber" in row
    (row,) = [r for r in rows if r.startswith("hidden ")]
    assert "[128, 128]" in row


def test_config_show_of_an_srrl_run_is_what_srrl_up_resolves(capsys, caplog):
    """The `small` profile's SRRL presets (shorter phases, warm-ups, batches) are the run's and
    the agents', not `config show --agent`'s (SPEC's): shown per section, --set on top."""
    argv = ["config", "show", "--framework", "srrl", "--profile", "small", "--set", "q_min=0.2"]
    assert cli.main([*argv, "--set", "reset.warmup_steps=70"]) == 0
    text = capsys.readouterr().out
    run, forward, reset = text.split("\n# ")[0], *text.split("\n# ")[1:]
    value = {s: {r.split()[0]: r.split()[1] for r in b.splitlines()[2:] if r.strip()}
             for s, b in (("run", run), ("forward", forward), ("reset", reset))}  # fmt: skip
    assert run.startswith("# run") and forward.startswith("forward: dredq")
    assert reset.startswith("reset: ebsac")
    assert value["run"]["reset_step_limit"] == "50" and value["run"]["q_min"] == "0.2"
    assert value["forward"]["batch_size"] == "64" and value["reset"]["warmup_steps"] == "70"
    assert cli.main(["config", "show", "--framework", "external", "--forward", "sac"]) == 0
    assert "# reset" not in capsys.readouterr().out
    assert cli.main(["config", "show"]) == 2 and "--agent NAME, or --framework" in caplog.text


def test_cli_choices_are_the_librarys():
    train_parser = cli.build_parser()._subparsers._group_actions[0].choices["train"]
    choices = {a.dest: a.choices for a in train_parser._actions if a.choices}
    assert tuple(choices["agent"]) == rl_config.AGENTS
    assert tuple(choices["profile"]) == rl_config.PROFILES


def test_cli_help_does_not_import_torch():
    code = "import sys, shared.cli; shared.cli.build_parser(); print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def resolve(*argv: str):
    r = resolve_train(request_of(cli.build_parser().parse_args(["train", *argv])))
    return r.run, r.agent, r.folder, r.resume


def test_cli_config_file_then_set(pendulum_run, tmp_path):
    out, _ = pendulum_run
    run, agent, where, resume = resolve("--config", str(out / "config.yaml"), "--out", "new")
    assert (run, agent, where, resume) == (RUN, AGENT, Path("new"), False)  # a run's config.yaml
    flat = tmp_path / "flat.yaml"
    flat.write_text("utd: 3\nhidden: [16, 16]\nlog_every: 7\n")
    argv = ["--agent", "dredq", "--env", "Pendulum-v1", "--steps", "9", "--out", "x"]
    run, agent, _, _ = resolve(*argv, "--config", str(flat), "--set", "utd=2")
    assert agent.agent == "dredq" and agent.utd == 2 and agent.hidden == (16, 16)  # --set wins
    assert run.log_every == 7 and run.steps == 9
    flat.write_text("utd: 3\nbogus: 1\n")
    with pytest.raises(ConfigError, match="bogus"):
        resolve(*argv, "--config", str(flat))


def test_cli_resume_may_extend_steps_and_change_cadence_or_device(pendulum_run):
    out, _ = pendulum_run
    run, agent, where, resume = resolve(
        "--resume", str(out), "--steps", "900", "--set", "eval_every=300", "--set", "device=cpu"
    )
    assert resume and where == out and run.steps == 900 and run.eval_every == 300
    assert agent.device == "cpu" and agent.model_copy(update={"device": "auto"}) == AGENT
    with pytest.raises(ConfigError, match="only device"):
        resolve("--resume", str(out), "--set", "utd=2")
    with pytest.raises(ConfigError, match="device 'gpu'"):  # validated again, not copied in
        resolve("--resume", str(out), "--set", "device=gpu")


def test_stop_at_return_ends_the_run_at_the_first_eval_that_reaches_it(tmp_path):
    run = RUN.model_copy(update={"steps": 600, "stop_at_return": -1e9})  # any return reaches it
    summary = train(run, AGENT, tmp_path)
    evals = [r for r in records(tmp_path) if r["kind"] == "eval"]
    assert summary["step"] == 150 and [r["step"] for r in evals] == [150]
    assert (tmp_path / "checkpoints" / "latest.pt").exists()  # resumable from where it stopped
    with pytest.raises(ValueError):
        TrainConfig(env_id="Pendulum-v1", steps=10, stop_at_return=float("nan"))


def test_resuming_a_finished_run_reports_its_final_eval(tmp_path):
    """A final eval off the grid is written after the last checkpoint: the summary has it."""
    run = RUN.model_copy(update={"steps": 120, "eval_every": 100, "checkpoint_every": 100})
    done = train(run, AGENT, tmp_path)
    assert [r["step"] for r in records(tmp_path) if r["kind"] == "eval"] == [100, 120]
    assert train(run, AGENT, tmp_path, resume=True)["eval"] == done["eval"]
