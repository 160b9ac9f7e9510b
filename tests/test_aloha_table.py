"""``benchmarks/aloha_table.py`` skips what is done and resumes what is not (two tiny policies)."""

import argparse
import json
from collections import Counter
from pathlib import Path

import pytest
from benchmarks import aloha_table

PLAN = aloha_table.Plan(
    "test",
    tuple(aloha_table.Cell("transfer_cube", 50, p, preset="smoke", steps=20) for p in ("act", "gpa_ram")),
    demos=2,
    record_size=(60, 80),
    eval_episodes=1,
)


def commands(root: Path) -> list[str]:
    """Every ``aloha-gpa`` command the table has run under ``root`` (log by log)."""
    return [
        line
        for log in sorted((root / "logs").glob("*.log"))
        for line in log.read_text().splitlines()
        if line.startswith("$ aloha-gpa")
    ]


@pytest.mark.slow
def test_the_table_resumes_and_skips_what_is_done(tmp_path):
    root, results = tmp_path / "root", tmp_path / "results"
    argv = ["--root", str(root), "--results", str(results)]
    # an interrupted matrix: act trained to step 10 of 20, nothing evaluated
    aloha_table.main([*argv, "--policies", "act", "--steps", "10", "--stage", "train"], plan=PLAN)
    assert aloha_table.trained_step(root / "runs" / "transfer_cube_50hz" / "act_smoke_seed0") == 10

    payload = aloha_table.main(argv, plan=PLAN)
    ran = commands(root)
    assert sum("train --resume" in c for c in ran) == 1  # act resumed, not restarted
    assert sum(c.startswith("$ aloha-gpa train --policy") for c in ran) == 2  # act (10 steps), gpa_ram
    assert sum(c.startswith("$ aloha-gpa pretrain-grasp") for c in ran) == 1
    assert sum(c.startswith("$ aloha-gpa generate") for c in ran) == 1
    assert len(payload["rows"]) == 4  # 2 policies x (best, last) x queue
    for row in payload["rows"]:
        assert row["steps"] <= 20 and row["episodes"] == 1 and row["tokens_per_camera"] == 2
        assert set(row["stages"]) == {"touch", "lift", "left_touch", "transfer"}
        assert sum(row["stages"].values()) >= 0 and len(row["ci95"]) == 4
    assert {(r["policy"], r["checkpoint"]) for r in payload["rows"]} == {
        (p, c) for p in ("act", "gpa_ram") for c in ("best", "last")
    }
    saved = json.loads((results / "aloha_table_test.json").read_text())
    assert saved["rows"] == payload["rows"] and (results / "aloha_table_test.png").is_file()

    # everything done: a rerun runs no command and gives the same table
    assert aloha_table.main(argv, plan=PLAN)["rows"] == payload["rows"]
    assert commands(root) == ran

    # one evaluation lost: only it is redone
    lost = root / "evals" / "transfer_cube_50hz" / "gpa_ram_smoke_seed0" / "last_queue_1ep.json"
    lost.unlink()
    aloha_table.main(argv, plan=PLAN)
    redone = list((Counter(commands(root)) - Counter(ran)).elements())
    assert (
        len(redone) == 1 and redone[0].startswith("$ aloha-gpa eval") and "gpa_ram_smoke_seed0" in redone[0]
    )
    assert lost.is_file()


