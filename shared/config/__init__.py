"""The configuration layer: a run resolved from plain arguments (what both kinds share:
`settings.py`; profiles, `--set` pairs and the SRRL presets: `resolve.py`; a standalone run:
`standalone.py`), the digest its processes compare
(`run_spec.py`) and a run folder's config.yaml (`files.py`). The command line, the services and
`eval` depend on it; it depends on the core's typed configs only."""

from .resolve import resolve_srrl
from .run_spec import RunSpec, digest_of, run_spec
from .settings import ConfigError, Resolved, RunRequest, parse_pairs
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
