"""compose.yaml and compose.gpu.yaml start the project's own programs, with flags they take."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import tomllib
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]
COMPOSE = ROOT / "compose.yaml"
GPU = ROOT / "compose.gpu.yaml"
ROUTER = "zenoh"  # the eclipse/zenoh image: not ours, its command is zenohd's arguments
LEARNERS = ("learner-forward", "learner-reset")

# The services' command-line contract; flags without a value are in SWITCHES.
COMMON = {
    "--robot", "--prefix", "--mode", "--listen", "--connect", "--pacing", "--profile",
    "--framework", "--forward", "--reset", "--seed", "--set", "--env", "--env-set", "--log-level",
    "--tls",
}  # fmt: skip
FLAGS = {
    "srrl-sim": COMMON | {"--deadline-periods", "--out"},
    "srrl-actor": COMMON | {"--role", "--threads"},
    "srrl-learner": COMMON
    | {"--role", "--device", "--threads", "--out", "--checkpoint-dir", "--checkpoint-every"},
    "srrl-supervisor": COMMON
    | {"--max-steps", "--out", "--http-host", "--http-port", "--auto-ack", "--wait-services"},
    "srrl up": COMMON,
    "srrl router": {"--listen", "--log-level"},
}
SWITCHES = {"--auto-ack"}
MODULES = {
    "services.sim": "srrl-sim",
    "services.actor": "srrl-actor",
    "services.learner": "srrl-learner",
    "services.supervisor": "srrl-supervisor",
}
CHOICES = {
    "--mode": {"peer", "client"},
    "--pacing": {"lockstep", "realtime"},
    "--profile": {"paper", "small"},
    "--framework": {"srrl", "external"},
    "--role": {"forward", "reset"},
    "--device": {"auto", "cpu", "cuda"},
}
# What every process of one deployment must agree on (each heartbeat carries a config digest).
RUN_CONFIG = ("--robot", "--prefix", "--pacing", "--profile", "--framework", "--forward",
              "--reset", "--seed", "--set", "--env", "--env-set")  # fmt: skip
_VAR = re.compile(r"\$\{(\w+)(?::?([-?])([^}]*))?\}")


def load(path: Path) -> dict:
    with path.open() as f:
        doc = yaml.safe_load(f)
    assert isinstance(doc, dict) and isinstance(doc.get("services"), dict), path.name
    return doc


def scripts() -> set[str]:
    with (ROOT / "pyproject.toml").open("rb") as f:
        return set(tomllib.load(f)["project"].get("scripts", {}))


def resolve(value: str) -> str | None:
    """`${VAR:-default}` → default, as compose does with VAR unset; None if a value is required."""
    if any(m.group(2) != "-" for m in _VAR.finditer(value)):
        return None
    return _VAR.sub(lambda m: m.group(3), value)


def commands(doc: dict) -> dict[str, list[str]]:
    """Each of our services' command, as written (compose interpolates later)."""
    out = {}
    for name, svc in doc["services"].items():
        if name != ROUTER and svc and "command" in svc:
            cmd = svc["command"]
            assert isinstance(cmd, list) and all(isinstance(a, str) for a in cmd), (
                f"{name}: command must be an array of strings, got {cmd!r}"
            )
            out[name] = cmd
    return out


def split(cmd: list[str]) -> tuple[str, list[str]]:
    """(program, its arguments): `srrl-sim ...`, `python -m services.sim ...`, `srrl router ...`."""
    if cmd[0] in ("python", "python3") and len(cmd) >= 3 and cmd[1] == "-m":
        return f"python -m {cmd[2]}", cmd[3:]
    if cmd[0] == "srrl" and len(cmd) >= 2:
        return f"srrl {cmd[1]}", cmd[2:]
    return cmd[0], cmd[1:]


