"""`srrl train` (one agent with classic resets, or an SRRL pairing; `--resume DIR`) and
`srrl config show`: flags → a `RunRequest` → the configuration layer → the trainer."""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import sys
from pathlib import Path
from typing import Any

from shared.rl.config import AGENTS, PROFILES, TRAINER_KEYS

log = logging.getLogger("srrl")

REPEATED: dict[str, Any] = dict(action="append", default=[], metavar="KEY=VALUE")


def int_at_least(low: int):
    """argparse type: a whole number ≥ `low` (the flag's name comes with argparse's message)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"must be >= {low}, got {value}")
        return value

    return parse


non_negative_int, positive_int = int_at_least(0), int_at_least(1)


def request_of(args: argparse.Namespace):
    """The `srrl train` flags as the configuration layer's plain request: the run flags every
    command shares (shared/runtime/flags.py) and train's own."""
    from shared.runtime.flags import run_request

    return dataclasses.replace(
        run_request(args, args.steps),
        agent=args.agent,
        env_kwargs=args.env_kwargs,
        config=args.config,
        out=args.out,
        resume=args.resume,
    )


def resolve(args: argparse.Namespace):
    """The `srrl train` flags resolved as the run resolves them: (an SRRL run?, `Resolved`);
    a ConfigError (a ValueError) says what is wrong. `srrl experiment` checks its plan's
    command lines through it before it starts any."""
    from shared.config import ConfigError, resolve_srrl, resolve_train
    from shared.config.files import is_srrl_run

    if args.resume is not None:  # the folder's own kind (the resolvers refuse other flags)
        srrl = is_srrl_run(args.resume)
    else:
        srrl = args.framework not in (None, "standalone")
        if not srrl and (args.forward is not None or args.reset is not None):
            raise ConfigError("--forward/--reset need --framework srrl or external")
        if srrl and args.out is None:
            raise ConfigError("train --framework srrl|external needs --steps N and --out DIR")
    return srrl, (resolve_srrl if srrl else resolve_train)(request_of(args))


def make_run_env(srrl: bool, run: Any) -> None:
    """Make and close the run's env as the run makes it: a bad id or keyword ends here (an
    SRRL run's env takes step_limit=None: its state machine ends the episodes)."""
    from shared.rl.envs import SRRL_STEP_LIMIT, make_env

    if srrl:
        make_env(run.env_id, {**run.env_kwargs, "step_limit": None}, SRRL_STEP_LIMIT).close()
    else:
        make_env(run.env_id, run.env_kwargs).close()


class _Refusing(argparse.ArgumentParser):
    def error(self, message: str):
        raise ValueError(message)


def train_parser() -> argparse.ArgumentParser:
    """`srrl train`'s flags alone, a bad one a ValueError instead of an exit (a plan's runs)."""
    parser = _Refusing(prog="srrl")
    add_train(parser.add_subparsers(parser_class=_Refusing, required=True))
    return parser


def cmd_train(args: argparse.Namespace) -> int:
    """Train one agent (classic resets) into --out, or an SRRL pairing (--framework srrl or
    external), or continue the run in --resume DIR."""
    try:
        srrl, resolved = resolve(args)
    except ValueError as err:  # ConfigError, or an unreadable config.yaml of --resume
        log.error("%s", err)
        return 2
    try:
        if srrl:
            from shared.train.srrl_run import train_srrl

            make_run_env(srrl, resolved.run)  # before the run folder
            summary = train_srrl(
                resolved.run, resolved.agent, resolved.reset, resolved.folder, resolved.resume
            )
        else:
            from shared.train.standalone import train

            summary = train(resolved.run, resolved.agent, resolved.folder, resolved.resume)
    except ValueError as err:  # the env, its spaces, the folder, the checkpoint
        log.error("%s", err, exc_info=log.isEnabledFor(logging.DEBUG))
        return 2
    except KeyboardInterrupt:
        log.error("%s", interrupted(resolved.folder))
        return 130
    log.info("done: %s", json.dumps(summary))
    return 0


def interrupted(folder: Path) -> str:
    """The line for a Ctrl-C: where `--resume` goes on (the newest step checkpoint), if any."""
    from shared.storage.run_folder import RunFolder

    steps = RunFolder(folder).step_checkpoints()
    if not steps:
        return f"interrupted before the first checkpoint: {folder} has nothing to resume"
    return (
        f"interrupted; the last checkpoint is at step {steps[0][0]}: "
        f"resume with srrl train --resume {folder}"
    )


