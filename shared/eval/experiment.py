"""`srrl experiment PLAN --out DIR`: every (configuration, seed) of a plan as its own
`srrl train` process, as many at once as the machine has cores (torch threads split between
them), resumable, with a progress line; or, past one machine, as submitit jobs (SLURM).

Why submitit and not Ray: the clusters this targets run SLURM; submitit submits a picklable
function per job with no service to run besides SLURM itself, and has a local executor that tests
the same path on a laptop. Ray would need its own cluster started on top of SLURM.

Resuming: a run whose folder holds `done.json` is skipped; one with a checkpoint continues with
`srrl train --resume` (exactly, the trainers guarantee it); one interrupted before its first
checkpoint starts over. Each attempt writes a header line to `RUN/train.log`; `done.json` holds
the last attempt's wall time, the step it started from, how many attempts the run took and
which code versions they ran (`code`, provenance.py).
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from ..storage.run_folder import RunFolder
from .plan import Job, Plan
from .provenance import UNRECORDED, run_version

log = logging.getLogger(__name__)


def available_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def command(job: Job) -> tuple[str, ...]:
    """The `srrl train` arguments for the job's current state: resume, or start (over)."""
    folder = RunFolder(job.folder)
    if folder.latest.is_file() or folder.step_checkpoints():  # the trainer finds an intact one
        return job.resume_argv()
    if job.folder.exists():  # interrupted before its first checkpoint: nothing to resume from
        for path in job.folder.iterdir():  # it starts over; the earlier attempts' train.log stays
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path)
            elif path != folder.train_log:
                path.unlink()
    return job.argv


def thread_env(threads: int) -> dict[str, str]:
    """The environment of one run: its share of the cores for torch (intra-op) and BLAS."""
    env = dict(os.environ)
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        env[var] = str(threads)
    return env


def current_step(folder: Path) -> int:
    """The last step a run wrote to its metrics.jsonl (0 before any line)."""
    path = RunFolder(folder).metrics
    try:
        with path.open("rb") as f:
            f.seek(max(0, path.stat().st_size - 4096))
            lines = f.read().decode(errors="replace").splitlines()
    except OSError:
        return 0
    for line in reversed(lines):
        try:
            return int(json.loads(line)["step"])
        except (ValueError, KeyError, TypeError):
            continue
    return 0


ATTEMPT = "# srrl experiment: attempt from step "
CODE = ", code "  # then the code version and matmul library (provenance.run_version)


def start_attempt(job: Job) -> tuple[tuple[str, ...], int]:
    """The job's arguments and the step this attempt starts from, noted as a header line in its
    train.log: 0 when it starts over; on a resume the newest step_<N>.pt's N (save_trainer
    writes latest.pt as its copy, so the trainer resumes there unless both are damaged);
    None (unknown here) where latest.pt is left without its step files."""
    argv = command(job)
    folder = RunFolder(job.folder)
    newest = folder.step_checkpoints()
    from_step = 0 if argv == job.argv else newest[0][0] if newest else None
    job.folder.mkdir(parents=True, exist_ok=True)
    with folder.train_log.open("a") as out:
        step = "?" if from_step is None else from_step
        when = time.strftime("%Y-%m-%d %H:%M:%S")
        out.write(f"{ATTEMPT}{step} at {when}{CODE}{run_version()}\n")
    return argv, from_step


def mark_done(job: Job, wall_s: float, from_step: int | None = 0) -> None:
    """done.json: `wall_s` is the last attempt's (steps from_step to steps), `attempts` counts
    every start in train.log (a start over keeps it), `code` the code versions they ran
    (provenance.py; UNRECORDED for a header line from before the version was noted)."""
    log_file = RunFolder(job.folder).train_log
    text = log_file.read_text(errors="replace") if log_file.is_file() else ""
    heads = [line for line in text.splitlines() if line.startswith(ATTEMPT)]
    codes = [h.rsplit(CODE, 1)[1].strip() if CODE in h else UNRECORDED for h in heads]
    data = {"name": job.name, "seed": job.seed, "steps": job.steps, "wall_s": wall_s}
    data |= {"from_step": from_step, "attempts": max(1, len(heads))}
    data["code"] = list(dict.fromkeys(codes)) or [run_version()]
    RunFolder(job.folder).done.write_text(json.dumps(data))


class Progress:
    """Runs done, steps/s and ETA over all jobs, as one log line every `every_s` seconds."""

    def __init__(self, jobs: Sequence[Job], every_s: float):
        self.jobs, self.every_s = list(jobs), every_s
        self.total = sum(j.steps for j in jobs)
        self.t0, self.last = time.monotonic(), -float("inf")
        self.s0 = self.steps_done()

    def steps_done(self) -> int:
        return sum(j.steps if j.done else min(j.steps, current_step(j.folder)) for j in self.jobs)

    def line(self, running: int) -> str:
        done_steps, dt = self.steps_done(), max(time.monotonic() - self.t0, 1e-9)
        rate = (done_steps - self.s0) / dt
        left = self.total - done_steps
        eta = time.strftime("%H:%M:%S", time.gmtime(left / rate)) if rate > 0 else "?"
        finished = sum(j.done for j in self.jobs)
        return (
            f"{finished}/{len(self.jobs)} runs done, {running} running, "
            f"{done_steps}/{self.total} steps, {rate:.0f} steps/s, ETA {eta}"
        )

    def maybe_log(self, running: int) -> None:
        if time.monotonic() - self.last >= self.every_s:
            self.last = time.monotonic()
            log.info("%s", self.line(running))


