"""What each of the supervisor's links to the other processes (the robot, the actors, the
learners) goes through: the bus, the run's keys, who is alive (`Peers`), the decoder that counts
what it drops, the stop event, and the pacing."""

from __future__ import annotations

import dataclasses
from typing import Any

from shared.transport.keys import Keys
from shared.transport.messages import Decoder

from .peers import Peers


@dataclasses.dataclass(frozen=True)
class Wiring:
    bus: Any  # shared.transport.bus.Bus (a fake in the unit tests)
    keys: Keys
    peers: Peers
    decoder: Decoder
    stop: Any  # threading.Event: set on SIGTERM / SIGINT
    lockstep: bool
    fleet: bool = False  # one robot of a fleet: the actors serve every robot (`actor-<role>`)


class Link:
    """The base of a link: the wiring's parts as attributes."""

    def __init__(self, wiring: Wiring):
        self.bus, self.keys, self.peers = wiring.bus, wiring.keys, wiring.peers
        self.decoder, self.stop, self.lockstep = wiring.decoder, wiring.stop, wiring.lockstep
        self.fleet = wiring.fleet