def test_the_paper_plan_is_the_issue_matrix_in_its_order():
    cells = aloha_table.paper_plan().cells
    key = {(c.task, c.control_hz, c.policy, c.seed, c.image_size, c.inference) for c in cells}
    assert len(key) == len(cells)  # no cell twice
    ensemble = [c for c in cells if c.inference != ("queue",)]
    assert [(c.task, c.control_hz, c.policy, c.inference) for c in ensemble] == [
        ("insertion", 50, p, ("ensemble",)) for p in ("act", "gpa_ram")
    ]  # cells of their own, the same runs as the first two cells
    aloha = aloha_table.Layout(Path("root"))
    assert [aloha.run(c) for c in ensemble] == [aloha.run(c) for c in cells[:2]]
    cells = [c for c in cells if c not in ensemble]
    for task in ("transfer_cube", "insertion"):
        for hz in (50, 100):
            policies = {c.policy for c in cells if (c.task, c.control_hz, c.image_size) == (task, hz, None)}
            assert policies == {"act", "ram", "gpa_act", "gpa_ram"}
    order = [(c.task, c.control_hz, c.policy, c.seed) for c in cells[:10]]
    assert order == [
        ("insertion", 50, "act", 0),
        ("insertion", 50, "gpa_ram", 0),
        ("insertion", 100, "act", 0),
        ("insertion", 100, "gpa_ram", 0),
        ("transfer_cube", 100, "act", 0),
        ("transfer_cube", 100, "gpa_ram", 0),
        ("transfer_cube", 50, "act", 0),
        ("transfer_cube", 50, "gpa_ram", 0),
        ("insertion", 50, "ram", 0),
        ("insertion", 50, "gpa_act", 0),
    ]
    seeds = {
        (c.policy, c.seed) for c in cells if (c.task, c.control_hz, c.image_size) == ("insertion", 50, None)
    }
    assert {s for p, s in seeds if p in ("act", "gpa_ram")} == {0, 1, 2}
    for cell in cells:
        assert cell.steps is None and cell.preset == "cpu" and cell.budget == "short"
        budget = aloha_table.budget_steps(cell)
        assert cell.curve_steps == (budget // 3, 2 * budget // 3)  # a third and two thirds
    wide = cells[-2:]
    assert {c.policy for c in wide} == {"act", "gpa_ram"} and {c.image_size for c in wide} == {(240, 320)}
    plan = aloha_table.paper_plan()
    assert plan.eval_episodes == 100 and plan.curve_episodes == 50 and plan.ensemble_episodes == 50
    jobs = aloha_table.eval_jobs(plan, ensemble)
    assert [(j.checkpoint, j.inference, j.episodes) for j in jobs] == [("last", "ensemble", 50)] * 2
    assert len(aloha_table.eval_jobs(plan, cells[:1])) == 4  # last, best, two curve checkpoints
    # demos at the policy's input size: the 120x160 cells share a folder, the 240x320 pair has its own
    layout = aloha_table.Layout(Path("root"))
    assert aloha_table.data(plan, layout, cells[0]).name == "insertion_50hz_120x160"
    assert aloha_table.data(plan, layout, wide[0]).name == "insertion_50hz_240x320"


def test_next_takes_the_first_cell_not_finished(tmp_path):
    """``--next``: a cell whose evaluations are all committed is skipped, in plan order."""
    layout, results = aloha_table.Layout(tmp_path / "root"), tmp_path / "aloha_table_test.json"
    assert aloha_table.next_cell(PLAN, layout, list(PLAN.cells), results) == [PLAN.cells[0]]
    rows = [earlier_row("act", "best"), earlier_row("act", "last")]
    results.write_text(json.dumps({"plan": "test", "eval_seed": aloha_table.EVAL_SEED, "rows": rows}))
    assert aloha_table.next_cell(PLAN, layout, list(PLAN.cells), results) == [PLAN.cells[1]]
    rows += [earlier_row("gpa_ram", "best"), earlier_row("gpa_ram", "last")]
    results.write_text(json.dumps({"plan": "test", "eval_seed": aloha_table.EVAL_SEED, "rows": rows}))
    assert aloha_table.next_cell(PLAN, layout, list(PLAN.cells), results) == []


def test_best_at_the_last_step_reuses_the_last_evaluation(tmp_path, monkeypatch):
    """Where the lowest validation loss is the last step's, ``best`` holds ``last``'s weights."""
    layout, cell = aloha_table.Layout(tmp_path), PLAN.cells[0]
    checkpoints = layout.run(cell) / "checkpoints"
    for name, step in (("best", 20), ("last", 20), ("step_0000010", 10)):
        (checkpoints / name).mkdir(parents=True)
        (checkpoints / name / "config.json").write_text(json.dumps({"step": step}))
    last = layout.evaluation(cell, "last", "queue", 1)
    last.parent.mkdir(parents=True)
    last.write_text(json.dumps({"summary": {"episodes": 1}, "minutes": 3.0}))
    ran = []
    monkeypatch.setattr(aloha_table, "run_command", lambda argv, threads, log: ran.append(argv))
    aloha_table.evaluate_job(PLAN, layout, aloha_table.EvalJob(cell, "best", "queue", 1), threads=1)
    best = json.loads(layout.evaluation(cell, "best", "queue", 1).read_text())
    assert ran == [] and best == {"summary": {"episodes": 1}, "minutes": 0.0, "same_as": "last"}
    (checkpoints / "best" / "config.json").write_text(json.dumps({"step": 10}))  # an earlier best
    layout.evaluation(cell, "best", "queue", 1).unlink()
    with pytest.raises(FileNotFoundError):  # the fake command writes nothing
        aloha_table.evaluate_job(PLAN, layout, aloha_table.EvalJob(cell, "best", "queue", 1), threads=1)
    assert ran[0][:3] == ["eval", "--checkpoint", str(checkpoints / "best")]
    assert ran[0][ran[0].index("--envs") + 1] == "1"


def fake_run(run: Path, step: int, budget: int) -> None:
    """A run folder as the trainer leaves it: its budget in config.json, ``last`` at ``step``."""
    (run / "checkpoints" / "last").mkdir(parents=True)
    (run / "config.json").write_text(json.dumps({"train": {"steps": budget}}))
    (run / "checkpoints" / "last" / "trainer.json").write_text(json.dumps({"step": step}))


def test_a_run_stopped_early_is_not_taken_for_finished(tmp_path, monkeypatch):
    """A SIGTERM-stopped train exits 0 with ``last`` short of the budget: the table stops there
    (its evaluations would otherwise be cached as the finished run's)."""
    layout, cell = aloha_table.Layout(tmp_path), PLAN.cells[0]
    stopped_at = []

    def train_stopped_by_sigterm(argv, threads, log):
        fake_run(layout.run(cell), 5, 20)
        stopped_at.append(argv[0])

    monkeypatch.setattr(aloha_table, "run_command", train_stopped_by_sigterm)
    with pytest.raises(RuntimeError, match=r"trained to step 5 of 20 \(stopped early\); rerun"):
        aloha_table.train_cell(PLAN, layout, cell, threads=1)
    assert stopped_at == ["train"]
    aloha_table.require_trained(layout.run(cell), 5)  # within its budget: fine
    with pytest.raises(RuntimeError, match=r"of 20 \(stopped early\)"):
        aloha_table.require_trained(layout.run(cell))  # the budget from config.json


def test_the_driver_reports_a_stopped_run_on_one_line(tmp_path):
    """Run as a script, the same stop ends the process with one ``error:`` line, no traceback."""
    run = tmp_path / "run"
    fake_run(run, 5, 20)
    with pytest.raises(SystemExit) as stop:
        aloha_table.run_main(lambda: aloha_table.require_trained(run))
    message = str(stop.value.code)
    assert message == f"error: {run}: trained to step 5 of 20 (stopped early); rerun the command to continue"


def earlier_row(policy: str, checkpoint: str, measured: str = "2026-12-01") -> dict:
    """A row of an earlier results file, as ``aloha_table.row`` writes it (the fields that matter)."""
    return {
        "policy": policy,
        "task": "transfer_cube",
        "control_hz": 50,
        "train_seed": 0,
        "preset": "smoke",
        "checkpoint": checkpoint,
        "inference": "queue",
        "episodes": 1,
        "image_size": [60, 80],
        "measured": measured,
    }


def test_rows_of_an_earlier_results_file_are_kept_in_plan_order(tmp_path):
    """A new machine starts with no run folders: the committed table keeps what it measured."""
    results = tmp_path / "aloha_table_test.json"
    rows = [earlier_row("gpa_ram", "last"), earlier_row("act", "best"), earlier_row("elsewhere", "best")]
    results.write_text(json.dumps({"plan": "test", "eval_seed": aloha_table.EVAL_SEED, "rows": rows}))
    payload = aloha_table.table(PLAN, aloha_table.Layout(tmp_path / "empty"), list(PLAN.cells), results)
    assert [(r["policy"], r["checkpoint"]) for r in payload["rows"]] == [
        ("act", "best"),
        ("gpa_ram", "last"),
        ("elsewhere", "best"),  # not in the plan: kept, after the plan's rows
    ]
    assert payload["learning_curves"] == []

    other_seeds = {"plan": "test", "eval_seed": aloha_table.EVAL_SEED + 1, "rows": rows}
    results.write_text(json.dumps(other_seeds))
    assert aloha_table.table(PLAN, aloha_table.Layout(tmp_path), list(PLAN.cells), results)["rows"] == []
    results.write_text("{not json")
    with pytest.raises(ValueError, match=r"aloha_table_test.json: not valid JSON"):
        aloha_table.table(PLAN, aloha_table.Layout(tmp_path), list(PLAN.cells), results)


def test_the_papers_orderings_are_judged_per_setting_where_both_policies_have_a_row():
    def measured(policy, checkpoint, success, episodes=100):
        return {**earlier_row(policy, checkpoint), "success": success, "episodes": episodes}

    rows = [
        measured("act", "last", 40),
        measured("gpa_ram", "last", 62),
        measured("ram", "last", 50),
        measured("gpa_ram", "best", 70),  # no act or ram row at "best": nothing to judge
        measured("act", "last", 10, episodes=50),  # another episode count: another setting
    ]
    judged = {(o["checkpoint"], o["claim"]): o for o in aloha_table.orderings(rows)}
    assert set(judged) == {("last", "gpa_ram > act"), ("last", "gpa_ram > ram"), ("last", "ram > act")}
    assert judged["last", "gpa_ram > act"]["verdict"] == "supported"
    assert judged["last", "gpa_ram > ram"]["verdict"] == "not separated"
    assert (judged["last", "ram > act"]["a"]["successes"], judged["last", "ram > act"]["b"]["successes"]) == (
        50,
        40,
    )
    assert judged["last", "ram > act"]["task"] == "transfer_cube"


def test_a_row_rebuilt_from_a_run_replaces_the_earlier_one():
    earlier = [earlier_row("act", "best"), earlier_row("act", "last")]
    rebuilt = [earlier_row("act", "last", measured="2026-12-18")]
    merged = aloha_table.merge_rows(earlier, rebuilt, aloha_table.row_key)
    assert [(r["checkpoint"], r["measured"]) for r in merged] == [
        ("last", "2026-12-18"),
        ("best", "2026-12-01"),
    ]


def test_progress_counts_steps_and_evaluations_done_here_or_committed(tmp_path):
    """``--status``: a half-trained cell, one evaluation on disk and one as a committed row."""
    layout, results = aloha_table.Layout(tmp_path / "root"), tmp_path / "aloha_table_test.json"
    act = PLAN.cells[0]
    fake_run(layout.run(act), 5, 20)
    evaluation = layout.evaluation(act, "best", "queue", 1)
    evaluation.parent.mkdir(parents=True)
    evaluation.write_text("{}")
    committed = {"plan": "test", "eval_seed": aloha_table.EVAL_SEED, "rows": [earlier_row("gpa_ram", "last")]}
    results.write_text(json.dumps(committed))
    states = aloha_table.progress(PLAN, layout, list(PLAN.cells), results)
    trained = [(s["trained_step"], s["budget_steps"], s["evaluations"]) for s in states]
    assert trained == [(5, 20, 1), (0, 20, 1)]  # act: best on disk; gpa_ram: last committed
    assert [s["evaluations_planned"] for s in states] == [2, 2]


def test_a_budget_sets_the_steps_and_learning_rates(tmp_path, monkeypatch):
    plan, layout = aloha_table.paper_plan(), aloha_table.Layout(tmp_path)
    cell, ran = plan.cells[0], []

    def train(argv, threads, log):
        ran.append(argv)
        fake_run(layout.run(cell), 7500, 7500)

    monkeypatch.setattr(aloha_table, "run_command", train)
    aloha_table.train_cell(plan, layout, cell, threads=1)
    argv = ran[0]
    assert [argv[argv.index(flag) + 1] for flag in ("--steps", "--lr", "--lr-backbone")] == [
        "7500",
        "0.0002",
        "0.0002",
    ]
    assert Path(argv[argv.index("--data") + 1]).name == "insertion_50hz_120x160"
    assert "--no-bf16" in argv  # the table trains in fp32 wherever bf16 is native
    pretrained = []
    monkeypatch.setattr(aloha_table, "run_command", lambda argv, threads, log: pretrained.append(argv))
    gpa = next(c for c in plan.cells if c.policy == "gpa_ram")
    aloha_table.pretrain(plan, layout, [gpa], threads=1)
    assert pretrained[0][0] == "pretrain-grasp" and pretrained[0][-1] == "--no-bf16"  # its detector too
    # another preset runs at its own full budget: no budget, no curve checkpoints of the cpu one
    args = argparse.Namespace(
        tasks=None, rates=None, policies=None, seeds=None, image_size=None, preset="paper", steps=None
    )
    cells = aloha_table.select(plan, args)
    assert all(c.preset == "paper" and c.budget is None and c.curve_steps == () for c in cells)