def cmd_config_show(args: argparse.Namespace) -> int:
    """Print an agent's configuration as a table of field, value and meaning; with --framework
    an SRRL run's, as `srrl up` and `srrl train --framework` resolve it: its run fields (the
    `small` profile's shorter phases among them), then each role's agent."""
    from shared.config.settings import parse_pairs, split_settings
    from shared.rl.config import agent_config, describe

    try:
        if args.framework is not None:
            return _show_srrl(args)
        if args.agent is None:
            raise ValueError("config show needs --agent NAME, or --framework srrl|external")
        agent_sets, _ = split_settings(args.agent, parse_pairs(args.set), "--set")
        _table(describe(agent_config(args.agent, args.profile, **agent_sets)))
    except ValueError as err:
        log.error("%s", err)
        return 2
    return 0


def _show_srrl(args: argparse.Namespace) -> int:
    from shared.config import RunRequest, resolve_srrl
    from shared.rl.config import describe

    if args.agent is not None:
        raise ValueError("an SRRL run names its agents with --forward and --reset, not --agent")
    req = RunRequest(framework=args.framework, forward=args.forward, reset=args.reset,
                     profile=args.profile, settings=tuple(args.set), steps=1)  # fmt: skip
    r = resolve_srrl(req)
    fields = type(r.run).model_fields
    run = [(k, v, fields[k].description or "") for k, v in r.run.model_dump().items()]
    sections = [("run", [row for row in run if row[0] != "steps"]), (f"forward: {r.agent.agent}",
                describe(r.agent))]  # fmt: skip
    if r.reset is not None:
        sections.append((f"reset: {r.reset.agent}", describe(r.reset)))
    for i, (title, rows) in enumerate(sections):
        sys.stdout.write(("\n" if i else "") + f"# {title}\n")
        _table(rows)
    return 0


def _table(rows: list) -> None:
    cells = [(k, json.dumps(v) if isinstance(v, list | tuple) else str(v), m) for k, v, m in rows]
    wk, wv = (max(len(c[i]) for c in [("field", "value", ""), *cells]) for i in (0, 1))
    lines = [f"{'field':<{wk}}  {'value':<{wv}}  meaning"]
    lines += [f"{k:<{wk}}  {v:<{wv}}  {m}" for k, v, m in cells]
    sys.stdout.write("\n".join(lines) + "\n")  # the table is the command's output, not a log line


def add_train(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train one agent, or an SRRL pairing (or --resume a run)")
    add = p.add_argument
    add(
        "--framework",
        choices=("standalone", "srrl", "external"),
        default=None,
        help="standalone (default): one agent, classic resets; "
        "srrl: forward + reset agent (paper §4.3); "
        "external: SAC with a hard reset after every episode",
    )
    add("--agent", choices=AGENTS, help="agent to train (standalone)")
    add("--forward", choices=AGENTS, help="forward agent (srrl: dredq; external: sac)")
    add("--reset", choices=("ebsac", "lnt"), help="reset agent of --framework srrl (ebsac)")
    add("--env", metavar="ENV_ID", help="gymnasium id: Pendulum-v1, srrl/ChargingBay-v0, …")
    add("--steps", type=non_negative_int, metavar="N", help="environment steps in total")
    add("--seed", type=non_negative_int, metavar="S", help="seed (0)")
    add("--out", type=Path, metavar="DIR", help="run folder: config, metrics, tb, checkpoints")
    add("--profile", choices=PROFILES, default=None, help="agent sizes (paper)")
    add("--config", type=Path, metavar="FILE.yaml", help="a run's config.yaml, or key: value")
    add(
        "--set",
        **REPEATED,
        help=f"an agent field or one of {', '.join(TRAINER_KEYS)}; "
        "SRRL: forward.<field>, reset.<field> or a run field (q_min, reset_step_limit, …)",
    )
    add("--env-kwargs", metavar="JSON", help="gymnasium.make keyword arguments, a JSON object")
    add("--env-set", **REPEATED, help="one gymnasium.make keyword argument")
    add("--resume", type=Path, metavar="DIR", help="continue the run in DIR exactly")
    p.set_defaults(func=cmd_train)


def add_config(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("config", help="show agent configurations")
    config_sub = p.add_subparsers(dest="config_command", metavar="ACTION", required=True)
    show = config_sub.add_parser("show", help="a table of field, value and meaning")
    show.add_argument("--agent", choices=AGENTS, default=None, help="one agent's fields")
    show.add_argument(
        "--framework",
        choices=("srrl", "external"),
        default=None,
        help="an SRRL run's fields and its agents' (as srrl up and srrl train --framework do)",
    )
    show.add_argument("--forward", choices=AGENTS, default=None, help="with --framework")
    show.add_argument("--reset", choices=("ebsac", "lnt"), default=None, help="with --framework")
    show.add_argument("--profile", choices=PROFILES, default="paper")
    show.add_argument("--set", **REPEATED, help="a field (forward.x, reset.x with --framework)")
    show.set_defaults(func=cmd_config_show)
