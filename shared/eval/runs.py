"""Reading an experiment folder: DIR/<name>/seed-<s>/{config.yaml, metrics.jsonl}, each seed's
`eval` lines, and which kind of run it is (standalone: Table 1; SRRL or external: Tables 2-3)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import yaml

from ..storage.metrics import eval_records
from ..storage.run_folder import RunFolder

# Raw data keep radians; the paper's Table 3 reports Δθ in degrees.
DERIVED = {"forward_delta_theta_deg": ("forward_delta_theta", math.degrees)}
DERIVED_STANDALONE = {"delta_theta_deg": ("delta_theta", math.degrees)}


@dataclasses.dataclass
class SeedRun:
    """One seed of one configuration: its eval lines, oldest first."""

    seed: int
    folder: Path
    evals: list[dict[str, Any]]

    @property
    def final(self) -> dict[str, Any]:
        return self.evals[-1]


@dataclasses.dataclass
class RunGroup:
    """All seeds of one configuration of the plan."""

    name: str
    kind: str  # "standalone" or "srrl" (SRRL and external resets: Tables 2-3)
    seeds: list[SeedRun]

    def final_values(self, metric: str) -> list[float]:
        """Each seed's value in its final eval line; seeds without a number are left out."""
        values = [s.final.get(metric) for s in self.seeds]
        return [float(v) for v in values if isinstance(v, int | float) and math.isfinite(v)]


def _with_derived(line: dict[str, Any]) -> dict[str, Any]:
    for table in (DERIVED, DERIVED_STANDALONE):
        for name, (source, convert) in table.items():
            if isinstance(line.get(source), int | float):
                line[name] = convert(line[source])
    return line


def read_evals(folder: Path) -> list[dict[str, Any]]:
    """The `eval` lines of folder/metrics.jsonl (a torn last line is skipped), plus degrees."""
    return [_with_derived(line) for _, line in eval_records(RunFolder(folder).metrics)]


def run_kind(folder: Path) -> str:
    data = yaml.safe_load(RunFolder(folder).config.read_text())
    return "srrl" if isinstance(data, dict) and "forward" in data else "standalone"


def load_experiment(root: Path) -> list[RunGroup]:
    """Every configuration folder under root with at least one seed that has an eval line."""
    root = Path(root)
    if not root.is_dir():
        raise ValueError(f"{root} is not a folder")
    groups = []
    for run_dir in sorted(p for p in root.iterdir() if p.is_dir()):
        seeds = []
        for seed_dir in sorted(run_dir.glob("seed-*")):
            evals = read_evals(seed_dir)
            if evals and RunFolder(seed_dir).config.is_file():
                seeds.append(SeedRun(int(seed_dir.name.split("-", 1)[1]), seed_dir, evals))
        if seeds:
            groups.append(RunGroup(run_dir.name, run_kind(seeds[0].folder), seeds))
    if not groups:
        raise ValueError(f"{root} holds no runs with eval lines (DIR/<name>/seed-<s>/)")
    return groups
