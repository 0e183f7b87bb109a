"""Resolving a standalone run (one agent, classic resets: `srrl train --agent …`): the profile <
a `--config` file < `--set` for the agent, the file's run section < the flags; or `--resume` a
run folder. The request, the errors and the helpers are settings.py's."""

from __future__ import annotations

from typing import Any

from ..rl.config import TRAINER_KEYS, TrainConfig
from ..storage.run_folder import RunFolder
from .files import read_config
from .settings import (
    ConfigError,
    Resolved,
    RunRequest,
    agent_from,
    env_kwargs,
    parse_pairs,
    read_yaml,
    split_settings,
    validated,
    with_settings,
)


def resolve_train(req: RunRequest) -> Resolved:
    """A standalone run: profile < --config file < --set for the agent; the file's run section <
    the flags. With `resume`: the folder's config.yaml, a new --steps and --set of the cadence or
    the device."""
    settings = parse_pairs(req.settings)
    if req.resume is not None:
        return _resume_train(req, settings)
    run_fields, file_agent = {}, {}
    if req.config is not None:
        data = read_yaml(req.config)
        if isinstance(data.get("agent"), dict) or isinstance(data.get("run"), dict):
            run_fields, file_agent = dict(data.get("run") or {}), dict(data.get("agent") or {})
        else:  # a flat mapping: the same keys as --set
            file_agent = dict(data)
    agent = req.agent or file_agent.pop("agent", None)
    file_agent.pop("agent", None)
    if agent is None or (req.env is None and "env_id" not in run_fields):
        raise ConfigError("train needs --agent and --env (or a --config that names them)")
    if req.out is None:
        raise ConfigError("train needs --out DIR (or --resume DIR)")
    file_sets, file_trainer = split_settings(agent, file_agent, f"--config {req.config}")
    agent_sets, trainer_sets = split_settings(agent, settings, "--set")
    agent_cfg = agent_from(agent, req.profile, {**file_sets, **agent_sets})
    given = {"env_id": req.env, "steps": req.steps, "seed": req.seed}
    run_fields.update(file_trainer, **trainer_sets)
    run_fields["env_kwargs"] = env_kwargs(req, run_fields.get("env_kwargs"))
    run_fields.update({k: v for k, v in given.items() if v is not None})
    run = validated(TrainConfig, run_fields, "run")
    return Resolved(run, agent_cfg, folder=req.out, resume=False)


def _resume_train(req: RunRequest, settings: dict[str, Any]) -> Resolved:
    given = {
        "--agent": req.agent,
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
    try:
        run_fields, agent_cfg = read_config(RunFolder(req.resume).config)
    except ValueError as err:
        raise ConfigError(str(err)) from None
    agent_sets, trainer_sets = split_settings(agent_cfg.agent, settings, "--set")
    if set(agent_sets) - {"device"}:
        raise ConfigError(f"--resume can --set only device and {', '.join(TRAINER_KEYS)}")
    run_fields.update(trainer_sets, **({} if req.steps is None else {"steps": req.steps}))
    agent_cfg = with_settings(agent_cfg, agent_sets)
    run = validated(TrainConfig, run_fields, "run")
    return Resolved(run, agent_cfg, folder=req.resume, resume=True)
