"""Settings of the whole test session: one torch (OpenMP) thread per process, inherited by every
process a test starts. The suite runs on as many pytest-xdist workers as there are cores
(pyproject's addopts), so each worker gets a core; and two runs that must match bit for bit (a
resumed run and the one that never stopped, the services and the in-process trainer) compute
with the same thread count. (A module whose module-scoped fixture is costly — a training run,
certificates and a router, a report — keeps its tests on one worker with an xdist_group mark,
so the fixture is built once.)"""

import os

os.environ["OMP_NUM_THREADS"] = "1"
os.environ["MKL_NUM_THREADS"] = "1"
