"""Resolving a run: profiles, a `--config` file, `--set key=value` pairs and the SRRL presets →
validated configurations (a standalone run: standalone.py; the digest every process of a
distributed run compares: run_spec.py).

    req = RunRequest(framework="srrl", profile="small", steps=20_000, out=Path("runs/x"),
                     settings=("q_min=0.05", "forward.utd=1"))
    srrl = resolve_srrl(req)              # SRRLRunConfig, forward and reset agent configs

Plain arguments in (a `RunRequest`, filled by the command line or a service's flags); nothing
here parses a command line. Errors are `ConfigError`s of one line that name the bad value and
what was expected; callers report them and exit with status 2.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from ..rl.config import TRAINER_KEYS, SACConfig, agent_config
from ..srrl.config import SRRLRunConfig
from ..storage.run_folder import RunFolder
from .files import read_srrl_config


class ConfigError(ValueError):
    """A bad setting or configuration file: reported in one line, exit status 2."""


# `--profile small` in SRRL runs also shortens the warm-ups, the phases and the abort threshold,
# so that a few hundred steps (the `srrl up` demo, the services' tests) show learning, soft and
# hard resets and early aborts; --set overrides each. The paper profile keeps SPEC §3's numbers.
SMALL_RUN = {
    "forward_step_limit": 100,
    "reset_step_limit": 50,
    "abort_min_reset_steps": 100,
    "log_every": 100,
    "eval_every": 1000,
    "checkpoint_every": 1000,
}
SMALL_AGENT = {
    "forward": {"warmup_steps": 100, "batch_size": 64},
    "reset": {"warmup_steps": 50, "batch_size": 64},
}
RESET_AGENTS = ("ebsac", "lnt")
_FLAGGED = ("framework", "env_id", "env_kwargs", "steps", "seed")  # set by flags, not --set


@dataclasses.dataclass(frozen=True)
class RunRequest:
    """What a user asked for, as plain values (the flags of `srrl train` / `srrl up`)."""

    framework: str = "standalone"  # standalone (one agent, classic resets) | srrl | external
    agent: str | None = None  # standalone
    forward: str | None = None  # srrl: dredq; external: sac
    reset: str | None = None  # srrl: ebsac or lnt
    profile: str = "paper"
    env: str | None = None  # gymnasium id
    env_kwargs: str | None = None  # a JSON object of gymnasium.make keyword arguments
    env_set: Sequence[str] = ()  # `key=value`, one gymnasium.make keyword argument each
    settings: Sequence[str] = ()  # `--set key=value`
    config: Path | None = None  # a run's config.yaml, or `key: value` lines
    steps: int | None = None
    seed: int | None = None
    out: Path | None = None
    resume: Path | None = None


@dataclasses.dataclass(frozen=True)
class Resolved:
    """A validated run: its configuration, the agents', its folder and whether it resumes."""

    run: Any  # TrainConfig or SRRLRunConfig
    agent: SACConfig  # standalone: the agent; SRRL: the forward agent
    reset: SACConfig | None = None  # SRRL: the reset agent (None with external resets)
    folder: Path | None = None
    resume: bool = False


# --- settings ------------------------------------------------------------------------------------
def parse_pairs(pairs: Sequence[str], flag: str = "--set") -> dict[str, Any]:
    """`key=value` strings → dict, each value parsed as YAML (`[64, 64]`, `2`, `cpu`, `true`)."""
    import yaml

    out: dict[str, Any] = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        if not sep or not key:
            raise ConfigError(f"{flag} expects key=value, got {pair!r}")
        try:
            out[key.strip()] = yaml.safe_load(text)
        except yaml.YAMLError as err:
            raise ConfigError(f"{flag} {key}: cannot parse {text!r} as a value: {err}") from None
    return out


def read_yaml(path: Path, flag: str = "--config") -> dict[str, Any]:
    import yaml

    try:
        data = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError) as err:
        raise ConfigError(f"{flag} {path}: {err}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{flag} {path}: expected a mapping of settings, got {type(data)}")
    return data


