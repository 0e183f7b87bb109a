"""An experiment plan: named configurations of `srrl train` × seeds, read from YAML and validated
once; each (run, seed) becomes one `srrl train` command line into `DIR/<name>/seed-<s>/`.

    seeds: [0, 1, 2]
    steps: 20000
    paper: tables23          # optional: the report puts the paper's numbers beside ours
    runs:
      dredq-ebsac: {framework: srrl, forward: dredq, reset: ebsac, profile: small,
                    set: {forward_step_limit: 300}}
"""

from __future__ import annotations

import dataclasses
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from ..config.settings import strict_yaml
from ..env.config import one_line
from ..storage.run_folder import RunFolder

PLANS_PACKAGE = "shared.eval.plans"


class RunSpec(BaseModel):
    """The arguments of `srrl train` for one configuration of a plan."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    framework: Literal["standalone", "srrl", "external"] = Field(
        "standalone", description="as `srrl train --framework`"
    )
    agent: str | None = Field(None, description="standalone: the agent")
    forward: str | None = Field(None, description="srrl/external: the forward agent")
    reset: str | None = Field(None, description="srrl: the reset agent (ebsac, lnt)")
    profile: Literal["paper", "small"] = Field("paper", description="agent sizes")
    env: str = Field("srrl/ChargingBay-v0", description="gymnasium id")
    steps: int | None = Field(None, ge=1, description="overrides the plan's steps")
    set: dict[str, Any] = Field(default_factory=dict, description="`--set key=value` pairs")
    env_set: dict[str, Any] = Field(default_factory=dict, description="`--env-set` pairs")
    cost: float = Field(
        1.0,
        gt=0,
        strict=True,  # a number, not `true` or "2"
        allow_inf_nan=False,
        description="its wall time relative to the plan's other runs (measured); scheduling only: "
        "within a seed the costliest start first, so that the runs left at the end are short",
    )

    @model_validator(mode="after")
    def _check(self) -> RunSpec:
        if self.framework == "standalone" and (self.agent is None or self.forward or self.reset):
            raise ValueError("a standalone run names `agent` (and no forward/reset)")
        if self.framework != "standalone" and self.agent is not None:
            raise ValueError(f"a {self.framework} run names `forward`/`reset`, not `agent`")
        if self.framework == "external" and self.reset is not None:
            raise ValueError("an external-resets run has no reset agent")
        return self


class Plan(BaseModel):
    """Configurations × seeds, all trained for `steps` environment steps."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    description: str = Field("", description="what the plan reproduces, in one paragraph")
    paper: Literal["table1", "tables23"] | None = Field(
        None, description="the paper's tables this plan reproduces (their numbers go beside)"
    )
    seeds: list[int] = Field(min_length=1, description="one run per configuration and seed")
    steps: int = Field(ge=1, description="environment steps of every run")
    runs: dict[str, RunSpec] = Field(min_length=1, description="name → `srrl train` arguments")

    @model_validator(mode="after")
    def _check(self) -> Plan:
        if len(set(self.seeds)) != len(self.seeds) or min(self.seeds) < 0:
            raise ValueError(f"seeds must be distinct and >= 0, got {self.seeds}")
        bad = [n for n in self.runs if not n or "/" in n or n.startswith(".")]
        if bad:
            raise ValueError(f"run names become folder names; bad: {bad}")
        return self


@dataclasses.dataclass(frozen=True)
class Job:
    """One (configuration, seed): its folder and the `srrl train` arguments that make it."""

    name: str
    seed: int
    folder: Path
    steps: int
    argv: tuple[str, ...]

    def resume_argv(self) -> tuple[str, ...]:
        return ("train", "--resume", str(self.folder), "--steps", str(self.steps))

    @property
    def done(self) -> bool:
        return RunFolder(self.folder).done.is_file()


def shipped_plans() -> list[str]:
    """Names of the plans in the package (`srrl experiment table1-small …`)."""
    root = resources.files(PLANS_PACKAGE)
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".yaml"))


def load_plan(source: str | Path) -> Plan:
    """A plan from a YAML file, or a shipped plan by name; errors name the file and the field."""
    path = Path(source)
    if path.is_file():
        text, where = path.read_text(), str(path)
    elif str(source) in shipped_plans():
        text = resources.files(PLANS_PACKAGE).joinpath(f"{source}.yaml").read_text()
        where = f"shipped plan {source}"
    else:
        raise ValueError(f"no plan file {source!r}; shipped plans: {', '.join(shipped_plans())}")
    try:
        data = strict_yaml(text)
        return Plan(**(data if isinstance(data, dict) else {"runs": data}))
    except ValidationError as err:
        raise ValueError(f"{where}: {one_line(err, Plan)}") from None
    except (yaml.YAMLError, TypeError) as err:
        raise ValueError(f"{where}: {' '.join(str(err).split())}") from None


def _key_values(values: dict[str, Any]) -> list[str]:
    out = []
    for key, value in values.items():
        text = yaml.safe_dump(value, default_flow_style=True).strip()
        out.append(f"{key}={text.removesuffix('...').strip()}")
    return out


def _pairs(flag: str, values: dict[str, Any]) -> list[str]:
    return [x for pair in _key_values(values) for x in (flag, pair)]


def train_argv(spec: RunSpec, steps: int, seed: int, folder: Path) -> tuple[str, ...]:
    """The `srrl train` arguments (after the program name) of one run."""
    argv = ["train", "--framework", spec.framework, "--profile", spec.profile, "--env", spec.env]
    for flag, value in (("--agent", spec.agent), ("--forward", spec.forward)):
        if value is not None:
            argv += [flag, value]
    if spec.reset is not None:
        argv += ["--reset", spec.reset]
    argv += ["--steps", str(steps), "--seed", str(seed), "--out", str(folder)]
    return (*argv, *_pairs("--set", spec.set), *_pairs("--env-set", spec.env_set))


def jobs(plan: Plan, out: Path, only: list[str] | None = None) -> list[Job]:
    """Every (configuration, seed) of the plan into out/<name>/seed-<s>/, seeds outermost: a
    plan stopped half-way has every configuration at its first seeds, a reportable comparison.
    Within a seed the costliest configurations come first (`cost`, ties in the plan's order):
    runs start in this order as workers free up, so a long run never starts last and leaves
    the other workers idle while it finishes alone."""
    unknown = sorted(set(only or []) - set(plan.runs))
    if unknown:
        raise ValueError(f"unknown run(s) {unknown}; the plan has {', '.join(plan.runs)}")
    out_jobs = []
    by_cost = sorted(plan.runs.items(), key=lambda item: -item[1].cost)  # sorted() is stable
    for seed in plan.seeds:
        for name, spec in by_cost:
            if only and name not in only:
                continue
            steps = spec.steps or plan.steps
            folder = Path(out) / name / f"seed-{seed}"
            out_jobs.append(Job(name, seed, folder, steps, train_argv(spec, steps, seed, folder)))
    return out_jobs
