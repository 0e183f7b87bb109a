"""benchmarks/before_after.py: learner.py's table read back, the ratio table, the trees it
runs from, and one real run against a worktree of HEAD (created and removed again)."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "benchmarks" / "before_after.py"
spec = importlib.util.spec_from_file_location("before_after", SCRIPT)
before_after = importlib.util.module_from_spec(spec)
spec.loader.exec_module(before_after)

LEARNER_OUTPUT = """device cpu, threads 1, torch 2.13.0+cpu, profile small
matmul peak: fp32 266 GFLOP/s on oneDNN, 121 on MKL
agent   variant              updates/s  GFLOP/update   GFLOP/s  % fp32 peak
sac     compile-mkl             554.55          0.18      97.6          37%
sac     compile                 843.05          0.18     148.3          56%
dredq   compile             failed: Unsupported: something
"""


def test_learner_table_is_read_back_with_its_peak_and_failures():
    rates, notes = before_after.parse(LEARNER_OUTPUT)
    assert rates == {("sac", "compile-mkl"): 554.55, ("sac", "compile"): 843.05}
    assert notes[0].startswith("matmul peak: fp32 266")
    assert "dredq   compile             failed" in notes[1]


def test_ratio_table_per_round_and_median_a_failed_round_and_a_missing_agent():
    rates = {
        ("small", "before", "sac", "fp32"): {1: 100.0, 2: 200.0, 3: 100.0},
        ("small", "after", "sac", "compile"): {1: 300.0, 2: 500.0, 3: 320.0},
        ("small", "before", "ebsac", "fp32"): {1: 100.0, 2: 200.0, 3: 100.0},
        ("small", "after", "ebsac", "compile"): {1: 300.0, 3: 320.0},  # round 2 failed after
    }
    lines = before_after.table(rates, ["small"], ["sac", "ebsac", "dredq"], "fp32", ["compile"])
    assert lines[0].startswith("| sizes | agent | before fp32 | after compile |")
    row = "| small | sac | 100 / 200 / 100 | 300 / 500 / 320 | 3.00 / 2.50 / 3.20 (3.00) |"
    assert lines[2] == row
    row = "| small | ebsac | 100 / 200 / 100 | 300 / 320 | 3.00 / 3.20 (3.10) |"  # rounds 1, 3
    assert lines[3] == row
    assert "no result" in lines[4]


def test_trees_this_checkout_a_directory_and_a_bad_revision(tmp_path):
    with before_after.tree(None) as here:
        assert here == ROOT
    with before_after.tree(str(tmp_path)) as folder:
        assert folder == tmp_path.resolve()
    bad = before_after.tree("no-such-revision-anywhere")
    with pytest.raises(SystemExit, match="neither a directory nor a git revision"), bad:
        pass


def _worktrees() -> str:
    return subprocess.run(
        ["git", "-C", str(ROOT), "worktree", "list"], capture_output=True, text=True
    ).stdout


@pytest.mark.timeout(240)
def test_one_round_against_a_worktree_of_head_prints_the_ratio_and_removes_it():
    if not (ROOT / ".git").exists():
        pytest.skip("not a git checkout: there is no revision to check out")
    cmd = [sys.executable, str(SCRIPT), "--before", "HEAD", "--agents", "sac", "--profiles",
           "small", "--before-variants", "fp32", "--after-variants", "fp32", "--rounds", "1",
           "--seconds", "0.2", "--core", "-1"]  # fmt: skip
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=220)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "round 1 small before: matmul peak" in done.stdout
    row = next(x for x in done.stdout.splitlines() if x.startswith("| small | sac |"))
    before, after, ratio = (c.strip() for c in row.strip("|").split("|")[2:])
    assert float(before) > 0 and float(after) > 0
    # (the ratio is printed to 2 decimals, the rates to 3-4 digits: a slow after-round, 0.18,
    # is off its rates' ratio by up to 0.005, more than 2 % of it)
    expected = float(after) / float(before)
    assert float(ratio.split()[0]) == pytest.approx(expected, rel=0.02, abs=0.0051)
    assert "srrl-before-after-" not in _worktrees()
