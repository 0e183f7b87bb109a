"""Experiment plans (issue 10): the shipped ones load, name the paper's configurations, and each
of their command lines resolves to a valid `srrl train` configuration (nothing is trained)."""

from __future__ import annotations

import pytest

from shared import cli
from shared.cli.train import request_of
from shared.config import resolve_srrl, resolve_train
from shared.eval.plan import jobs, load_plan, shipped_plans


def test_the_papers_plans_and_their_small_variants_ship():
    assert {"table1", "table1-small", "tables23", "tables23-small"} <= set(shipped_plans())
    t1, t23 = load_plan("table1"), load_plan("tables23")
    assert (t1.steps, t1.seeds, t1.paper) == (1_000_000, list(range(10)), "table1")
    assert (t23.steps, t23.seeds, t23.paper) == (1_500_000, list(range(10)), "tables23")
    assert list(t1.runs) == ["sac", "redq", "wcsac", "dsac", "dredq"]
    assert list(t23.runs) == ["sac-external", "lnt-sparse", "lnt-dense", "sac-ebsac", "dredq-ebsac"]
    assert {t23.runs[n].set["reset_reward"] for n in ("lnt-sparse", "lnt-dense")} == {
        "sparse",
        "dense",
    }


@pytest.mark.parametrize("name", ["table1", "table1-small"])
def test_standalone_wcsac_costs_collisions_only_and_srrl_keeps_the_buffer(name):
    # Public cfg/wcsac.yaml: cost_buffer_radius 0.0; cfg/srrl.yaml: 0.3 (the env's default).
    assert load_plan(name).runs["wcsac"].env_set == {"cost_margin": 0.0}
    for plan in ("tables23", "tables23-small"):
        assert all("cost_margin" not in r.env_set for r in load_plan(plan).runs.values())


SHIPPED = ["table1", "table1-small", "table1-cpu", "tables23", "tables23-small", "tables23-cpu"]


@pytest.mark.parametrize("name", SHIPPED)
def test_every_command_of_a_shipped_plan_resolves(name, tmp_path):
    plan = load_plan(name)
    assert load_plan(name).model_dump() == plan.model_dump()
    for job in jobs(plan, tmp_path)[: len(plan.runs)]:  # seed 0 of each configuration
        args = cli.build_parser().parse_args(list(job.argv))
        if args.framework == "standalone":
            resolved = resolve_train(request_of(args))
            assert resolved.agent.agent == plan.runs[job.name].agent
        else:
            resolved = resolve_srrl(request_of(args))
            assert resolved.run.framework == plan.runs[job.name].framework
        run, folder, resume = resolved.run, resolved.folder, resolved.resume
        assert (run.steps, run.seed, folder, resume) == (plan.steps, job.seed, job.folder, False)
        assert job.folder == tmp_path / job.name / f"seed-{job.seed}"


@pytest.mark.parametrize("name", ["tables23", "tables23-small", "tables23-cpu"])
def test_the_tables23_plans_run_spec_3s_phases(name, tmp_path):
    """Tables 2-3 are about hard resets of agents that can park: 300-step forward and reset
    phases (SPEC §3) whatever the profile (`small` alone shortens them to 100/50 steps)."""
    plan = load_plan(name)
    for job in jobs(plan, tmp_path)[: len(plan.runs)]:  # seed 0 of each configuration
        resolved = resolve_srrl(request_of(cli.build_parser().parse_args(list(job.argv))))
        run = resolved.run
        assert (run.forward_step_limit, run.reset_step_limit) == (300, 300), job.name
        if name == "tables23-cpu":  # and SPEC §2/§3's warm-up, batch and abort threshold
            assert run.abort_min_reset_steps == 5000
            for agent in (a for a in (resolved.agent, resolved.reset) if a is not None):
                assert (agent.warmup_steps, agent.batch_size) == (5000, 128), job.name


def test_bad_plans_are_refused_with_the_field_named(tmp_path):
    path = tmp_path / "plan.yaml"
    path.write_text("seeds: [0, 0]\nsteps: 10\nruns: {a: {agent: sac}}\n")
    with pytest.raises(ValueError, match="distinct"):
        load_plan(path)
    path.write_text("seeds: [0]\nsteps: 10\nruns: {a: {framework: srrl, agent: sac}}\n")
    with pytest.raises(ValueError, match="forward"):
        load_plan(path)
    with pytest.raises(ValueError, match="shipped plans"):
        load_plan(tmp_path / "missing.yaml")
    with pytest.raises(ValueError, match="unknown run"):
        jobs(load_plan("table1"), tmp_path, only=["nope"])


