"""`srrl report` on synthetic experiment folders with known values (issue 10)."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from shared import cli
from shared.eval.stats import iqm_ci

pytestmark = pytest.mark.xdist_group("eval_report")  # its module fixture, built once

REPS = 200  # bootstrap resamples: enough for a CI that contains the IQM, fast


def _write_run(folder: Path, srrl: bool, evals: list[dict]) -> None:
    folder.mkdir(parents=True)
    config = {"run": {"env_id": "srrl/ChargingBay-v0"}, "agent": {"agent": "sac"}}
    if srrl:
        config = {"run": {"env_id": "srrl/ChargingBay-v0"}, "forward": {}, "reset": None}
    (folder / "config.yaml").write_text(yaml.safe_dump(config))
    lines = [{"kind": "episode", "step": 1, "return": 0.0}]
    lines += [{"kind": "eval", **e} for e in evals]
    (folder / "metrics.jsonl").write_text("".join(json.dumps(x) + "\n" for x in lines))


def test_iqm_of_a_known_set_and_a_ci_that_contains_it():
    iqm, lo, hi = iqm_ci([1, 2, 3, 4, 5, 6, 7, 8], reps=REPS)
    assert iqm == pytest.approx(4.5)  # the mean of the middle half: 3, 4, 5, 6
    assert lo <= iqm <= hi and lo < hi
    assert iqm_ci([100.0, 1, 2, 3], reps=REPS)[0] == pytest.approx(2.5)  # the outlier is cut
    assert iqm_ci([7.0]) == (7.0, 7.0, 7.0)


@pytest.fixture(scope="module")
def experiment(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("experiment")
    plan = {"paper": "tables23", "seeds": [0, 1, 2, 3], "steps": 200, "runs": {}}
    for name in ("sac-external", "dredq-ebsac"):
        plan["runs"][name] = {"framework": "external", "forward": "sac"}
        for seed in range(4):
            evals = [
                {
                    "step": step,
                    "forward_return_mean": float(seed + step / 100),
                    "hard_resets": 10 * (seed + 1) * step / 100,
                    "forward_violations": seed,
                    "reset_violations": 1,
                    "reset_violations_after_takeover": seed % 2,
                    "soft_reset_share_last100": None if step == 100 else 0.5,
                    "forward_delta_theta": math.radians(5.0),
                    "forward_delta_x": 0.1 * (seed + 1),
                }
                for step in (100, 200)
            ]
            _write_run(root / name / f"seed-{seed}", True, evals)
    for seed in range(2):
        evals = [{"step": 200, "return_mean": 12.0 + seed, "violations": 3, "hard_resets": 40}]
        _write_run(root / "sac" / f"seed-{seed}", False, evals)
    # Still running (short of the plan's 200 steps): its last line is not final, so it is left out.
    _write_run(root / "sac" / "seed-2", False, [{"step": 100, "return_mean": 99.0}])
    (root / "plan.yaml").write_text(yaml.safe_dump(plan, sort_keys=False))
    assert cli.main(["report", str(root), "--reps", str(REPS)]) == 0
    return root / "report"


def test_summary_csv_holds_iqm_and_ci_of_each_final_eval_line(experiment):
    with (experiment / "summary.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == ["run", "metric", "iqm", "ci_low", "ci_high", "n"]
    by = {(r["run"], r["metric"]): r for r in rows}
    hard = by[("sac-external", "hard_resets")]
    finals = [20.0 * (s + 1) for s in range(4)]  # 20, 40, 60, 80 at the final step
    assert float(hard["iqm"]) == pytest.approx(np.mean(finals[1:3])) and hard["n"] == "4"
    assert float(hard["ci_low"]) <= float(hard["iqm"]) <= float(hard["ci_high"])
    assert float(by[("sac", "return_mean")]["iqm"]) == pytest.approx(12.5)
    # Δθ: radians in the raw data, degrees in the report (the paper's Table 3).
    assert float(by[("dredq-ebsac", "forward_delta_theta_deg")]["iqm"]) == pytest.approx(5.0)


def test_tables_are_shaped_like_the_papers_with_its_numbers_beside(experiment):
    table2 = (experiment / "table2.md").read_text().splitlines()
    assert "Hard resets ↓" in table2[2] and "Hard resets ↓ (paper)" in table2[2]
    rows = [line for line in table2 if line.startswith("| sac-external")]
    assert len(rows) == 1 and "5159.50 [5129.16, 5196.16]" in rows[0]
    assert "| sac |" not in "\n".join(table2)  # standalone runs go to Table 1 only
    table3 = (experiment / "table3.md").read_text()
    assert "Δθ [°] ↓" in table3 and "5.00 [5.00, 5.00]" in table3
    assert "8.21 [2.27, 12.66]" in table3  # DREDQ + EBSAC's Δθ in the paper
    with (experiment / "table2.csv").open() as f:
        csv_rows = list(csv.DictReader(f))
    assert [r["run"] for r in csv_rows] == ["sac-external", "dredq-ebsac"]
    assert float(csv_rows[0]["hard_resets_paper_iqm"]) == 5159.5
    table1 = (experiment / "table1.md").read_text()
    assert "| sac | 2 | 12.50" in table1 and "(paper)" not in table1  # the plan is Tables 2-3
    # reset violations soon after the takeover stand beside the reset violations (IQM of 0, 1,
    # 0, 1 over the middle two seeds: 0.5)
    head = table2[2].split(" | ")
    takeover = head.index("…within 50 steps of takeover")
    assert head[takeover - 1].startswith("Reset violations")
    assert rows[0].split(" | ")[takeover].startswith("0.50 [")
    # a plan shorter than the paper's says that its numbers are a target, not a comparison
    assert "after 1,500,000 steps; these runs had 200" in "\n".join(table2)
    assert "these runs had" not in table1


def test_figures_are_written(experiment):
    for name in ("fig3.png", "fig4.png"):
        assert (experiment / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "![fig4](fig4.png)" in (experiment / "report.md").read_text()


def test_report_of_an_empty_folder_is_a_usage_error(tmp_path):
    assert cli.main(["report", str(tmp_path)]) == 2


def test_a_report_says_when_its_seeds_come_from_several_code_versions(tmp_path):
    evals = [{"step": 200, "return_mean": 12.0, "violations": 3, "hard_resets": 40}]
    for seed, code in enumerate(["aaaaaaaaaaaa", "bbbbbbbbbbbb"]):
        folder = tmp_path / "sac" / f"seed-{seed}"
        _write_run(folder, False, evals)
        (folder / "done.json").write_text(json.dumps({"name": "sac", "code": [code]}))
    assert cli.main(["report", str(tmp_path), "--reps", str(REPS)]) == 0
    text = (tmp_path / "report" / "report.md").read_text()
    assert "2 code versions: aaaaaaaaaaaa (sac/seed-0); bbbbbbbbbbbb (sac/seed-1)" in text
