"""`srrl eval --run RUN_DIR [--robot-driver sim|ros2 --site FILE] [--episodes N]`: a trained
run's forward policy on the robot with no learning — deterministic actions, the run's reset agent
bringing the robot back between episodes, the operator asked at a hard reset as in training (the
page http://127.0.0.1:8080/ and its token) —
and Table 3's figures for it: Δx, Δy, Δθ, Δv, the return, the violations. Two processes, as
`srrl up` runs them: the robot's driver (services/sim or services/ros2, realtime) and the
evaluator (services/evaluator), peers on loopback. With `--robot-driver sim` it evaluates in
simulation (`--auto-ack`: the simulator's reset places the robot)."""

from __future__ import annotations

import argparse
import json
import logging
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from shared.runtime.net import free_port, port_arg
from shared.storage.run_folder import RunFolder, learner_checkpoint_in

from .children import Children
from .train import positive_int

log = logging.getLogger("srrl.eval")
MAX_DRIVER_RESTARTS = 5  # the robot's driver died this often: the evaluation ends
STOP_S = 15.0  # stopped: how long the evaluator has to hold the robot and write its report
STOPS = (signal.SIGINT, signal.SIGTERM)


def check_run_folder(run_dir: Path) -> None:
    """Before anything starts: `run_dir` is a run of `srrl up` whose learners left their
    checkpoints (one robot's: RUN/checkpoints/; a fleet's, FLEET or FLEET/robots/<id>:
    FLEET/checkpoints/); ValueError naming what to pass otherwise."""
    import yaml

    folder = RunFolder(run_dir)
    config, checkpoints, _ = folder.trained()
    if not config.is_file():
        raise ValueError(f"--run {run_dir}: no {config} (pass the run folder of srrl up)")
    try:
        data = yaml.safe_load(config.read_text())
    except (OSError, yaml.YAMLError) as err:
        raise ValueError(f"--run {run_dir}: cannot read {config}: {err}") from None
    has_reset = isinstance(data, dict) and data.get("reset") is not None
    for role in ("forward", "reset") if has_reset else ("forward",):
        path = learner_checkpoint_in(checkpoints, role)
        if not path.is_file():
            trained = folder.latest.exists()  # an in-process run: its weights are in latest.pt
            hint = (
                f" (an srrl train run keeps them in {folder.latest}, not read here)"
                if trained
                else ""
            )
            raise ValueError(
                f"--run {run_dir}: no {path}: srrl eval needs the folder of an srrl up run "
                f"whose learners wrote their checkpoints{hint}"
            )


def run_env_pairs(run_dir: Path) -> tuple[str, list[str], str]:
    """The trained run's env (id and --env-set pairs) and robot id, from its config.yaml (a
    fleet's: the robot named, or its first)."""
    import yaml

    path, _, robot = RunFolder(run_dir).trained()
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as err:
        raise ValueError(f"--run {run_dir}: cannot read {path}: {err}") from None
    if not isinstance(data, dict) or "forward" not in data:
        raise ValueError(f"--run {run_dir}: not an SRRL run (its config.yaml has no forward)")
    run = data.get("run") or {}
    pairs = [f"{k}={json.dumps(v)}" for k, v in (run.get("env_kwargs") or {}).items()]
    robot = robot or (data.get("services") or {}).get("robot", "r0")
    return run.get("env_id", "srrl/ChargingBay-v0"), pairs, robot


