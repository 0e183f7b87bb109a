"""The append-only audit log of what operators did (SPEC §5): JSON lines, each flushed and
fsync'ed before the action is confirmed — training's (RUN/audit.jsonl, the supervisor's
Operator) and an evaluation's (its folder's audit.jsonl, `srrl eval`'s page)."""

from __future__ import annotations

import json
import os
from collections import deque
from pathlib import Path
from typing import Any


class AuditLog:
    """Append-only JSON lines, each flushed and fsync'ed before the action is confirmed."""

    def __init__(self, path: Path | None, keep: int = 200):
        self.path = path
        self.recent: deque[dict[str, Any]] = deque(maxlen=keep)
        self.recent.extend(self.entries()[-keep:])

    def entries(self) -> list[dict[str, Any]]:
        """Every entry on disk (a line torn by a crash mid-write is left out: its action was
        never confirmed)."""
        out = []
        if self.path is not None and self.path.exists():
            for line in self.path.read_text().splitlines():
                try:
                    entry = json.loads(line)
                except ValueError:
                    continue
                if isinstance(entry, dict):
                    out.append(entry)
        return out

    def append(self, **entry: Any) -> dict[str, Any]:
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with open(self.path, "a") as f:
                f.write(json.dumps(entry) + "\n")
                f.flush()
                os.fsync(f.fileno())
        self.recent.append(entry)
        return entry
