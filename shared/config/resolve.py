"""Resolving an SRRL run (`srrl train --framework srrl|external`, `srrl up`): the profile and
its SRRL presets, a run's config.yaml, `--set key=value` pairs → validated configurations (what
every resolution shares: settings.py; a standalone run: standalone.py; the digest every process
of a distributed run compares: run_spec.py).

    req = RunRequest(framework="srrl", profile="small", steps=20_000, out=Path("runs/x"),
                     settings=("q_min=0.05", "forward.utd=1"))
    srrl = resolve_srrl(req)              # SRRLRunConfig, forward and reset agent configs

Plain arguments in (a `RunRequest`, filled by the command line or a service's flags); nothing
here parses a command line. Errors are `ConfigError`s of one line that name the bad value and
what was expected; callers report them and exit with status 2.
"""

from __future__ import annotations

from typing import Any

from ..env.config import closest
from ..srrl.config import SRRLRunConfig
from ..storage.run_folder import RunFolder
from .files import read_srrl_config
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
    validated,
    with_settings,
)

__all__ = ["ConfigError", "Resolved", "RunRequest", "parse_pairs", "resolve_srrl"]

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
            near = closest(prefix, roles) if dot else closest(key, run_keys)
            hint = f" (did you mean {near + dot + field if dot else near!r}?)" if near else ""
            raise ConfigError(
                f"--set {key}: unknown{hint}; SRRL runs take forward.<agent field>, reset.<agent "
                f"field> or one of {', '.join(run_keys)}"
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
        check_resume_flags(req)
        try:
            run_fields, forward, reset = read_srrl_config(RunFolder(req.resume).config)
        except (OSError, ValueError) as err:
            raise ConfigError(str(err)) from None
        if set(forward_sets) - {"device"} or set(reset_sets) - {"device"}:
            raise ConfigError("--resume can --set only forward.device, reset.device and cadence")
        forward = with_settings(forward, forward_sets, "forward")
        reset = None if reset is None else with_settings(reset, reset_sets, "reset")
        run_fields.update(run_sets, **({} if req.steps is None else {"steps": req.steps}))
        run = validated(SRRLRunConfig, run_fields, "SRRL run")
        return Resolved(run, forward, reset, folder=req.resume, resume=True)
    if req.agent is not None:
        raise ConfigError("SRRL runs name their agents with --forward and --reset, not --agent")
    if req.framework not in ("srrl", "external"):
        raise ConfigError(f"framework must be srrl or external, got {req.framework!r}")
    check_out(req.out)
    if req.config is not None:
        return _srrl_from_file(req, run_sets, forward_sets, reset_sets)
    if req.steps is None:
        raise ConfigError("an SRRL run needs --steps N")
    profile = profile_of(req)
    small = profile == "small"
    if small:
        run_sets = {**SMALL_RUN, **run_sets}
        forward_sets = {**SMALL_AGENT["forward"], **forward_sets}
        reset_sets = {**SMALL_AGENT["reset"], **reset_sets}
    forward_name = req.forward or ("dredq" if req.framework == "srrl" else "sac")
    forward = agent_from(forward_name, profile, forward_sets, "forward")
    reset = None
    if req.framework == "srrl":
        name = req.reset or "ebsac"
        if name not in RESET_AGENTS:
            raise ConfigError(f"reset agent must be one of {RESET_AGENTS}, got {name!r}")
        reset = agent_from(name, profile, reset_sets, "reset")
    elif req.reset is not None or (reset_sets and not small):
        # (at `small`, reset.* with external resets is let through: the shipped small plans give
        # every pairing one cadence, reset.* included, through one YAML anchor)
        raise ConfigError("--framework external has no reset agent: drop --reset and reset.*")
    run_fields = {
        "framework": req.framework,
        "env_id": req.env or "srrl/ChargingBay-v0",
        "env_kwargs": env_kwargs(req),
        "steps": req.steps,
        "seed": req.seed or 0,
        **run_sets,
    }
    run = validated(SRRLRunConfig, run_fields, "SRRL run")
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
    if req.profile is not None:  # even `paper`: the file's fields are not the paper profile's
        raise ConfigError("--config gives every agent field: --profile does not apply")
    if reset is None and reset_sets:
        raise ConfigError(f"--config {req.config} has no reset agent: drop the reset.* settings")

    forward = with_settings(forward, forward_sets, "forward")
    reset = None if reset is None else with_settings(reset, reset_sets, "reset")
    run_fields.update(run_sets)
    given = {"env_id": req.env, "steps": req.steps, "seed": req.seed}
    run_fields.update({k: v for k, v in given.items() if v is not None})
    run_fields["env_kwargs"] = env_kwargs(req, run_fields.get("env_kwargs"))
    run = validated(SRRLRunConfig, run_fields, "SRRL run")
    return Resolved(run, forward, reset, folder=req.out, resume=False)
