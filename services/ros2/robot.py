"""A ROS 2 robot behind the robot-driver contract, without a bus and without a clock: what the
driver knows of the robot (`Sensors`: the newest scan in the env's lidar layout, the pose in the
corridor frame, the speed, the bumper) and the supervisor's commands (`Ros2Robot`: each seq at
most once, as the simulator; the observation, reward, collision, cost and info from the env's
own code, `ChargingBayEnv.measure`; an action through motion.py's `Drive`, a pose past its
`Reach` a jump). The service (service.py) feeds them.
"""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from typing import Any

import numpy as np

from shared.config.site import Site
from shared.env.world import beyond_walls
from shared.runtime.driver import NotStarted, Replies
from shared.transport.messages import Command

from .fit import best_pose, disagreement, scan_vs_world
from .motion import Drive, Pose, Reach

ZERO = (0.0, 0.0, 0.0)  # (v m/s, ω rad/s, steering angle rad): stand still


@dataclasses.dataclass
class Sensors:
    """The newest of each reading and when it came (monotonic seconds)."""

    distances: np.ndarray | None = None  # the env's lidar layout, metres, −1: no echo
    scan_at: float = -math.inf
    pose: Pose | None = None  # corridor frame
    pose_at: float = -math.inf
    pose_stamp: float = 0.0  # its header's stamp (s; 0: none): Δt between poses, with pose_at
    speed: float = 0.0
    # when the speed's own topic (`ros2.speed`) last came; None: the speed comes with the pose
    speed_at: float | None = None
    bumper: bool = False
    unheard: str | None = None  # why nothing hears the commands now (the robot's graph)
    received: Counter = dataclasses.field(default_factory=Counter)  # by topic kind
    refused: Counter = dataclasses.field(default_factory=Counter)  # undecodable, NaN, empty

    def stale(self, now: float, limit: float) -> str | None:
        """Why the readings cannot be used now (None: they can)."""
        if self.unheard is not None:  # a step's command would go nowhere: as good as stale
            return self.unheard
        if self.distances is None or self.pose is None:
            return "no scan yet" if self.distances is None else "no pose yet"
        if now - self.scan_at > limit:
            return f"the scan is {now - self.scan_at:.2f} s old"
        if now - self.pose_at > limit:
            return f"the pose is {now - self.pose_at:.2f} s old"
        if self.speed_at is not None and now - self.speed_at > limit:
            if math.isinf(self.speed_at):
                return "no speed yet"
            return f"the speed is {now - self.speed_at:.2f} s old"
        return None

    @classmethod
    def of(cls, site: Site) -> Sensors:
        """No readings yet, for `site`: its speed topic, if it names one, is watched as well."""
        return cls(speed_at=-math.inf if site.ros2.speed else None)


