"""The actor service: `python -m services.actor --role forward|reset` (or `srrl-actor`). Its
inbox takes the role's weights (a ring of 1) and the action (and, for the reset role, score)
queries; `Server` (actor.py) answers them from the main loop. With `--fleet` it serves every
robot of the run (a policy server: one weights stream decoded once, one process per role for N
robots; each answer goes to the robot that asked, in arrival order)."""

from __future__ import annotations

import logging
import queue

import torch

from shared.runtime.process import quiet_gc
from shared.runtime.service import Service, run_service, service_parser

from .actor import Actor, Server

log = logging.getLogger("srrl.actor")


def main(argv: list[str] | None = None) -> int:
    p = service_parser("srrl-actor", "Policy server of one role (forward or reset).", role=True)
    p.add_argument("--threads", type=int, default=1, help="torch threads (1)")
    p.add_argument(
        "--fleet",
        action="store_true",
        help="serve every robot of the run (`actor-<role>`; `srrl up --robots N`), not --robot's",
    )
    args = p.parse_args(argv)
    return run_service(
        args, "actor", serve, before_bus=lambda _: torch.set_num_threads(max(1, args.threads))
    )


def serve(svc: Service) -> int:
    role, keys, bus = svc.args.role, svc.keys, svc.bus
    actor = Actor(svc.spec, role, svc.dims.obs_dim, svc.dims.act_dim, keys.robot)
    inbox: queue.Queue = queue.Queue()
    latest = bus.subscribe_latest(keys.weights(role), inbox, "weights")
    fleet = svc.args.fleet
    bus.queryable(keys.act_any(role) if fleet else keys.act(role), inbox, "act")
    if role == "reset":
        bus.queryable(keys.score_any() if fleet else keys.score(), inbox, "score")
    fetch = lambda: bus.request(keys.weights(role), b"", timeout=2.0, stop=svc.stop)  # noqa: E731
    server = Server(actor, inbox, latest, fetch, svc.decoder, svc.stop)
    server.fetch_weights()
    log.info("serving %s actions (weights version %d)", role, actor.version)
    quiet_gc()
    while not svc.stop.is_set():
        svc.beat.tick(
            lambda: {
                "weights_version": actor.version,
                "served": actor.served,
                "dropped": svc.decoder.total,
                "rejected_weights": actor.rejected_weights,
            }
        )
        server.step()
    log.info("stopped (%d requests served, weights version %d)", actor.served, actor.version)
    return 0
