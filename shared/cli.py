"""The `srrl` command line: one subcommand per task (`srrl render`, `srrl train`, `srrl config`)."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Sequence
from importlib import metadata
from pathlib import Path
from typing import Any

log = logging.getLogger("srrl")

PRESETS = ("paper", "carenv")  # = shared.env.config.PRESETS, kept here so `srrl -h` stays fast
RENDER_ACTION = (0.0, 0.3)  # (steer, throttle): straight ahead, gently, for `render --steps`
# = shared.rl.config.AGENTS/PROFILES and shared.rl.trainer.TRAINER_KEYS, kept here for `srrl -h`
AGENTS = ("sac", "redq", "dsac", "dredq", "wcsac", "ebsac", "lnt")
PROFILES = ("paper", "small")
TRAINER_KEYS = (
    "eval_every",
    "eval_episodes",
    "checkpoint_every",
    "log_every",
    "stop_at_return",
)


class UsageError(ValueError):
    """A bad command line or configuration file: reported in one line, exit status 2."""


def _version() -> str:
    try:
        return metadata.version("srrl")
    except metadata.PackageNotFoundError:  # run from a source tree that was never installed
        return "unknown"


def _non_negative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


# --- subcommands: each gets its parsed arguments and returns the exit status --------------------
def cmd_render(args: argparse.Namespace) -> int:
    """Reset the env, optionally drive a few steps, and write its bird's-eye view as a PNG."""
    from PIL import Image

    from shared.env import ChargingBayEnv

    env = ChargingBayEnv(preset=args.preset, render_mode="rgb_array")
    env.reset(seed=args.seed)
    taken = 0
    for _ in range(args.steps):
        _, _, terminated, truncated, info = env.step(RENDER_ACTION)
        taken += 1
        if terminated or truncated:
            why = "terminated" if terminated else "truncated"
            log.info("episode %s after %d steps (collision=%s)", why, taken, info["collision"])
            break
    rgb = env.render()
    out: Path = args.out
    out.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(rgb).save(out, format="PNG")
    s = env.state
    log.info(
        "wrote %s (%dx%d px, preset=%s, seed=%s, %d steps, pose x=%.2f y=%.2f theta=%.3f)",
        out,
        rgb.shape[1],
        rgb.shape[0],
        args.preset,
        args.seed,
        taken,
        s.x,
        s.y,
        s.theta,
    )
    return 0


