"""`srrl experiment PLAN --out DIR`, `srrl report DIR` and `srrl archive DIR --out DEST`: the
evaluation's commands (the work is in shared/eval/; heavy imports stay inside the commands)."""

from __future__ import annotations

import argparse
import logging
import signal
import sys
from pathlib import Path

from .figures import written
from .train import make_run_env, non_negative_int, positive_int, resolve, train_parser

log = logging.getLogger("srrl")

EXECUTORS = ("processes", "submitit-local", "slurm")


def cmd_experiment(args: argparse.Namespace) -> int:
    from shared.eval import experiment
    from shared.eval.plan import jobs, load_plan

    try:
        plan = load_plan(args.plan)
        todo = jobs(plan, args.out, args.only or None)
        check_runs(todo)
        if not args.dry_run:  # a listing starts nothing: it needs no SLURM or submitit
            _check_executor(args.executor)
    except ValueError as err:
        log.error("%s", err)
        return 2
    changed = _changed_runs(args.out / "plan.yaml", plan)
    if changed and _started(args.out, plan if "steps" in changed else changed):
        log.error(
            "%s was started with another plan (%s differ): finished runs would not be rerun "
            "and resumed ones keep their old settings; use a new --out",
            args.out,
            ", ".join(changed),
        )
        return 2
    if args.dry_run:
        sys.stdout.write(experiment.describe(plan, todo) + "\n")  # the listing is the output
        return 0
    if args.archive is not None and args.archive.resolve() == args.out.resolve():
        log.error("--archive must be another folder than --out")
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "plan.yaml").write_text(_plan_yaml(plan))
    keep = (lambda job: _archive(args.out, args.archive)) if args.archive else None
    if keep is not None and any(j.done for j in todo):  # e.g. restored from an archive
        keep(None)
    signal.signal(signal.SIGTERM, _interrupt)  # stop the children as Ctrl-C does
    try:
        if args.executor == "processes":
            failed = experiment.run_local(todo, args.workers, args.progress_every, on_done=keep)
        else:
            cluster = "local" if args.executor == "submitit-local" else "slurm"
            params = {"timeout_min": args.timeout_min, "cpus_per_task": args.cpus_per_task}
            if args.partition:
                params["slurm_partition"] = args.partition
            failed = experiment.run_submitit(todo, args.out, cluster, params, args.progress_every)
            if keep is not None and any(j.done for j in todo):
                keep(None)
    except KeyboardInterrupt:
        log.warning("interrupted: the same command resumes from the runs' checkpoints")
        return 130
    if failed:
        log.error("%d of %d runs failed", len(failed), len(todo))
        return 1
    log.info("all %d runs done in %s; next: srrl report %s", len(todo), args.out, args.out)
    return 0


def check_runs(todo) -> None:
    """Each configuration of `todo` (its first seed) resolved from its own `srrl train` command
    line as that run will resolve it, and its env made, before any starts: a bad agent name,
    `set` key, env id or `env_set` key is a ValueError naming the run."""
    parser = train_parser()
    for name in dict.fromkeys(job.name for job in todo):
        job = next(j for j in todo if j.name == name)
        try:
            srrl, resolved = resolve(parser.parse_args(job.argv))
            make_run_env(srrl, resolved.run)
        except ValueError as err:
            raise ValueError(f"run {name}: {err}") from None


def _check_executor(executor: str) -> None:
    """submitit's executors need submitit; slurm also SLURM's commands (before anything starts)."""
    import importlib.util
    import shutil

    if executor == "processes":
        return
    if importlib.util.find_spec("submitit") is None:
        raise ValueError(f"--executor {executor} needs the submitit package: pip install submitit")
    if executor == "slurm" and shutil.which("srun") is None:
        raise ValueError(
            "--executor slurm needs SLURM (no srun on PATH): run it on the cluster's login node, "
            "or use --executor processes"
        )


def _started(out: Path, runs) -> list[str]:
    """The runs (names, or every run folder when `runs` is a plan) that trained in out already:
    a plan edited before anything ran (a typo fixed) may replace the old one."""
    from shared.storage.run_folder import RunFolder

    names = [p.name for p in out.iterdir() if p.is_dir()] if not isinstance(runs, list) else runs
    return [n for n in names if any(RunFolder(f).holds_run() for f in (out / n).glob("seed-*"))]