def split_settings(agent: str, settings: dict[str, Any], source: str) -> tuple[dict, dict]:
    """Route settings to (agent-config fields, TrainConfig fields); unknown keys are an error."""
    try:
        agent_fields = [k for k in type(agent_config(agent)).model_fields if k != "agent"]
    except ValueError as err:
        raise ConfigError(str(err)) from None
    unknown = sorted(set(settings) - set(agent_fields) - set(TRAINER_KEYS))
    if unknown:
        raise ConfigError(
            f"{source}: unknown key(s) {unknown} for agent {agent!r}; valid keys: "
            f"{', '.join(agent_fields)}; trainer: {', '.join(TRAINER_KEYS)}"
        )
    trainer = {k: v for k, v in settings.items() if k in TRAINER_KEYS}
    return {k: v for k, v in settings.items() if k not in TRAINER_KEYS}, trainer


def _env_kwargs(req: RunRequest, base: dict[str, Any] | None = None) -> dict[str, Any]:
    kwargs = dict(base or {})
    if req.env_kwargs is not None:
        try:
            given = json.loads(req.env_kwargs)
        except (TypeError, ValueError) as err:  # JSONDecodeError is a ValueError
            raise ConfigError(
                f"--env-kwargs expects a JSON object, got {req.env_kwargs!r}: {err}"
            ) from None
        if not isinstance(given, dict):
            raise ConfigError(f"--env-kwargs expects a JSON object, got {req.env_kwargs!r}")
        kwargs.update(given)
    kwargs.update(parse_pairs(req.env_set, "--env-set"))
    return kwargs


def _agent(name: str, profile: str, fields: dict[str, Any], role: str = "") -> SACConfig:
    try:
        return agent_config(name, profile, **fields)
    except ValueError as err:
        raise ConfigError(f"{role} agent: {err}" if role else str(err)) from None


def _validated(model: type, fields: dict[str, Any], what: str) -> Any:
    try:
        return model(**fields)
    except ValidationError as err:
        raise ConfigError(f"invalid {what} settings: {err}") from None


# --- SRRL: a forward and a reset agent (`srrl train --framework srrl|external`, `srrl up`) ------
def _route(settings: dict[str, Any], run_keys: list[str]) -> tuple[dict, dict, dict]:
    """--set keys → (run fields, forward.<field>, reset.<field>); anything else is an error."""
    run, roles = {}, {"forward": {}, "reset": {}}
    for key, value in settings.items():
        prefix, dot, field = key.partition(".")
        if dot and prefix in roles:
            roles[prefix][field] = value
        elif key in run_keys:
            run[key] = value
        else:
            raise ConfigError(
                f"--set {key}: unknown; SRRL runs take forward.<agent field>, reset.<agent field> "
                f"or one of {', '.join(run_keys)}"
            )
    return run, roles["forward"], roles["reset"]


