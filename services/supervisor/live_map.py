"""The robot's live map for the operator (GET /api/map, the fleet page's drawing): where it is,
what its lidar sees, its recent path, where the forward agent handed over to the reset agent and
where a violation happened. The control loop traces every decision (`trace`); the page reads
`view()`. The geometry is the run's env configuration (a real robot's: its site file's corridor
and bay, which join the env settings). Thread-safe: one lock."""

from __future__ import annotations

import threading
from collections import deque
from typing import Any

import numpy as np

from shared.env.top_view import echoes, geometry

TRAIL = 400  # poses of the recent path (20 s at 20 Hz)
MARKS = 20  # handovers and violations kept


class LiveMap:
    def __init__(self, env_cfg: Any):
        self.cfg = env_cfg  # EnvConfig, or None for an env without the bay's geometry
        self._lock = threading.Lock()
        self._obs: np.ndarray | None = None
        self._info: dict[str, Any] = {}
        self._role = "forward"
        self._trail: deque[list[float]] = deque(maxlen=TRAIL)
        self._handovers: deque[list[float]] = deque(maxlen=MARKS)
        self._violations: deque[list[Any]] = deque(maxlen=MARKS)
        self._geometry: tuple[float, dict[str, Any]] | None = None

    def trace(self, obs: Any, info: dict[str, Any], role: str) -> None:
        """After a decision: the robot's state now (the same state twice adds nothing)."""
        pose = info.get("pose")
        if pose is None or len(pose) < 3 or obs is None:
            return
        xy = [round(float(pose[0]), 3), round(float(pose[1]), 3)]
        with self._lock:
            if self._info is info and self._role == role:
                return
            if role == "reset" and self._role == "forward":
                self._handovers.append(xy)
            if info.get("collision") or info.get("out_of_bounds"):
                cause = "collision" if info.get("collision") else "out of bounds"
                if not self._violations or self._violations[-1][:2] != xy:
                    self._violations.append([*xy, cause])
            if not self._trail or self._trail[-1] != xy:
                self._trail.append(xy)
            self._obs, self._info, self._role = obs, info, role

    def view(self) -> dict[str, Any]:
        with self._lock:
            obs, info, role = self._obs, dict(self._info), self._role
            out = {
                "role": role,
                "trajectory": list(self._trail),
                "handovers": list(self._handovers),
                "violations": list(self._violations),
            }
        pose = info.get("pose")
        out["pose"] = None if pose is None else [float(v) for v in pose[:3]]
        target = info.get("target_pose")
        out["target"] = None if target is None else [float(v) for v in target[:3]]
        if self.cfg is None or obs is None:
            return out
        bay_x = float(info.get("bay_x", self.cfg.bay_x_range[0]))
        if self._geometry is None or self._geometry[0] != bay_x:  # a hard reset moved the bay
            self._geometry = (bay_x, geometry(self.cfg, bay_x))
        out.update(self._geometry[1])
        out["scan"] = echoes(self.cfg, obs, out["pose"])
        return out
