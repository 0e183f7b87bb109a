"""benchmarks/startup.py, run as a user runs it: each service's start in a fresh interpreter
(imports, the env for its spaces, its agent, its run records, a checkpoint). What it loads is the
point: the supervisor neither torch nor numba, no service torch._dynamo (torch.optim's methods
import it; our optimisers do not), only the simulator numba."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
WANT = {  # torch, torch._dynamo, numba
    "supervisor": ["no", "no", "no"],
    "learner": ["yes", "no", "no"],
    "actor": ["yes", "no", "no"],
}


@pytest.mark.timeout(180)
def test_each_service_starts_loading_only_what_it_uses():
    out = subprocess.run(
        [sys.executable, "benchmarks/startup.py", "--rounds", "1"],
        cwd=ROOT, capture_output=True, text=True, timeout=170,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-2000:]
    rows = [line.strip("| ").split(" | ") for line in out.stdout.splitlines()[2:]]
    got = {r[0]: r[3:] for r in rows if len(r) == 6 and r[1] == "this"}
    assert got == WANT, out.stdout
    assert all(float(r[2]) > 0 for r in rows), out.stdout