class Ros2Robot:
    """The supervisor's commands on a real robot. `handle` answers start, reset and hold at
    once and begins a step (its velocity command goes out now); `finish_step` answers it from
    the readings one control period later. No answer (None) when the readings are stale or a
    command is refused: the supervisor resends, or holds the robot; the base gets zeros."""

    def __init__(self, robot: str, env: Any, drive: Drive, stale_s: float,
                 outage_s: float | None = None, reach: Reach | None = None):  # fmt: skip
        self.robot, self.env, self.drive, self.stale_s = robot, env, drive, stale_s
        self.outage_s = outage_s  # stale this long while started: `start` is needed again
        self.reach = reach  # a pose past it (a jump) while started: `start` is needed again
        self.seen: tuple[Pose, float, float] | None = None  # the newest pose seen, at, stamp
        self.moving = False  # from a start or reset on, until a hold: the pose follows the base
        self.jumps = 0
        self.replies = Replies()
        self.started = False  # zeros until the supervisor's `start` (after any reconnect)
        # +1 at each outage or jump: the heartbeat says it, and the supervisor starts the robot
        # again as after a restart of its driver (a step chosen before is never run after)
        self.epoch = 0
        self.stale_since: float | None = None
        self.news: list[tuple[str, str]] = []  # (level, line) to log: staleness, an outage
        self.driving = ZERO  # the command the base gets each tick while it may move
        self.pending: Command | None = None  # a step waiting for its observation
        self.applied_seq = -1  # the newest step whose command went to the base
        self.steps = 0
        self.deadman = 0
        self.stale_stops = 0
        self.why_stale: str | None = None
        self.misfits = 0  # starts and resets whose scan did not fit the world at the pose
        self._judged: tuple | None = None  # the last start or reset judged (kind, seq, …)

    @property
    def last_seq(self) -> int:
        return self.replies.last_seq

    def handle(self, cmd: Command, sensors: Sensors, now: float) -> bytes | None:
        resent = self.replies.resend_of(cmd)
        if resent is not None:
            return resent
        if cmd.kind == "step":
            self._refuse_unstarted()
            if cmd.action is None:
                raise ValueError("step without an action")
            if cmd.action.shape != (2,) or np.abs(cmd.action).max() > 1.0 + 1e-6:
                raise ValueError("action must be 2 numbers in [-1, 1]")
            if self._unusable(sensors, now):
                return None
            self._refuse_unstarted()  # (a jump judged just now)
            if cmd.seq == self.applied_seq:  # driven already, then stopped (stale, the deadman)
                self.pending = cmd  # its observation from the readings now: never driven twice
                return None
            self.driving = self.drive.command(cmd.action, sensors.speed)
            self.pending, self.applied_seq, self.moving = cmd, cmd.seq, True
            return None
        if cmd.kind not in Command.KINDS:
            raise ValueError(f"unknown command kind {cmd.kind!r}")
        if cmd.kind == "hold" and not self.started:
            raise NotStarted("hold before start (the first since this driver began, or since an "
                             "outage or a jump): its zeros hold the robot")  # fmt: skip
        self.driving, self.pending, self.moving = ZERO, None, False
        if self._unusable(sensors, now):
            return None
        examples = None
        if cmd.kind in ("start", "reset"):  # a new episode: the wheels are straight
            self.drive.reset()
            self._judge_fit(cmd, sensors)
        if cmd.kind == "start":
            self.started, self.applied_seq = True, -1  # (a new supervisor numbers anew)
            if cmd.n_examples > 0:  # S*: drawn from ρ0 of this site's world, in simulation
                examples = np.asarray(
                    self.env.sample_success_examples(cmd.n_examples), np.float32
                ).reshape(cmd.n_examples, -1)
        # the next transition begins at this observation: from a start or reset on, the pose
        # must follow the base (after a hold the operator may move the robot)
        self.moving = cmd.kind != "hold"
        return self._answer(cmd, sensors, examples=examples, stepped=False)

    def _refuse_unstarted(self) -> None:
        if self.started:
            return
        if self.epoch > 0:
            raise NotStarted("step after an outage of the readings or a jump of the pose: "
                             "a new start is needed")  # fmt: skip
        raise NotStarted("step before start")

    def finish_step(self, sensors: Sensors, now: float) -> bytes | None:
        """The pending step's observation (None while the readings are stale, or after a jump
        judged now: no answer, so no transition spans it)."""
        if self.pending is None or self._unusable(sensors, now):
            return None
        if self.pending is None:  # a jump judged just now dropped it
            return None
        cmd, self.pending = self.pending, None
        self.steps += 1
        return self._answer(cmd, sensors, examples=None, stepped=True)

    def stop(self) -> bool:
        """The deadman: no command in time while driving. The base gets zeros until the next.
        Counted (True) only while the readings are fresh: stale, the step is unanswered because
        of them, and the base has zeros already."""
        self.driving, self.pending = ZERO, None
        if self.why_stale is not None:
            return False
        self.deadman += 1
        return True

    def command_now(self, sensors: Sensors, now: float) -> tuple[float, float, float]:
        """What the base gets this tick: the step's command while started and fresh, else 0."""
        if not self.started or self.stale_now(sensors, now):
            return ZERO
        return self.driving

    def stale_now(self, sensors: Sensors, now: float) -> bool:
        """Are the readings stale now? Their staleness beginning and ending is news; stale for
        `outage_s` while started is an outage: the robot needs `start` again (a new epoch)."""
        self._judge_motion(sensors)
        why = sensors.stale(now, self.stale_s) or self._beyond_walls(sensors)
        if why is not None and self.why_stale is None:  # staleness begins
            self.stale_since = now
            if self.driving != ZERO:
                self.stale_stops += 1  # a stop for staleness, counted once per episode of it
            if self.started:
                self.news.append(("warning", f"readings stale ({why}): zero command"))
        elif why is None and self.why_stale is not None and self.started:
            self.news.append(("info", f"readings fresh after {now - self.stale_since:.2f} s"))
        if (why is not None and self.started and self.outage_s is not None
                and now - self.stale_since >= self.outage_s):  # fmt: skip
            self._new_epoch(f"outage: readings stale for {now - self.stale_since:.2f} s ({why})")
        self.why_stale = why
        return why is not None

    def _new_epoch(self, why: str) -> None:
        """The robot is not where a step chosen now would think: stopped until a new `start`."""
        self.started, self.driving, self.pending, self.moving = False, ZERO, None, False
        self.epoch += 1
        self.news.append(("warning", f"{why}: the supervisor must start the robot again "
                                     f"(epoch {self.epoch})"))  # fmt: skip

    def _judge_motion(self, sensors: Sensors) -> None:
        """A new pose against the one before, from a start or reset on while the steps drive
        the base (a deadman stop included), not while held (a hard reset's human carries the
        robot; a start or reset takes the pose as it is): a jump needs a new start, as an
        outage does — the step under way is never answered, so no transition spans it. Δt is
        the longer of the arrival times' and the stamps' (samples that come bunched are no
        jump), the stamps' at most 1 s longer (a stamp clock that stepped hides no jump)."""
        if self.reach is None or sensors.pose is None:
            return
        new, last = (sensors.pose, sensors.pose_at, sensors.pose_stamp), self.seen
        if last is not None and last[1] == new[1]:
            return
        self.seen = new
        if last is None or not self.moving:
            return
        stamped = last[2] > 0.0 and new[2] > 0.0
        arrived = new[1] - last[1]
        dt = max(arrived, min(new[2] - last[2], arrived + 1.0) if stamped else 0.0)
        why = self.reach.jump(last[0], new[0], dt)
        if why is not None:
            self.jumps += 1
            self._new_epoch(why)

    def _judge_fit(self, cmd: Command, sensors: Sensors) -> None:
        """At a start or reset the robot stands: its scan should lie on the env's walls at its
        pose. One that does not (an odometry that drifted, a frame origin off, things in the
        corridor) is news and counted (the heartbeat's `scan_misfits`); it is answered all the
        same (the operator judges: the page shows the count, the log the figures)."""
        judged = (cmd.kind, cmd.seq, self.epoch, self.steps)  # a resent start runs again
        if sensors.distances is None or sensors.pose is None or judged == self._judged:
            return
        self._judged = judged
        warning = disagreement(scan_vs_world(self.env, sensors.pose, sensors.distances))
        if warning is not None:
            self.misfits += 1
            fitted = best_pose(self.env, sensors.pose, sensors.distances)  # (~20 ms: this once)
            dx, dy, dth = (f - p for f, p in zip(fitted, sensors.pose, strict=True))
            self.news.append(("warning", f"{cmd.kind} {cmd.seq}: {warning}; it fits best "
                                         f"{dx:+.2f} m along, {dy:+.2f} m across, {dth:+.3f} rad "
                                         f"from the pose read"))  # fmt: skip

    def _beyond_walls(self, sensors: Sensors) -> str | None:
        """A pose the whole robot beyond the walls is no robot's (a wrong `bay.frame_origin`, an
        odometry that restarted): unusable as a stale one, never an observation."""
        cfg, (x, y, _) = self.env.cfg, sensors.pose
        if beyond_walls(cfg, self.env.bay_x, x, y, cfg.platform_width / 2):
            return f"the pose ({x:.2f}, {y:.2f}) is beyond the walls: check bay.frame_origin"
        return None

    def _unusable(self, sensors: Sensors, now: float) -> bool:
        if self.stale_now(sensors, now):
            self.driving = ZERO
            return True
        return False

    def _answer(self, cmd: Command, sensors: Sensors, examples: Any, stepped: bool) -> bytes:
        obs, reward, terminated, info = self.env.measure(
            sensors.pose, sensors.speed, self.drive.beta, sensors.distances, sensors.bumper
        )
        if not stepped:  # as the simulator: a start, reset or hold reports, it does not score
            reward, terminated = 0.0, False
        return self.replies.executed(cmd, self.robot, obs, reward, terminated, info, examples,
                                     self.deadman)  # fmt: skip
