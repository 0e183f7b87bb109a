"""`srrl router` (a Zenoh router as a Python session: no zenohd needed) and `srrl certs` (a CA
and TLS certificates for every process kind)."""

from __future__ import annotations

import argparse
import logging
import signal
import threading
from pathlib import Path

from shared.runtime.net import endpoint_arg

log = logging.getLogger("srrl.network")


def cmd_router(args: argparse.Namespace) -> int:
    from shared.transport.bus import run_router
    from shared.transport.tls import access_control, link_config

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    tls = acl = None
    if args.tls is not None:
        tls = link_config(args.tls, "router")
        acl = None if args.no_acl else access_control()
    default = "tls/0.0.0.0:7447" if tls else "tcp/0.0.0.0:7447"
    run_router(args.listen or [default], stop, tls, acl)
    return 0


def cmd_certs(args: argparse.Namespace) -> int:
    from shared.transport.tls import make_certs

    if (args.folder / "ca.pem").exists() and not args.force:
        log.error(
            "%s already holds a CA (ca.pem): a new one would lock out every host that has the "
            "old folder; pass --force to replace it",
            args.folder,
        )
        return 2
    folder = make_certs(args.folder, args.host)
    log.info("certificates in %s: ca.pem, and <kind>.pem/.key for each process kind", folder)
    log.info("copy the folder to every host, without ca.key; pass --tls %s", folder)
    return 0


def add_network(sub: argparse._SubParsersAction) -> None:
    r = sub.add_parser("router", help="a Zenoh router (a Python session; no zenohd needed)")
    r.add_argument(
        "--listen",
        action="append",
        default=[],
        type=endpoint_arg,
        metavar="ENDPOINT",
        help="endpoint(s) to listen on (tcp/0.0.0.0:7447; tls/0.0.0.0:7447 with --tls)",
    )
    r.add_argument("--tls", type=Path, default=None, metavar="DIR", help="`srrl certs` folder")
    r.add_argument(
        "--no-acl", action="store_true", help="with --tls: no access control (not advised)"
    )
    r.set_defaults(func=cmd_router)
    c = sub.add_parser("certs", help="make a CA and TLS certificates for every process kind")
    c.add_argument("folder", type=Path, metavar="DIR", help="where to write them")
    c.add_argument(
        "--host",
        action="append",
        default=[],
        help="a name or IP the router is reached by (repeatable; localhost is always in)",
    )
    c.add_argument(
        "--force", action="store_true", help="replace the CA and certificates already in DIR"
    )
    c.set_defaults(func=cmd_certs)