def test_a_folder_started_with_another_plan_is_refused(tmp_path, caplog):
    out = tmp_path / "exp"
    (out / "a" / "seed-0").mkdir(parents=True)
    (out / "a" / "seed-0" / "metrics.jsonl").write_text("")  # a started: its settings stay
    (out / "plan.yaml").write_text("seeds: [0]\nsteps: 10\nruns: {a: {agent: sac}}\n")
    edited = tmp_path / "edited.yaml"
    edited.write_text("seeds: [0, 1]\nsteps: 10\nruns: {a: {agent: redq}, b: {agent: sac}}\n")
    argv = ["experiment", str(edited), "--out", str(out), "--workers", "1"]
    assert cli.main(argv) == 2
    assert "another plan (a differ)" in caplog.text
    longer = tmp_path / "longer.yaml"
    longer.write_text("seeds: [0]\nsteps: 20\nruns: {a: {agent: sac}}\n")
    assert cli.main(["experiment", str(longer), "--out", str(out)]) == 2
    assert "(steps differ)" in caplog.text
    more = tmp_path / "more.yaml"  # more seeds and runs, same settings: not refused
    more.write_text("seeds: [0, 1]\nsteps: 10\nruns: {a: {agent: sac}, b: {agent: sac}}\n")
    assert cli.main(["experiment", str(more), "--out", str(out), "--dry-run"]) == 0


def test_within_a_seed_the_costliest_runs_start_first(tmp_path):
    path = tmp_path / "plan.yaml"
    path.write_text(
        "seeds: [0, 1]\nsteps: 10\nruns: {a: {agent: sac}, b: {agent: dredq, cost: 3},"
        " c: {agent: dsac, cost: 1.5}, d: {agent: sac}}\n"
    )
    plan = load_plan(path)
    order = [(j.name, j.seed) for j in jobs(plan, tmp_path / "out")]
    assert order == [(n, s) for s in (0, 1) for n in ("b", "c", "a", "d")]  # ties: plan order
    assert list(plan.runs) == ["a", "b", "c", "d"]  # the tables keep the plan's order
    assert all("cost=" not in arg for j in jobs(plan, tmp_path) for arg in j.argv)
    for shipped in ("table1-cpu", "tables23-cpu"):  # each seed starts with its costliest run
        shipped_plan = load_plan(shipped)
        costs = {n: r.cost for n, r in shipped_plan.runs.items()}
        first = jobs(shipped_plan, tmp_path / shipped)[0].name
        assert costs[first] == max(costs.values()) > 1, costs
    for bad in ("0", "-1", "true", "'2'", ".inf", ".nan"):  # a positive, finite number
        path.write_text(f"seeds: [0]\nsteps: 10\nruns: {{a: {{agent: sac, cost: {bad}}}}}\n")
        with pytest.raises(ValueError, match="cost"):
            load_plan(path)


def test_another_cost_is_not_another_plan(tmp_path):
    out = tmp_path / "exp"
    out.mkdir()
    (out / "plan.yaml").write_text("seeds: [0]\nsteps: 10\nruns: {a: {agent: sac}}\n")
    costed = tmp_path / "costed.yaml"
    costed.write_text("seeds: [0]\nsteps: 10\nruns: {a: {agent: sac, cost: 2}}\n")
    assert cli.main(["experiment", str(costed), "--out", str(out), "--dry-run"]) == 0


def test_a_dry_run_says_which_runs_are_done(tmp_path, capsys):
    path, out = tmp_path / "plan.yaml", tmp_path / "out"
    path.write_text("seeds: [0, 1]\nsteps: 10\nruns: {a: {agent: sac}}\n")
    (out / "a" / "seed-1").mkdir(parents=True)
    (out / "a" / "seed-1" / "done.json").write_text("{}")
    assert cli.main(["experiment", str(path), "--out", str(out), "--dry-run"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "2 runs × 10 steps (1 done)"
    assert lines[1].startswith("a seed 0: srrl train") and lines[2].startswith("a seed 1 (done): ")
