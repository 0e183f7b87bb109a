"""The layering rules of STYLE.md, checked on the source (AST, nothing is imported or run).

- only shared/bus.py imports zenoh;
- only services/supervisor/ imports fastapi, starlette or uvicorn;
- shared/ never imports services;
- services/<a>/ never imports services.<b> (services share shared/, not each other).
Whatever .py files exist under shared/ and services/ are checked; relative imports are resolved.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("shared", "services")
ZENOH_ONLY = {"shared/bus.py"}
WEB = {"fastapi", "starlette", "uvicorn"}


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
    """(file as posix path, line, module) over every file of shared/ and services/."""
    out = []
    for rel in python_files():
        source = (ROOT / rel).read_text(encoding="utf-8")
        out += [(rel.as_posix(), line, mod) for line, mod in imports_of(source, rel)]
    return out


def top(module: str) -> str:
    return module.split(".", 1)[0]


def violations(rule) -> list[str]:
    return [f"{path}:{line}: {mod}" for path, line, mod in all_imports() if rule(path, mod)]


def test_the_checker_sees_the_tree():
    files = {p.as_posix() for p in python_files()}
    assert "shared/bus.py" in files and "shared/wire.py" in files
    zenoh_users = {path for path, _, mod in all_imports() if top(mod) == "zenoh"}
    assert "shared/bus.py" in zenoh_users  # if this fails the checker is broken, not the code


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


def test_only_the_bus_imports_zenoh():
    bad = violations(lambda path, mod: top(mod) == "zenoh" and path not in ZENOH_ONLY)
    assert not bad, "zenoh imported outside shared/bus.py:\n" + "\n".join(bad)


def test_only_the_supervisor_imports_the_web_stack():
    bad = violations(
        lambda path, mod: top(mod) in WEB and not path.startswith("services/supervisor/")
    )
    assert not bad, "fastapi/uvicorn outside services/supervisor/:\n" + "\n".join(bad)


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
