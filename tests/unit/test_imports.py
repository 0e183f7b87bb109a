"""The architecture's rules (docs/architecture.md), checked on the source: an AST walk of every
import of shared/, services/ and benchmarks/ — at the top of a file or inside a function (lazy
imports count), `importlib.import_module` and `__import__` too. Nothing is imported or run.

- no import cycle between the project's files;
- the layers: a package imports only from its own layer and those below it
  (storage < env < rl < srrl < config < transport < train | runtime | eval < services < cli),
  and the packages of one layer not from each other;
- nothing in shared/ or services/ imports the command line (shared/cli/), the top;
- a service never imports another service (services share shared/, not each other);
- only the bus (shared/transport/bus.py, bus_session.py, bus_queries.py) imports zenoh; only
  services/supervisor/web/ and the evaluation's page (services/evaluator/web.py) import the
  web stack (fastapi, starlette, uvicorn);
- the pure core (env, rl, srrl) imports no session, socket, process or clock.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("shared", "services", "benchmarks")
ZENOH_ONLY = {f"shared/transport/{m}.py" for m in ("bus", "bus_session", "bus_queries")}
WEB = {"fastapi", "starlette", "uvicorn"}
WEB_ONLY = ("services/supervisor/web/", "services/evaluator/web.py")  # the operator's pages
LAYERS = {  # shared/<package> → its layer; services/ is 7, the command line 8
    "storage": 0,
    "env": 1,
    "rl": 2,
    "srrl": 3,
    "config": 4,
    "transport": 5,
    "train": 6,
    "runtime": 6,
    "eval": 6,
    "cli": 8,
}
CORE = ("env", "rl", "srrl")
NOT_IN_CORE = {"zenoh", *WEB, "socket", "subprocess", "threading", "time", "asyncio", "http"}


def module_of(rel: Path) -> list[str]:
    parts = list(rel.with_suffix("").parts)
    return parts[:-1] if parts[-1] == "__init__" else parts


def imports_of(source: str, rel: Path) -> list[tuple[int, str]]:
    """(line, absolute dotted module) for every import in `source`, the file at `rel`."""
    package = module_of(rel) if rel.name == "__init__.py" else module_of(rel)[:-1]
    out: list[tuple[int, str]] = []
    for node in ast.walk(ast.parse(source, filename=str(rel))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # from .x import y / from .. import y
                base = package[: len(package) - node.level + 1]
                mod = ".".join([*base, *([node.module] if node.module else [])])
            else:
                mod = node.module or ""
            out.append((node.lineno, mod))
            out += [(node.lineno, f"{mod}.{alias.name}") for alias in node.names]
        elif (
            isinstance(node, ast.Call)
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
            and (
                (isinstance(node.func, ast.Name) and node.func.id == "__import__")
                or (isinstance(node.func, ast.Attribute) and node.func.attr == "import_module")
            )
        ):
            out.append((node.lineno, node.args[0].value))
    return out


def python_files() -> list[Path]:
    files = []
    for package in PACKAGES:
        files += [
            p.relative_to(ROOT)
            for p in sorted((ROOT / package).rglob("*.py"))
            if "__pycache__" not in p.parts
        ]
    return files


def all_imports() -> list[tuple[str, int, str]]:
    """(file as posix path, line, module) over every file of shared/, services/, benchmarks/."""
    out = []
    for rel in python_files():
        source = (ROOT / rel).read_text(encoding="utf-8")
        out += [(rel.as_posix(), line, mod) for line, mod in imports_of(source, rel)]
    return out


def top(module: str) -> str:
    return module.split(".", 1)[0]


def violations(rule) -> list[str]:
    return [f"{path}:{line}: {mod}" for path, line, mod in all_imports() if rule(path, mod)]


def file_graph() -> dict[str, set[str]]:
    """Module → the project's modules it imports (a name imported from a module resolves to
    that module: `from shared.rl.config import agent_config` → shared.rl.config)."""
    files = {".".join(module_of(rel)): rel.as_posix() for rel in python_files()}
    edges: dict[str, set[str]] = {m: set() for m in files}
    for path, _, mod in all_imports():
        me = ".".join(module_of(Path(path)))
        parts = mod.split(".")
        while parts and ".".join(parts) not in files:
            parts = parts[:-1]
        if parts and ".".join(parts) != me:
            edges[me].add(".".join(parts))
    return edges


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan, iteratively)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack, on_stack, found = [], set(), []
    for root in edges:
        if root in index:
            continue
        work = [(root, iter(sorted(edges[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(edges[child]))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    found.append(sorted(component))
    return found


def layer_of(module: str) -> tuple[str | None, int | None]:
    parts = module.split(".")
    if parts[0] == "services":
        return "services", 7
    if parts[0] == "shared" and len(parts) > 1 and parts[1] in LAYERS:
        return parts[1], LAYERS[parts[1]]
    return None, None


# --- the checker itself --------------------------------------------------------------------------
def test_the_checker_sees_the_tree():
    files = {p.as_posix() for p in python_files()}
    assert "shared/transport/bus.py" in files and "shared/transport/messages.py" in files
    zenoh_users = {path for path, _, mod in all_imports() if top(mod) == "zenoh"}
    assert "shared/transport/bus.py" in zenoh_users  # if this fails the checker is broken
    edges = file_graph()
    assert "shared.transport.bus" in edges["services.supervisor.robot_link"] or any(
        "shared.transport" in e for e in edges["services.supervisor.robot_link"]
    )
    assert "shared.config.resolve" in edges["shared.config"]


def test_the_checker_resolves_every_form_of_import():
    source = "\n".join([
        "import zenoh",
        "import zenoh.handlers as h",
        "from zenoh import Config",
        "from . import learner",
        "from ..learner import loop",
        "from .api import app",
        "import importlib; importlib.import_module('fastapi')",
        "__import__('uvicorn')",
        "def f():\n    import services.sim.env",
    ])  # fmt: skip
    mods = {m for _, m in imports_of(source, Path("services/actor/main.py"))}
    assert {"zenoh", "zenoh.handlers", "zenoh.Config", "fastapi", "uvicorn"} <= mods
    assert {"services.actor.learner", "services.learner.loop", "services.actor.api.app"} <= mods
    assert "services.sim.env" in mods
    mods = {m for _, m in imports_of("from .bus import Bus", Path("shared/__init__.py"))}
    assert "shared.bus.Bus" in mods


def test_the_cycle_finder_finds_cycles():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


# --- the rules -----------------------------------------------------------------------------------
def test_no_import_cycle_between_the_projects_files():
    found = cycles(file_graph())
    assert not found, "import cycles (lazy imports count):\n" + "\n".join(map(str, found))


def test_each_layer_imports_only_its_own_and_those_below():
    def rule(path: str, mod: str) -> bool:
        mine, theirs = layer_of(".".join(module_of(Path(path)))), layer_of(mod)
        if mine[1] is None or theirs[1] is None:
            return False
        return theirs[1] > mine[1] or (theirs[1] == mine[1] and theirs[0] != mine[0])

    bad = violations(rule)
    assert not bad, "an import from a higher layer (or a sibling package):\n" + "\n".join(bad)


def test_nothing_imports_the_command_line():
    product = ("shared/", "services/")  # benchmarks, like tests, are users: they may call it
    bad = violations(
        lambda path, mod: (
            mod.startswith("shared.cli")
            and path.startswith(product)
            and not path.startswith("shared/cli/")
        )
    )
    assert not bad, "the command line is the top; nothing imports it:\n" + "\n".join(bad)


def test_only_the_bus_imports_zenoh():
    bad = violations(lambda path, mod: top(mod) == "zenoh" and path not in ZENOH_ONLY)
    assert not bad, "zenoh imported outside the bus (shared/transport/bus*.py):\n" + "\n".join(bad)


def test_only_the_supervisors_web_part_imports_the_web_stack():
    bad = violations(lambda path, mod: top(mod) in WEB and not path.startswith(WEB_ONLY))
    assert not bad, f"fastapi/uvicorn outside {WEB_ONLY}:\n" + "\n".join(bad)


def test_the_pure_core_has_no_session_socket_process_or_clock():
    core = tuple(f"shared/{p}/" for p in CORE)
    bad = violations(lambda path, mod: path.startswith(core) and top(mod) in NOT_IN_CORE)
    assert not bad, "the pure core (env, rl, srrl) imports I/O or a clock:\n" + "\n".join(bad)


def test_shared_never_imports_services():
    bad = violations(lambda path, mod: path.startswith("shared/") and top(mod) == "services")
    assert not bad, "shared/ imports services:\n" + "\n".join(bad)


def service_of(parts: list[str]) -> str | None:
    """`services/<a>/...` (a file or a module path split on '/' or '.') → a; else None."""
    return parts[1] if len(parts) > 2 and parts[0] == "services" else None


def test_services_never_import_each_other():
    def rule(path: str, mod: str) -> bool:
        mine = service_of(path.split("/"))
        theirs = mod.split(".")
        other = theirs[1] if len(theirs) > 1 and theirs[0] == "services" else None
        return mine is not None and other is not None and other != mine

    bad = violations(rule)
    assert not bad, "a service imports another service:\n" + "\n".join(bad)
