"""Every Zenoh key expression of the system, built here and nowhere else.

    srrl/<robot>/cmd                       supervisor → robot: Command (BLOCK, high priority)
    srrl/<robot>/obs                       robot → supervisor: Observation (BLOCK)
    srrl/<robot>/actor/<role>/act          query: ActRequest → ActReply
    srrl/<robot>/actor/reset/score         query: ScoreRequest → ScoreReply (Eq. 8)
    srrl/*/actor/<role>/act, …/score       a fleet's actor (`--fleet`): one for every robot
    srrl/<robot>/turn                      a fleet in lockstep: Turn (the round-robin's counts)
    srrl/learner/<role>/transitions        pub (realtime) or query (lockstep): Transitions
    srrl/learner/<role>/examples           query: Examples → LearnerAck (EBSAC's S*)
    srrl/learner/<role>/weights            pub: Weights (latest wins); query: the latest Weights
    srrl/heartbeat/<service>               every process: Heartbeat
    srrl/alive/<service>                   liveliness token of every process

A `prefix` (default "srrl") keeps test runs and several deployments on one bus apart. Robot ids
and roles are checked so that no caller can build a key with wildcards or extra levels.
"""

from __future__ import annotations

from ..config.names import check_name
from ..srrl.events import ROLES


def _role(role: str) -> str:
    if role not in ROLES:
        raise ValueError(f"role must be one of {ROLES}, got {role!r}")
    return role


class Keys:
    """The key expressions of one deployment (`prefix`) and one robot."""

    def __init__(self, robot: str, prefix: str = "srrl"):
        self.robot = check_name("robot id", robot)
        self.prefix = check_name("key prefix", prefix)

    def _robot(self, *parts: str) -> str:
        return "/".join((self.prefix, self.robot, *parts))

    # robot side
    def cmd(self) -> str:
        return self._robot("cmd")

    def obs(self) -> str:
        return self._robot("obs")

    def act(self, role: str) -> str:
        return self._robot("actor", _role(role), "act")

    def score(self) -> str:
        return self._robot("actor", "reset", "score")

    def turn(self) -> str:
        return self._robot("turn")

    def turns(self) -> str:
        return f"{self.prefix}/*/turn"

    # a fleet's actor serves every robot: its queryables match any robot id
    def act_any(self, role: str) -> str:
        return "/".join((self.prefix, "*", "actor", _role(role), "act"))

    def score_any(self) -> str:
        return "/".join((self.prefix, "*", "actor", "reset", "score"))

    # learning side
    def transitions(self, role: str) -> str:
        return f"{self.prefix}/learner/{_role(role)}/transitions"

    def examples(self, role: str) -> str:
        return f"{self.prefix}/learner/{_role(role)}/examples"

    def weights(self, role: str) -> str:
        return f"{self.prefix}/learner/{_role(role)}/weights"

    # every process
    def heartbeat(self, service: str) -> str:
        return f"{self.prefix}/heartbeat/{check_name('service', service)}"

    def heartbeats(self) -> str:
        return f"{self.prefix}/heartbeat/*"

    def alive(self, service: str) -> str:
        return f"{self.prefix}/alive/{check_name('service', service)}"

    def alive_all(self) -> str:
        return f"{self.prefix}/alive/*"

    @staticmethod
    def service_of(key: str) -> str:
        """The last level of a heartbeat or liveliness key: the service's name."""
        return str(key).rsplit("/", 1)[-1]


def service_name(kind: str, role: str | None = None, robot: str | None = None) -> str:
    """`sim-r0`, `supervisor-r0`, `actor-forward-r0`, `learner-reset`: how a process is named
    (a fleet's actor serves every robot: `actor-forward`)."""
    parts = [kind] + ([role] if role else []) + ([robot] if robot else [])
    return check_name("service", "-".join(parts))