def resolve_srrl(req: RunRequest) -> Resolved:
    """An SRRL pairing (or SAC with external resets): the profile and its SRRL presets < --set;
    with `config`: a run's config.yaml < --set < the flags (`_srrl_from_file`); with `resume`:
    the folder's config.yaml, a new --steps and --set of cadence or device."""
    run_keys = [k for k in SRRLRunConfig.model_fields if k not in _FLAGGED]
    run_sets, forward_sets, reset_sets = _route(parse_pairs(req.settings), run_keys)
    if req.resume is not None:
        if req.config is not None:
            raise ConfigError("--resume continues the folder's own config.yaml: drop --config")
        try:
            run_fields, forward, reset = read_srrl_config(RunFolder(req.resume).config)
        except (OSError, ValueError) as err:
            raise ConfigError(str(err)) from None
        if set(forward_sets) - {"device"} or set(reset_sets) - {"device"}:
            raise ConfigError("--resume can --set only forward.device, reset.device and cadence")
        forward = forward.model_copy(update=forward_sets)
        reset = None if reset is None else reset.model_copy(update=reset_sets)
        run_fields.update(run_sets, **({} if req.steps is None else {"steps": req.steps}))
        run = _validated(SRRLRunConfig, run_fields, "SRRL run")
        return Resolved(run, forward, reset, folder=req.resume, resume=True)
    if req.agent is not None:
        raise ConfigError("SRRL runs name their agents with --forward and --reset, not --agent")
    if req.framework not in ("srrl", "external"):
        raise ConfigError(f"framework must be srrl or external, got {req.framework!r}")
    if req.config is not None:
        return _srrl_from_file(req, run_sets, forward_sets, reset_sets)
    if req.steps is None:
        raise ConfigError("an SRRL run needs --steps N")
    small = req.profile == "small"
    if small:
        run_sets = {**SMALL_RUN, **run_sets}
        forward_sets = {**SMALL_AGENT["forward"], **forward_sets}
        reset_sets = {**SMALL_AGENT["reset"], **reset_sets}
    forward_name = req.forward or ("dredq" if req.framework == "srrl" else "sac")
    forward = _agent(forward_name, req.profile, forward_sets, "forward")
    reset = None
    if req.framework == "srrl":
        name = req.reset or "ebsac"
        if name not in RESET_AGENTS:
            raise ConfigError(f"reset agent must be one of {RESET_AGENTS}, got {name!r}")
        reset = _agent(name, req.profile, reset_sets, "reset")
    elif req.reset is not None or (reset_sets and not small):
        raise ConfigError("--framework external has no reset agent: drop --reset")
    run_fields = {
        "framework": req.framework,
        "env_id": req.env or "srrl/ChargingBay-v0",
        "env_kwargs": _env_kwargs(req),
        "steps": req.steps,
        "seed": req.seed or 0,
        **run_sets,
    }
    run = _validated(SRRLRunConfig, run_fields, "SRRL run")
    return Resolved(run, forward, reset, folder=req.out, resume=False)


def _srrl_from_file(req: RunRequest, run_sets: dict, forward_sets: dict, reset_sets: dict):
    """`--config` an SRRL run's config.yaml (every field, e.g. to run an archived seed again):
    the file < --set < the flags (--steps, --seed, --env, --env-kwargs, --env-set). A flag that
    names something else than the file (framework, agents, a profile) is an error, not ignored."""
    try:
        run_fields, forward, reset = read_srrl_config(req.config)
    except ValueError as err:
        raise ConfigError(f"--config: {err}") from None
    framework = run_fields.get("framework", "srrl")
    if framework != req.framework:
        raise ConfigError(
            f"--config {req.config} is a --framework {framework} run, not {req.framework}"
        )
    named = (("--forward", req.forward, forward), ("--reset", req.reset, reset))
    for flag, asked, agent in named:
        has = getattr(agent, "agent", None)  # (no reset agent: None)
        if asked is not None and asked != has:
            raise ConfigError(f"{flag} {asked}: --config {req.config} has {has}")
    if req.profile != "paper":
        raise ConfigError("--config gives every agent field: --profile does not apply")
    if reset is None and reset_sets:
        raise ConfigError(f"--config {req.config} has no reset agent: drop the reset.* settings")

    def merged(agent: SACConfig, sets: dict, role: str) -> SACConfig:
        return _agent(agent.agent, "paper", {**agent.model_dump(exclude={"agent"}), **sets}, role)

    forward = merged(forward, forward_sets, "forward")
    reset = None if reset is None else merged(reset, reset_sets, "reset")
    run_fields.update(run_sets)
    given = {"env_id": req.env, "steps": req.steps, "seed": req.seed}
    run_fields.update({k: v for k, v in given.items() if v is not None})
    run_fields["env_kwargs"] = _env_kwargs(req, run_fields.get("env_kwargs"))
    run = _validated(SRRLRunConfig, run_fields, "SRRL run")
    return Resolved(run, forward, reset, folder=req.out, resume=False)