def options(args: list[str]) -> list[tuple[str, str | None]]:
    """(flag, value) pairs; a value never starts with '--'; `--flag=value` is split."""
    out, i = [], 0
    while i < len(args):
        flag = args[i]
        assert flag.startswith("--"), f"stray argument {flag!r} in {args}"
        if "=" in flag:
            out.append(tuple(flag.split("=", 1)))
        elif flag in SWITCHES:
            out.append((flag, None))
        else:
            assert i + 1 < len(args) and not args[i + 1].startswith("--"), f"{flag} has no value"
            out.append((flag, args[i + 1]))
            i += 1
        i += 1
    return out


def cli(program: str) -> str:
    """The console script a program stands for (`python -m services.sim` → `srrl-sim`)."""
    if program.startswith("python -m "):
        return MODULES.get(program.removeprefix("python -m "), program)
    return program


def all_commands() -> list[tuple[str, str, list[str]]]:
    """(file, service, command) of every service of ours in both files."""
    return [(p.name, name, cmd) for p in (COMPOSE, GPU) for name, cmd in commands(load(p)).items()]


# --- (a) the files themselves --------------------------------------------------------------------
def test_every_service_but_the_router_runs_the_project_image():
    for name, svc in load(COMPOSE)["services"].items():
        if name == ROUTER:
            assert svc["image"].startswith("eclipse/zenoh:"), svc
            continue
        assert str(svc.get("image", "")).startswith("srrl:"), f"{name}: image {svc.get('image')}"
        build = svc.get("build")
        context = build.get("context") if isinstance(build, dict) else build
        assert context == ".", f"{name}: must build the project (build: .), got {build!r}"
        assert (ROOT / "Dockerfile").is_file()
    for name, svc in load(GPU)["services"].items():
        if "image" in svc or "build" in svc:
            assert name != ROUTER and svc["image"].startswith("srrl:"), name
            assert svc["build"]["context"] == ".", name


def test_every_program_is_a_declared_console_script_or_service_module():
    declared = scripts()
    for file, name, cmd in all_commands():
        program, _ = split(cmd)
        if program.startswith("python -m "):
            module = program.removeprefix("python -m ")
            main = ROOT / module.replace(".", "/") / "__main__.py"
            assert module in MODULES and main.is_file(), f"{file} {name}: no {main}"
        else:
            script = program.split()[0]
            assert script in declared, (
                f"{file} {name}: {script!r} is not in [project.scripts] of pyproject.toml "
                f"(declared: {sorted(declared)})"
            )
            assert cli(program) in FLAGS, f"{file} {name}: unknown program {program!r}"


def test_flags_are_the_services_own():
    for file, name, cmd in all_commands():
        program, args = split(cmd)
        allowed = FLAGS.get(cli(program))
        assert allowed is not None, f"{file} {name}: unknown program {program!r}"
        for flag, value in options(args):
            assert flag in allowed, f"{file} {name}: {program} takes no {flag}"
            if flag in CHOICES and value is not None and resolve(value) is not None:
                assert resolve(value) in CHOICES[flag], f"{file} {name}: {flag} {value}"


def test_roles_are_forward_or_reset_and_match_the_service_name():
    for file, name, cmd in all_commands():
        program, args = split(cmd)
        roles = [v for f, v in options(args) if f == "--role"]
        if cli(program) in ("srrl-actor", "srrl-learner"):
            assert len(roles) == 1, f"{file} {name}: needs exactly one --role"
            assert roles[0] in CHOICES["--role"], f"{file} {name}: --role {roles[0]}"
            assert name.endswith(f"-{roles[0]}"), f"{file} {name}: runs role {roles[0]}"
        else:
            assert not roles, f"{file} {name}: {program} takes no --role"


def test_every_process_is_a_client_of_the_router():
    for file, name, cmd in all_commands():
        opts = dict(options(split(cmd)[1]))
        assert opts.get("--mode") == "client", f"{file} {name}: must run --mode client"
        connect = opts.get("--connect", "")
        assert "SRRL_ZENOH" in connect, f"{file} {name}: --connect must be ${{SRRL_ZENOH...}}"
        if file == COMPOSE.name:
            assert resolve(connect) == "tcp/zenoh:7447", f"{name}: --connect {connect}"