def _add_render(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("render", help="write a bird's-eye PNG of the charging bay")
    p.add_argument("--preset", choices=PRESETS, default="paper", help="env preset (paper)")
    p.add_argument("--seed", type=int, default=None, help="reset seed (default: random)")
    p.add_argument("--out", type=Path, default=Path("bay.png"), help="PNG path (bay.png)")
    p.add_argument(
        "--steps",
        type=_non_negative_int,
        default=0,
        help=f"steps of action {list(RENDER_ACTION)} before drawing (0)",
    )
    p.set_defaults(func=cmd_render)


# --- train and config -------------------------------------------------------------------------
def _key_values(pairs: Sequence[str], flag: str) -> dict[str, Any]:
    """`key=value` strings → dict, each value parsed as YAML (`[64, 64]`, `2`, `cpu`, `true`)."""
    import yaml

    out: dict[str, Any] = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        if not sep or not key:
            raise UsageError(f"{flag} expects key=value, got {pair!r}")
        try:
            out[key.strip()] = yaml.safe_load(text)
        except yaml.YAMLError as err:
            raise UsageError(f"{flag} {key}: cannot parse {text!r} as a value: {err}") from None
    return out


def _split_settings(
    agent: str, settings: dict[str, Any], source: str
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Route settings to (agent-config fields, TrainConfig fields); unknown keys are an error."""
    from shared.rl.config import agent_config

    agent_fields = [k for k in type(agent_config(agent)).model_fields if k != "agent"]
    unknown = sorted(set(settings) - set(agent_fields) - set(TRAINER_KEYS))
    if unknown:
        raise UsageError(
            f"{source}: unknown key(s) {unknown} for agent {agent!r}; valid keys: "
            f"{', '.join(agent_fields)}; trainer: {', '.join(TRAINER_KEYS)}"
        )
    trainer = {k: v for k, v in settings.items() if k in TRAINER_KEYS}
    return {k: v for k, v in settings.items() if k not in TRAINER_KEYS}, trainer


def _read_yaml(path: Path) -> dict[str, Any]:
    import yaml

    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as err:
        raise UsageError(f"--config {path}: {err}") from None
    if not isinstance(data, dict):
        raise UsageError(f"--config {path}: expected a mapping of settings, got {type(data)}")
    return data


def _resolve_train(args: argparse.Namespace):
    """The command line → (TrainConfig, agent config, out dir, resume?), validated."""
    from pydantic import ValidationError

    from shared.rl.trainer import TrainConfig

    settings = _key_values(args.set, "--set")
    if args.resume is not None:
        run_fields, agent_cfg = _resolve_resume(args, settings)
    else:
        run_fields, agent_cfg = _resolve_new(args, settings)
    try:
        return (
            TrainConfig(**run_fields),
            agent_cfg,
            args.resume or args.out,
            args.resume is not None,
        )
    except ValidationError as err:
        raise UsageError(f"invalid run settings: {err}") from None


def _resolve_resume(args: argparse.Namespace, settings: dict[str, Any]):
    """The run folder's config.yaml, with a new --steps and --set of cadence or device."""
    from shared.rl.run_files import CONFIG_FILE, read_config

    given = ["agent", "env", "seed", "out", "config", "env_kwargs", "env_set"]
    extra = [f"--{f.replace('_', '-')}" for f in given if getattr(args, f) not in (None, [])]
    if extra:
        raise UsageError(f"--resume takes only --steps and --set, not {extra}")
    run_fields, agent_cfg = read_config(args.resume / CONFIG_FILE)
    agent_sets, trainer_sets = _split_settings(agent_cfg.agent, settings, "--set")
    if set(agent_sets) - {"device"}:
        raise UsageError(f"--resume can --set only device and {', '.join(TRAINER_KEYS)}")
    run_fields.update(trainer_sets, **({} if args.steps is None else {"steps": args.steps}))
    return run_fields, agent_cfg.model_copy(update=agent_sets)


def _resolve_new(args: argparse.Namespace, settings: dict[str, Any]):
    """Profile < --config file < --set for the agent; the file's run section < the flags."""
    from shared.rl.config import agent_config

    run_fields, file_agent = {}, {}
    if args.config is not None:
        data = _read_yaml(args.config)
        if isinstance(data.get("agent"), dict) or isinstance(data.get("run"), dict):
            run_fields, file_agent = dict(data.get("run") or {}), dict(data.get("agent") or {})
        else:  # a flat mapping: the same keys as --set
            file_agent = dict(data)
    agent = args.agent or file_agent.get("agent")
    file_agent.pop("agent", None)
    if agent is None or (args.env is None and "env_id" not in run_fields):
        raise UsageError("train needs --agent and --env (or a --config that names them)")
    if args.out is None:
        raise UsageError("train needs --out DIR (or --resume DIR)")
    file_sets, file_trainer = _split_settings(agent, file_agent, f"--config {args.config}")
    agent_sets, trainer_sets = _split_settings(agent, settings, "--set")
    try:
        agent_cfg = agent_config(agent, args.profile, **{**file_sets, **agent_sets})
    except ValueError as err:
        raise UsageError(str(err)) from None
    env_kwargs = dict(run_fields.get("env_kwargs") or {})
    if args.env_kwargs is not None:
        try:
            env_kwargs.update(json.loads(args.env_kwargs))
        except (TypeError, ValueError) as err:  # JSONDecodeError is a ValueError
            raise UsageError(
                f"--env-kwargs expects a JSON object, got {args.env_kwargs!r}: {err}"
            ) from None
    env_kwargs.update(_key_values(args.env_set, "--env-set"))
    given = {"env_id": args.env, "steps": args.steps, "seed": args.seed}
    run_fields.update(file_trainer, **trainer_sets, env_kwargs=env_kwargs)
    run_fields.update({k: v for k, v in given.items() if v is not None})
    return run_fields, agent_cfg


def cmd_train(args: argparse.Namespace) -> int:
    """Train one agent (classic resets) into --out, or an SRRL pairing (--framework srrl or
    external), or continue the run in --resume DIR."""
    from . import cli_srrl

    srrl = args.framework != "standalone"
    if args.resume is not None and cli_srrl.is_srrl_run(args.resume):
        srrl = True
    if srrl:
        try:
            settings = _key_values(args.set, "--set")
        except UsageError as err:
            log.error("%s", err)
            return 2
        return cli_srrl.cmd_train_srrl(args, settings)
    if args.forward is not None or args.reset is not None:
        log.error("--forward/--reset need --framework srrl or external")
        return 2
    try:
        run, agent_cfg, out, resume = _resolve_train(args)
    except ValueError as err:  # UsageError, or an unreadable config.yaml of --resume
        log.error("%s", err)
        return 2
    from shared.rl.trainer import train

    try:
        summary = train(run, agent_cfg, out, resume=resume)
    except ValueError as err:  # setup problems: the env, its spaces, the out dir, the checkpoint
        log.error("%s", err, exc_info=log.isEnabledFor(logging.DEBUG))
        return 2
    log.info("done: %s", json.dumps(summary))
    return 0


def cmd_config_show(args: argparse.Namespace) -> int:
    """Print the agent configuration as a table of field, value and meaning."""
    from shared.rl.config import agent_config, describe

    try:
        agent_sets, _ = _split_settings(args.agent, _key_values(args.set, "--set"), "--set")
        rows = describe(agent_config(args.agent, args.profile, **agent_sets))
    except ValueError as err:
        log.error("%s", err)
        return 2
    cells = [(k, json.dumps(v) if isinstance(v, list | tuple) else str(v), m) for k, v, m in rows]
    wk, wv = (max(len(c[i]) for c in [("field", "value", ""), *cells]) for i in (0, 1))
    lines = [f"{'field':<{wk}}  {'value':<{wv}}  meaning"]
    lines += [f"{k:<{wk}}  {v:<{wv}}  {m}" for k, v, m in cells]
    sys.stdout.write("\n".join(lines) + "\n")  # the table is the command's output, not a log line
    return 0


_REPEATED: dict[str, Any] = dict(action="append", default=[], metavar="KEY=VALUE")  # repeatable


def _add_train(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train one agent, or an SRRL pairing (or --resume a run)")
    add = p.add_argument
    add(
        "--framework",
        choices=("standalone", "srrl", "external"),
        default="standalone",
        help="standalone: one agent, classic resets; srrl: forward + reset agent (paper §4.3); "
        "external: SAC with a hard reset after every episode",
    )
    add("--agent", choices=AGENTS, help="agent to train (standalone)")
    add("--forward", choices=AGENTS, help="forward agent (srrl: dredq; external: sac)")
    add("--reset", choices=("ebsac", "lnt"), help="reset agent of --framework srrl (ebsac)")
    add("--env", metavar="ENV_ID", help="gymnasium id: Pendulum-v1, srrl/ChargingBay-v0, …")
    add("--steps", type=_non_negative_int, metavar="N", help="environment steps in total")
    add("--seed", type=_non_negative_int, metavar="S", help="seed (0)")
    add("--out", type=Path, metavar="DIR", help="run folder: config, metrics, tb, checkpoints")
    add("--profile", choices=PROFILES, default="paper", help="agent sizes (paper)")
    add("--config", type=Path, metavar="FILE.yaml", help="a run's config.yaml, or key: value")
    add(
        "--set",
        **_REPEATED,
        help=f"an agent field or one of {', '.join(TRAINER_KEYS)}; "
        "SRRL: forward.<field>, reset.<field> or a run field (q_min, reset_step_limit, …)",
    )
    add("--env-kwargs", metavar="JSON", help="gymnasium.make keyword arguments, a JSON object")
    add("--env-set", **_REPEATED, help="one gymnasium.make keyword argument")
    add("--resume", type=Path, metavar="DIR", help="continue the run in DIR exactly")
    p.set_defaults(func=cmd_train)


def _add_config(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("config", help="show agent configurations")
    config_sub = p.add_subparsers(dest="config_command", metavar="ACTION", required=True)
    show = config_sub.add_parser("show", help="a table of field, value and meaning")
    show.add_argument("--agent", choices=AGENTS, required=True)
    show.add_argument("--profile", choices=PROFILES, default="paper")
    show.add_argument("--set", **_REPEATED, help="an agent field, to see it resolved")
    show.set_defaults(func=cmd_config_show)


# --- parser and entry point --------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="srrl", description="Safe Resetless RL: simulator, agents and services."
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    parser.add_argument(
        "--log-level",
        default="INFO",
        type=str.upper,
        choices=("DEBUG", "INFO", "WARNING", "ERROR"),
        help="logging level (INFO)",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    _add_render(sub)
    _add_train(sub)
    _add_config(sub)
    from .cli_srrl import add_plot

    add_plot(sub)
    from .up import add_up

    add_up(sub)
    from .inspect import add_inspect

    add_inspect(sub)
    from .eval.cli import add_experiment, add_report

    add_experiment(sub)
    add_report(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(
        level=args.log_level, format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )
    return int(args.func(args))


if __name__ == "__main__":
    raise SystemExit(main())
