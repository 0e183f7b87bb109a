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
    check_out,
    check_resume_flags,
    env_kwargs,
    parse_pairs,
    profile_of,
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
    named = file_agent.pop("agent", None)
    if req.agent is not None and named is not None and req.agent != named:
        raise ConfigError(f"--agent {req.agent}: --config {req.config} is a {named} run")
    agent = req.agent or named
    if agent is None or (req.env is None and "env_id" not in run_fields):
        raise ConfigError("train needs --agent and --env (or a --config that names them)")
    if req.steps is None and "steps" not in run_fields:
        raise ConfigError("train needs --steps N (or a --config that gives them)")
    if req.out is None:
        raise ConfigError("train needs --out DIR (or --resume DIR)")
    check_out(req.out)
    file_sets, file_trainer = split_settings(agent, file_agent, f"--config {req.config}")
    agent_sets, trainer_sets = split_settings(agent, settings, "--set")
    agent_cfg = agent_from(agent, profile_of(req), {**file_sets, **agent_sets})
    given = {"env_id": req.env, "steps": req.steps, "seed": req.seed}
    run_fields.update(file_trainer, **trainer_sets)
    run_fields["env_kwargs"] = env_kwargs(req, run_fields.get("env_kwargs"))
    run_fields.update({k: v for k, v in given.items() if v is not None})
    run = validated(TrainConfig, run_fields, "run")
    return Resolved(run, agent_cfg, folder=req.out, resume=False)


def _resume_train(req: RunRequest, settings: dict[str, Any]) -> Resolved:
    check_resume_flags(req)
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
