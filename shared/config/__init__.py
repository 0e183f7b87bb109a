"""The configuration layer: a run resolved from plain arguments (profiles, `--set` pairs, the
SRRL presets: `resolve.py`; a standalone run: `standalone.py`), the digest its processes compare
(`run_spec.py`) and a run folder's config.yaml (`files.py`). The command line, the services and
`eval` depend on it; it depends on the core's typed configs only."""

from .resolve import (
    ConfigError,
    Resolved,
    RunRequest,
    parse_pairs,
    resolve_srrl,
)
from .run_spec import RunSpec, digest_of, run_spec
from .standalone import resolve_train

__all__ = [
    "ConfigError",
    "Resolved",
    "RunRequest",
    "RunSpec",
    "digest_of",
    "parse_pairs",
    "resolve_srrl",
    "resolve_train",
    "run_spec",
]
