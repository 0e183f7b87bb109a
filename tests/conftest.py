"""Settings of the whole test session: one torch (OpenMP) thread per process and no compile worker
pool, inherited by every process a test starts. The suite runs on as many pytest-xdist workers
as there are cores (pyproject's addopts), so each worker gets a core; and two runs that must
match bit for bit (a resumed run and the one that never stopped, the services and the in-process
trainer) compute with the same thread count. (A module whose module-scoped fixture is costly — a
training run, certificates and a router, a report — keeps its tests on one worker with an
xdist_group mark, so the fixture is built once.)"""

import os

os.environ["OMP_NUM_THREADS"] = "1"
os.environ["MKL_NUM_THREADS"] = "1"
# torch.compile's Inductor compiles in this process rather than in a pool of worker processes
# (each of which imports torch): with a worker per core already, the pool only costs CPU —
# the captured-update tests took 46 s of CPU with it and 35 s without (cold caches, one core).
os.environ["TORCHINDUCTOR_COMPILE_THREADS"] = "1"


def pytest_configure(config):
    """Our package's bytecode, compiled once before the tests start the hundreds of processes
    (services, `srrl` commands) that import it: an editable install leaves it uncompiled, and
    where PYTHONDONTWRITEBYTECODE is set (as on CI's machines) every process would compile the
    same ~135 files again (~0.5 s each start on 2 cores). Python reads a .pyc even then; one
    that is stale is ignored and compiled anew, so this only saves time."""
    if hasattr(config, "workerinput"):  # a pytest-xdist worker: the controller did it
        return
    import compileall
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    for package in ("shared", "services"):
        compileall.compile_dir(root / package, quiet=1)
