"""A run folder's config.yaml: the resolved configuration, every field, as plain values.

standalone:  {"run": <TrainConfig>, "agent": <agent config>}
SRRL:        {"run": <SRRLRunConfig>, "forward": <agent>, "reset": <agent or null>}
services:    the SRRL sections plus "services" (robot, pacing, prefix, …; the supervisor)
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel

from ..rl.config import SACConfig, agent_config
from ..storage.run_folder import RunFolder


def standalone_config_dict(run: BaseModel, agent: SACConfig) -> dict[str, Any]:
    return {"run": run.model_dump(mode="json"), "agent": agent.model_dump(mode="json")}


def srrl_config_dict(run: BaseModel, forward: SACConfig, reset: SACConfig | None) -> dict:
    return {
        "run": run.model_dump(mode="json"),
        "forward": forward.model_dump(mode="json"),
        "reset": None if reset is None else reset.model_dump(mode="json"),
    }


def write_config(folder: Path, data: dict[str, Any]) -> Path:
    """RUN/config.yaml ← `data` (one of the dicts above)."""
    path = RunFolder(folder).config
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def _read(path: Path) -> Any:
    try:
        return yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError) as err:
        raise ValueError(f"cannot read the run configuration {path}: {err}") from None


def read_config(path: Path) -> tuple[dict[str, Any], SACConfig]:
    """A standalone config.yaml → (the run section as a dict, the agent config, validated)."""
    data = _read(path)
    if not isinstance(data, dict) or not isinstance(data.get("agent"), dict):
        raise ValueError(f"{path}: expected a mapping with 'run' and 'agent' sections")
    return dict(data.get("run") or {}), agent_from_dict(data["agent"])


def read_srrl_config(path: Path) -> tuple[dict[str, Any], SACConfig, SACConfig | None]:
    """An SRRL config.yaml → (the run section as a dict, forward config, reset config or None)."""
    data = _read(path)
    if not isinstance(data, dict) or not isinstance(data.get("forward"), dict):
        raise ValueError(f"{path}: not an SRRL run configuration (no 'forward' section)")
    reset = None if data.get("reset") is None else agent_from_dict(data["reset"])
    return dict(data.get("run") or {}), agent_from_dict(data["forward"]), reset


def is_srrl_run(folder: Path) -> bool:
    """Does folder/config.yaml describe an SRRL run (it has a `forward` section)?"""
    try:
        data = _read(RunFolder(folder).config)
    except ValueError:
        return False
    return isinstance(data, dict) and "forward" in data


def agent_from_dict(fields: dict[str, Any]) -> SACConfig:
    """An agent config from its dumped fields (the `agent` key names the variant)."""
    fields = dict(fields)
    name = fields.pop("agent", None)
    if name is None:
        raise ValueError("agent configuration lacks the 'agent' field naming the variant")
    # Every field is given, so the profile only matters for fields a hand-written file omits.
    return agent_config(name, "paper", **fields)
