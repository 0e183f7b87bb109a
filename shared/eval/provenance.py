"""Which code made a run: `srrl experiment` notes it in each attempt's header line of train.log
and in done.json (`code`: every code version the run's attempts used, oldest first), and
`srrl report` says so when a folder's seeds come from more than one.

Why: a plan resumed from an archive keeps the archived seeds, and a change to a network layer
changes a run's trajectory (float rounding alone does), so one report may mix code versions
without anything in it showing that. The matmul library (rl/perf.py: oneDNN on AMD CPUs with
AVX-512, MKL elsewhere) rounds differently too, so the version noted is `run_version`: the code
and the library. The version is the git commit of the checkout the package
runs from (12 hex digits, `+dirty` with uncommitted changes to tracked files), or the installed
package's version where it does not run from a git checkout.
"""

from __future__ import annotations

import json
import subprocess
from collections.abc import Iterable
from importlib import metadata
from pathlib import Path

PACKAGE_ROOT = Path(__file__).resolve().parents[2]  # shared/eval/provenance.py → the checkout
UNRECORDED = "unrecorded"  # done.json written before the code version was noted


def _git(root: Path, *args: str) -> str | None:
    try:
        out = subprocess.run(
            ["git", "-C", str(root), *args], capture_output=True, text=True, timeout=10
        )
    except (OSError, subprocess.SubprocessError):  # no git, or it hangs
        return None
    return out.stdout.strip() if out.returncode == 0 else None


def code_version(root: Path = PACKAGE_ROOT) -> str:
    """`0ba0583c1d2e`, `0ba0583c1d2e+dirty`, or `srrl 0.1.0` outside a git checkout of root (an
    installed wheel inside some other repository's folder is not that repository's code)."""
    root = Path(root).resolve()
    top = _git(root, "rev-parse", "--show-toplevel")
    commit = _git(root, "rev-parse", "--short=12", "HEAD") if top else None
    if top and commit and Path(top).resolve() == root and (root / "pyproject.toml").is_file():
        changed = _git(root, "status", "--porcelain", "--untracked-files=no")
        return commit + ("+dirty" if changed else "")
    try:
        return f"srrl {metadata.version('srrl')}"
    except metadata.PackageNotFoundError:
        return "srrl (unknown version)"


def run_version(root: Path = PACKAGE_ROOT) -> str:
    """`code_version(root)` and the library this machine's fp32 CPU matmuls take (rl/perf.py:
    `0ba0583c1d2e, matmuls onednn`): both set a run's trajectory, the second per CPU."""
    from ..rl.perf import route_matmuls  # (torch: only where a run starts)

    return f"{code_version(root)}, matmuls {route_matmuls()}"


def versions_of(done_files: Iterable[Path]) -> dict[str, list[str]]:
    """Each code version → the runs ("name/seed-s") whose done.json names it; a done.json
    without `code` (written before it was noted) counts as UNRECORDED."""
    found: dict[str, list[str]] = {}
    for path in done_files:
        try:
            data = json.loads(Path(path).read_text())
        except (OSError, ValueError):
            continue
        codes = data.get("code") if isinstance(data, dict) else None
        run = f"{Path(path).parent.parent.name}/{Path(path).parent.name}"
        for code in codes if isinstance(codes, list) and codes else [UNRECORDED]:
            found.setdefault(str(code), []).append(run)
    return found


def mixed_note(found: dict[str, list[str]]) -> str | None:
    """A line for a report whose runs come from more than one code version (None for one)."""
    if len(found) <= 1:
        return None
    parts = [f"{code} ({', '.join(sorted(runs))})" for code, runs in sorted(found.items())]
    return (
        f"> These runs come from {len(found)} code versions: {'; '.join(parts)}. Another code "
        "version follows another trajectory: rerun the plan whole to report one.\n"
    )