def run_local(
    jobs: Sequence[Job],
    workers: int | None = None,
    progress_every_s: float = 30.0,
    poll_s: float = 1.0,
    on_done: Callable[[Job], None] | None = None,
) -> list[Job]:
    """Run the jobs as child processes, `workers` at a time; returns the jobs that failed.
    `on_done(job)` runs after each job that finished (`srrl experiment --archive`)."""
    todo = [j for j in jobs if not j.done]
    cores = available_cores()
    workers = max(1, min(workers or cores, len(todo) or 1))
    threads = max(1, cores // workers)
    log.info(
        "%d runs (%d done already): %d at a time, %d torch thread(s) each",
        len(jobs),
        len(jobs) - len(todo),
        workers,
        threads,
    )
    env, progress = thread_env(threads), Progress(jobs, progress_every_s)
    running: dict[subprocess.Popen, tuple[Job, float, int]] = {}
    failed: list[Job] = []
    try:
        while todo or running:
            while todo and len(running) < workers:
                job = todo.pop(0)
                argv, from_step = start_attempt(job)
                with (RunFolder(job.folder).train_log).open("ab") as out:
                    proc = subprocess.Popen(
                        train_command(argv), stdout=out, stderr=subprocess.STDOUT, env=env
                    )
                running[proc] = (job, time.monotonic(), from_step)
                log.debug("started %s seed %d: %s", job.name, job.seed, " ".join(argv))
            for proc in [p for p in running if p.poll() is not None]:
                job, started, from_step = running.pop(proc)
                if proc.returncode == 0:
                    mark_done(job, time.monotonic() - started, from_step)
                    log.info("finished %s seed %d", job.name, job.seed)
                    if on_done is not None:
                        on_done(job)
                else:
                    failed.append(job)
                    log.error(
                        "%s seed %d failed (exit %d): see %s",
                        job.name,
                        job.seed,
                        proc.returncode,
                        RunFolder(job.folder).train_log,
                    )
            progress.maybe_log(len(running))
            time.sleep(poll_s)
    finally:  # interrupted: stop the children; their checkpoints let the next call resume
        for proc in running:
            proc.terminate()
        for proc in running:
            proc.wait()
    log.info("%s", progress.line(0))
    return failed


def train_command(argv: Sequence[str]) -> list[str]:
    """`srrl train …` as a child process (the command line is the top layer: started, never
    imported, from here)."""
    return [sys.executable, "-m", "shared.cli", "--log-level", "WARNING", *argv]


def run_job(argv: Sequence[str], folder: str, name: str, seed: int, steps: int) -> int:
    """One job in a submitit worker (SLURM or local): `srrl train` beside this process."""
    job = Job(name, seed, Path(folder), steps, tuple(argv))
    started, (argv, from_step) = time.monotonic(), start_attempt(job)
    with RunFolder(job.folder).train_log.open("ab") as out:
        rc = subprocess.run(train_command(argv), stdout=out, stderr=subprocess.STDOUT).returncode
    if rc != 0:
        raise RuntimeError(f"{name} seed {seed}: srrl train exited {rc}")
    mark_done(job, time.monotonic() - started, from_step)
    return rc


def run_submitit(
    jobs: Sequence[Job],
    out: Path,
    cluster: str,
    parameters: dict,
    progress_every_s: float = 30.0,
) -> list[Job]:
    """Submit each unfinished job to submitit's `cluster` ("slurm" or "local") and wait."""
    import submitit

    executor = submitit.AutoExecutor(folder=Path(out) / "submitit", cluster=cluster)
    executor.update_parameters(**parameters)
    todo = [j for j in jobs if not j.done]
    submitted = [
        (j, executor.submit(run_job, list(j.argv), str(j.folder), j.name, j.seed, j.steps))
        for j in todo
    ]
    log.info("submitted %d jobs to %s (%d done already)", len(todo), cluster, len(jobs) - len(todo))
    progress, failed = Progress(jobs, progress_every_s), []
    while any(not s.done() for _, s in submitted):
        progress.maybe_log(sum(not s.done() for _, s in submitted))
        time.sleep(1.0)
    for job, sub in submitted:
        try:
            sub.result()
        except Exception as err:  # submitit re-raises the job's error here
            log.error("%s seed %d failed: %s", job.name, job.seed, err)
            failed.append(job)
    log.info("%s", progress.line(0))
    return failed


def describe(plan: Plan, jobs: Sequence[Job]) -> str:
    rows = [
        f"{j.name} seed {j.seed}{' (done)' if j.done else ''}: srrl {' '.join(j.argv)}"
        for j in jobs
    ]
    done = sum(j.done for j in jobs)
    return "\n".join([f"{len(jobs)} runs × {plan.steps} steps ({done} done)", *rows])