def _archive(out: Path, dest: Path) -> None:
    from shared.eval.archive import archive

    try:
        done = archive(out, dest)
    except (ValueError, OSError) as err:  # the runs go on: the archive can be made later
        log.error("archive %s: %s (later: srrl archive %s --out %s)", dest, err, out, dest)
        return
    log.info("archived %d finished seeds in %s", len(done.written) + len(done.kept), dest)


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


def _changed_runs(path: Path, plan) -> list[str]:
    """What the plan in DIR (if any) sets differently: `steps`, or a run of the same name with
    other arguments. More seeds or more runs are fine (they are new runs), and so is another
    `cost` (it orders the runs, it is not an argument of theirs)."""
    import yaml

    if not path.is_file():
        return []
    old = yaml.safe_load(path.read_text()) or {}
    new = yaml.safe_load(_plan_yaml(plan)) or {}
    changed = ["steps"] if old.get("steps") != new.get("steps") else []
    old_runs, new_runs = (
        {n: _without_cost(r) for n, r in (d.get("runs") or {}).items()} for d in (old, new)
    )
    changed += [n for n in new_runs if n in old_runs and old_runs[n] != new_runs[n]]
    return changed


def _without_cost(run):
    return {k: v for k, v in run.items() if k != "cost"} if isinstance(run, dict) else run


def _plan_yaml(plan) -> str:
    import yaml

    return yaml.safe_dump(plan.model_dump(mode="json", exclude_defaults=True), sort_keys=False)


def add_experiment(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "experiment", help="train a plan's configurations × seeds (resumable, in parallel)"
    )
    p.add_argument("plan", help="PLAN.yaml, or a shipped plan: table1, tables23, *-small, *-cpu")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="DIR/<name>/seed-<s>/")
    p.add_argument("--executor", choices=EXECUTORS, default="processes", help="(processes)")
    p.add_argument(
        "--workers",
        type=non_negative_int,
        default=None,
        help="runs at once (processes; 0 or left out: one per core)",
    )
    p.add_argument("--only", action="append", default=[], metavar="NAME", help="only these runs")
    p.add_argument("--dry-run", action="store_true", help="list the runs and their commands")
    p.add_argument(
        "--archive",
        type=Path,
        default=None,
        metavar="DEST",
        help="after each finished run: srrl archive DIR --out DEST",
    )
    p.add_argument("--progress-every", type=float, default=30.0, metavar="S", help="(30 s)")
    p.add_argument("--timeout-min", type=int, default=24 * 60, help="submitit: per job (1 day)")
    p.add_argument("--cpus-per-task", type=int, default=4, help="submitit: cores per job (4)")
    p.add_argument("--partition", default=None, help="slurm: the partition")
    p.set_defaults(func=cmd_experiment)


def cmd_report(args: argparse.Namespace) -> int:
    from shared.eval.report import write_report

    return written(lambda: write_report(args.dir, args.out, reps=args.reps, paper=args.paper))


def add_report(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("report", help="IQM and 95%% CIs, the paper's tables and figures")
    p.add_argument("dir", type=Path, metavar="DIR", help="an experiment folder")
    p.add_argument("--out", type=Path, default=None, help="(DIR/report)")
    p.add_argument("--reps", type=positive_int, default=2000, help="bootstrap resamples (2000)")
    p.add_argument(
        "--paper",
        choices=("table1", "tables23", "none"),
        default=None,
        help="the paper's numbers to put beside (default: the plan's)",
    )
    p.set_defaults(func=cmd_report)


def cmd_archive(args: argparse.Namespace) -> int:
    from shared.eval.archive import archive

    try:
        done = archive(args.dir, args.out)
    except (ValueError, OSError) as err:
        log.error("%s", err)
        return 2
    log.info(
        "%s: %d seeds written, %d unchanged, %d unfinished left out%s",
        args.out,
        len(done.written),
        len(done.kept),
        len(done.unfinished),
        f" ({', '.join(done.unfinished)})" if done.unfinished else "",
    )
    return 0


def add_archive(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "archive", help="an experiment's finished seeds (config, done, eval lines) for git"
    )
    p.add_argument("dir", type=Path, metavar="DIR", help="an experiment folder")
    p.add_argument("--out", type=Path, required=True, metavar="DEST", help="the archive folder")
    p.set_defaults(func=cmd_archive)