def cmd_eval(args: argparse.Namespace) -> int:
    from shared.config.operators import operator_tokens
    from shared.config.site import load_site
    from shared.runtime.net import http_port

    try:
        operator_tokens(args.token_file, args.auto_ack)  # before anything starts
        # the page's host and port, checked as uvicorn will bind them (no page with --auto-ack)
        args.http_port = http_port(args.http_host, args.http_port, page=not args.auto_ack)
        check_run_folder(args.run)
        env_id, pairs, robot = run_env_pairs(args.run)
        site = None
        if args.robot_driver == "ros2":
            if args.site is None:
                raise ValueError("--robot-driver ros2 needs --site FILE")
            site = load_site(args.site)
            pairs, robot = site.env_pairs(), site.robot  # the env the robot's site is
    except ValueError as err:
        log.error("%s", err)
        return 2
    out = args.out or RunFolder(args.run).root / time.strftime(f"eval-{args.robot_driver}-%H%M%S")
    out.mkdir(parents=True, exist_ok=True)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    flags = ["--pacing", "realtime", "--robot", robot, "--env", env_id, "--seed", str(args.seed)]
    flags += [x for p in pairs for x in ("--env-set", p)] + ["--log-level", args.log_level]
    peer = ["--mode", "peer", "--connect", endpoint, "--listen", "tcp/127.0.0.1:0"]
    py = [sys.executable, "-m"]
    if site is not None:
        driver = [*py, "services.ros2", *peer, *flags, "--site", str(args.site), "--out", str(out)]
    else:
        driver = [*py, "services.sim", *peer, *flags, "--out", str(out)]
    evaluator = [*py, "services.evaluator", "--mode", "peer", "--listen", endpoint, *flags]
    evaluator += ["--run", str(args.run), "--episodes", str(args.episodes)]
    evaluator += ["--out", str(out / "report.json")] + (["--auto-ack"] if args.auto_ack else [])
    evaluator += ["--http-host", args.http_host, "--http-port", str(args.http_port)]
    evaluator += ["--token-file", str(args.token_file)] if args.token_file else []
    children = Children(out / "logs")
    try:
        children.start(f"{args.robot_driver}-{robot}", driver)
        log.info("evaluating %s on %s (%d episodes); logs: %s", args.run, args.robot_driver,
                 args.episodes, out / "logs")  # fmt: skip
        code = run_evaluator(evaluator, children)
    finally:
        children.stop()
    if (out / "report.json").is_file():
        log.info("report: %s", out / "report.json")
    return code


def run_evaluator(command: list[str], children: Children) -> int:
    """The evaluator in the foreground (its lines and its table on this terminal, a Ctrl-C
    reaching it too), the driver restarted if it dies (the evaluator starts it again: a new
    pid). Stopped (SIGINT, SIGTERM: 130) or the driver given up on (1), the evaluator gets
    STOP_S to hold the robot and write its report before it is killed."""
    stop = threading.Event()
    before = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in STOPS}
    try:
        return _supervise(subprocess.Popen(command), children, stop)
    finally:
        for sig, handler in before.items():
            signal.signal(sig, handler)


def _supervise(proc: subprocess.Popen, children: Children, stop: threading.Event) -> int:
    code = None
    while proc.poll() is None and code is None:
        if stop.wait(0.2):
            code = 130
        elif not children.restart_or_give_up(children.dead(), MAX_DRIVER_RESTARTS):
            log.error("the robot's driver cannot go on: stopping the evaluation")
            code = 1
    if code is None:
        return proc.returncode
    proc.send_signal(signal.SIGINT)  # (again after a terminal's Ctrl-C: it only sets its stop)
    try:
        proc.wait(timeout=STOP_S)
    except subprocess.TimeoutExpired:
        log.error("the evaluator did not stop within %.0f s: killed", STOP_S)
        proc.kill()
        proc.wait()
    return code


def add_eval(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("eval", help="a trained run's forward policy on the robot (no learning)")
    p.add_argument("--run", type=Path, required=True, help="the trained run's folder (srrl up)")
    p.add_argument("--robot-driver", choices=("sim", "ros2"), default="sim", help="sim (default)")
    p.add_argument("--site", type=Path, default=None, help="the robot's site file (ros2)")
    p.add_argument("--episodes", type=positive_int, default=10, help="forward episodes (10)")
    p.add_argument("--seed", type=int, default=0, help="the simulator's seed (0)")
    p.add_argument("--out", type=Path, default=None, help="folder (RUN/eval-<driver>-HHMMSS)")
    p.add_argument("--auto-ack", action="store_true", help="simulation: no operator needed")
    p.add_argument("--http-host", default="127.0.0.1", help="the operator page's host")
    p.add_argument("--http-port", type=port_arg, default=8080, help="its port (8080; 0: any free)")
    p.add_argument(
        "--token-file",
        type=Path,
        default=None,
        help="operator tokens (lines name:token); or env SRRL_OPERATOR_TOKEN",
    )
    p.set_defaults(func=cmd_eval)
