"""A service process's own housekeeping: its log lines, its stop signal, and a garbage collector
that keeps out of the control period."""

from __future__ import annotations

import faulthandler
import gc
import logging
import signal
import threading
import time
from typing import Any

log = logging.getLogger("srrl")

# A service's exit status when what it needs is not there yet (its router): EX_TEMPFAIL. srrl up
# restarts it (with its backoff) and never counts it as a crash that repeats itself.
TRY_AGAIN = 75
GC_SLOW_S = 0.02  # a collection longer than this is logged: it eats into a 50 ms control period
_gc_started = [0.0]


def setup_logging(level: str, name: str) -> None:
    """Logging with the process's name; SIGUSR1 dumps every thread's stack (a stuck process)."""
    faulthandler.register(signal.SIGUSR1, all_threads=True)
    logging.basicConfig(
        level=getattr(logging, str(level).upper(), logging.INFO),
        format=f"%(asctime)s {name} %(levelname)s %(message)s",
        datefmt="%H:%M:%S",
    )


def install_stop() -> threading.Event:
    """SIGTERM and SIGINT set the returned event; the main loop checks it and exits cleanly."""
    stop = threading.Event()

    def on_signal(signum: int, _frame: Any) -> None:
        log.info("%s received: stopping", signal.Signals(signum).name)
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    return stop


def quiet_gc() -> None:
    """For the processes on the robot's control path (sim, actors, supervisor): what start-up
    allocated is moved out of the collector's sight, and young collections run less often, so a
    full collection does not land in the middle of a control period."""
    gc.collect()
    gc.freeze()
    gc.set_threshold(20_000, 50, 100)
    if _gc_watch not in gc.callbacks:
        gc.callbacks.append(_gc_watch)


def _gc_watch(phase: str, info: dict[str, Any]) -> None:
    """Log each slow garbage collection (a stall the deadman would see) with its generation."""
    if phase == "start":
        _gc_started[0] = time.perf_counter()
        return
    took = time.perf_counter() - _gc_started[0]
    if took > GC_SLOW_S:
        log.warning(
            "slow garbage collection: %.0f ms (generation %d, %d collected)",
            took * 1e3,
            info.get("generation", -1),
            info.get("collected", 0),
        )
