"""`python -m services.supervisor.fleet --robot-page r0=http://127.0.0.1:8101 …`: the operator's
page of a fleet (`srrl up --robots N` starts it as `operator`): the gatherer is fleet_board.py,
the page and API web/fleet_app.py."""

from __future__ import annotations

import argparse
import logging
import signal
import threading

from shared.runtime.process import setup_logging

from .fleet_board import FleetBoard

log = logging.getLogger("srrl.fleet")


def parse_pages(pairs: list[str]) -> dict[str, str]:
    pages = {}
    for pair in pairs:
        robot, sep, url = pair.partition("=")
        if not sep or not robot or not url.startswith(("http://", "https://")):
            raise argparse.ArgumentTypeError(f"--robot-page {pair!r}: give ROBOT=http://HOST:PORT")
        if robot in pages:
            raise argparse.ArgumentTypeError(f"--robot-page: robot {robot} twice")
        pages[robot] = url.rstrip("/")
    return pages


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser("srrl-fleet", description="One operator page for a fleet.")
    p.add_argument("--robot-page", action="append", default=[], metavar="ROBOT=URL",
                   help="a robot and its supervisor's API (repeat per robot)")  # fmt: skip
    p.add_argument("--http-host", default="127.0.0.1", help="the page's host (127.0.0.1)")
    p.add_argument("--http-port", type=int, default=8080, help="the page's port (8080)")
    p.add_argument("--log-level", default="INFO")
    args = p.parse_args(argv)
    setup_logging(args.log_level, "operator")
    try:
        pages = parse_pages(args.robot_page)
        if not pages:
            raise argparse.ArgumentTypeError("give --robot-page ROBOT=URL for every robot")
    except argparse.ArgumentTypeError as err:
        log.error("%s", err)
        return 2
    from .web.app import HttpServer
    from .web.fleet_app import make_fleet_app

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    board = FleetBoard(pages)
    board.run(stop)
    http = HttpServer(make_fleet_app(board), args.http_host, args.http_port)
    http.start()
    log.info("fleet page for %s: %s/", ", ".join(pages), http.url)
    try:
        stop.wait()
    finally:
        http.stop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
