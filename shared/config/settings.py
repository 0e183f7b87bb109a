"""What every resolution shares: the request (`RunRequest`), the result (`Resolved`), the one
error type (`ConfigError`), and the helpers that turn `key=value` pairs, a YAML file, an
`--env-kwargs` object and an agent's fields into validated values. resolve.py (SRRL runs) and
standalone.py (one agent) build on it; nothing here knows either kind of run."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from ..env.config import closest, one_line
from ..rl.config import TRAINER_KEYS, SACConfig, agent_config


class ConfigError(ValueError):
    """A bad setting or configuration file: reported in one line, exit status 2."""


@dataclasses.dataclass(frozen=True)
class RunRequest:
    """What a user asked for, as plain values (the flags of `srrl train` / `srrl up`)."""

    # standalone (one agent, classic resets) | srrl | external; None: not given (standalone)
    framework: str | None = None
    agent: str | None = None  # standalone
    forward: str | None = None  # srrl: dredq; external: sac
    reset: str | None = None  # srrl: ebsac or lnt
    profile: str | None = None  # paper | small; None: paper (an explicit one is told apart)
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


def profile_of(req: RunRequest) -> str:
    return req.profile or "paper"


def check_resume_flags(req: RunRequest) -> None:
    """`--resume DIR` continues the folder's own configuration: every flag but --steps and
    --set would be ignored, so it is refused."""
    given = {
        "--framework": req.framework,
        "--agent": req.agent,
        "--forward": req.forward,
        "--reset": req.reset,
        "--profile": req.profile,
        "--env": req.env,
        "--seed": req.seed,
        "--out": req.out,
        "--config": req.config,
        "--env-kwargs": req.env_kwargs,
        "--env-set": list(req.env_set) or None,
    }
    extra = [flag for flag, value in given.items() if value is not None]
    if extra:
        raise ConfigError(f"--resume takes only --steps and --set, not {extra}")


def check_out(out: Path | None) -> None:
    """A new run's folder may exist (empty, or for a resume) but must not be a file."""
    if out is not None and Path(out).exists() and not Path(out).is_dir():
        raise ConfigError(f"--out {out} is a file, not a folder: pick a folder for the run")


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


def strict_yaml(text: str) -> Any:
    """`yaml.safe_load`, but a key given twice in one mapping is an error: PyYAML keeps the last
    silently, so a second `ros2:` block in a site file dropped the first one's `connect`."""
    import yaml

    class Strict(yaml.SafeLoader):
        pass

    def mapping(loader: Strict, node: yaml.MappingNode, deep: bool = False) -> dict:
        seen: dict[Any, Any] = {}
        for key_node, _ in node.value:  # the keys written here (a merge `<<:` may be overridden)
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue
            key = loader.construct_object(key_node, deep=deep)
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"{key!r} is given twice (the first at line "
                    f"{seen[key].start_mark.line + 1})", key_node.start_mark)  # fmt: skip
            seen[key] = key_node
        return yaml.SafeLoader.construct_mapping(loader, node, deep)

    Strict.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, mapping)
    return yaml.load(text, Loader=Strict)  # (a SafeLoader: plain data only)


def read_yaml(path: Path, flag: str = "--config") -> dict[str, Any]:
    import yaml

    try:
        data = strict_yaml(Path(path).read_text())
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
        near = {k: closest(k, [*agent_fields, *TRAINER_KEYS]) for k in unknown}
        hint = ", ".join(f"{k!r} → {m!r}" for k, m in near.items() if m)
        raise ConfigError(
            f"{source}: unknown key(s) {unknown}{f' (did you mean {hint}?)' if hint else ''}"
            f" for agent {agent!r}; valid keys: "
            f"{', '.join(agent_fields)}; trainer: {', '.join(TRAINER_KEYS)}"
        )
    trainer = {k: v for k, v in settings.items() if k in TRAINER_KEYS}
    return {k: v for k, v in settings.items() if k not in TRAINER_KEYS}, trainer


def env_kwargs(req: RunRequest, base: dict[str, Any] | None = None) -> dict[str, Any]:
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


def agent_from(name: str, profile: str, fields: dict[str, Any], role: str = "") -> SACConfig:
    try:
        return agent_config(name, profile, **fields)
    except ValueError as err:
        raise ConfigError(f"{role} agent: {err}" if role else str(err)) from None


def validated(model: type, fields: dict[str, Any], what: str) -> Any:
    try:
        return model(**fields)
    except ValidationError as err:
        raise ConfigError(f"invalid {what} settings: {one_line(err, model)}") from None


def with_settings(agent: SACConfig, sets: dict[str, Any], role: str = "") -> SACConfig:
    """`agent` with `sets` applied, validated again as a whole (never a bare `model_copy`)."""
    return agent_from(agent.agent, "paper", {**agent.model_dump(exclude={"agent"}), **sets}, role)