def test_every_process_of_a_file_runs_the_same_configuration():
    for path in (COMPOSE, GPU):
        seen = {}
        for name, cmd in commands(load(path)).items():
            opts = options(split(cmd)[1])
            seen[name] = sorted((f, v) for f, v in opts if f in RUN_CONFIG)
        assert len({tuple(v) for v in seen.values()}) == 1, f"{path.name}: {seen}"


def test_learners_only_in_profile_learner():
    base = load(COMPOSE)["services"]
    for name, svc in base.items():
        if name in LEARNERS:
            assert svc.get("profiles") == ["learner"], f"{name}: profiles {svc.get('profiles')}"
        else:  # the robot host runs without a profile
            assert not svc.get("profiles"), f"{name} must start without a profile"
    assert set(LEARNERS) <= set(base)
    # the GPU host starts the learners only: no second router, simulator or supervisor there
    gpu = load(GPU)["services"]
    for name in base:
        if name not in LEARNERS:
            assert gpu.get(name, {}).get("profiles") not in (None, ["learner"]), name


def test_the_gpu_override_gives_the_learners_a_gpu():
    gpu = load(GPU)["services"]
    for name in LEARNERS:
        devices = gpu[name]["deploy"]["resources"]["reservations"]["devices"]
        assert any(d.get("driver") == "nvidia" and "gpu" in d["capabilities"] for d in devices)


def test_the_gpu_learners_take_the_flags_of_the_cpu_ones():
    """compose.gpu.yaml replaces the learners' commands whole: the same flags as compose.yaml's
    (the run folder's --out, for learner-<role>.json, included); only values differ there."""
    base, gpu = commands(load(COMPOSE)), commands(load(GPU))
    for name in LEARNERS:
        flags = sorted(f for f, _ in options(split(base[name])[1]))
        assert sorted(f for f, _ in options(split(gpu[name])[1])) == flags, name


def test_supervisor_serves_health_and_waits_for_the_operator():
    svc = load(COMPOSE)["services"]["supervisor"]
    assert "/health" in " ".join(svc["healthcheck"]["test"])
    assert "SRRL_OPERATOR_TOKEN" in svc["environment"]
    assert any("SRRL_HTTP_PORT" in p for p in svc["ports"])
    # a hard reset on the robot host waits for a person unless someone opts in explicitly
    assert "--auto-ack" not in svc["command"]


# --- (b) what docker compose itself says ---------------------------------------------------------
def compose_program() -> list[str] | None:
    if shutil.which("docker-compose"):
        return ["docker-compose"]
    if shutil.which("docker"):
        probe = subprocess.run(["docker", "compose", "version"], capture_output=True, timeout=30)
        if probe.returncode == 0:
            return ["docker", "compose"]
    return None


def test_docker_compose_accepts_both_files():
    program = compose_program()
    if program is None:
        how = "install Debian's package: apt-get update && apt-get install -y docker-compose"
        if os.environ.get("CI"):  # .ci/run installs it: there a missing one is a failure
            pytest.fail(f"docker-compose is not on PATH: {how}")
        pytest.skip(f"docker-compose is not on PATH ({how}); CI runs this check")
    env = {k: v for k, v in os.environ.items() if not k.startswith("SRRL_")}

    def config(*args: str, **extra: str) -> subprocess.CompletedProcess:
        return subprocess.run(
            [*program, *args, "config", "-q"],
            cwd=ROOT, env={**env, **extra}, capture_output=True, text=True, timeout=120,
        )  # fmt: skip

    for run in (
        config("-f", "compose.yaml"),
        config("-f", "compose.yaml", "--profile", "learner"),
        config("-f", "compose.yaml", "-f", "compose.gpu.yaml", "--profile", "learner",
               SRRL_ZENOH="tcp/192.0.2.1:7447"),
    ):  # fmt: skip
        assert run.returncode == 0, f"{run.args}: {run.stderr}"
    # on the GPU host the router is remote: without SRRL_ZENOH compose must refuse to start
    run = config("-f", "compose.yaml", "-f", "compose.gpu.yaml", "--profile", "learner")
    assert run.returncode != 0 and "SRRL_ZENOH" in run.stderr, run.stderr
