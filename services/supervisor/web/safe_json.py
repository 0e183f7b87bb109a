"""JSON out of what robots or clients sent, whatever they sent (the fleet's page, the
supervisor's 422s, which echo the input): ASCII-escaped
(a lone surrogate cannot be UTF-8 encoded: Starlette's JSONResponse raised, a 500) and with no
NaN or infinity (not JSON: a browser's JSON.parse refuses the whole answer), each such number
shown as null."""

from __future__ import annotations

import json
import math
from typing import Any

from fastapi.responses import JSONResponse


def finite(value: Any) -> Any:
    """`value` with every NaN or infinity, however deep, as None."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite(v) for v in value]
    return value


def dumps(content: Any) -> str:
    try:
        return json.dumps(content, ensure_ascii=True, allow_nan=False, separators=(",", ":"))
    except ValueError:  # a NaN or an infinity somewhere (rare: walked only then)
        return json.dumps(finite(content), ensure_ascii=True, separators=(",", ":"))


class SafeJSON(JSONResponse):
    def render(self, content: Any) -> bytes:
        return dumps(content).encode("ascii")
