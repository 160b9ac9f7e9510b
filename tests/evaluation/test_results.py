"""EvalResult: summary (stage names, counts, intervals), eval_info.json and the table."""

import json

import pytest

from aloha_gpa.envs import SUITES, EnvConfig, Stage
from aloha_gpa.evaluation import INFO_FILE, EpisodeRecord, EvalConfig, EvalResult, wilson_interval

STAGES = SUITES["aloha"].stages


def result(task, max_stages, strict):
    config = EvalConfig(EnvConfig(task, cameras=()), episodes=len(max_stages), seed=7, show_progress=False)
    records = [
        EpisodeRecord(
            index=i,
            seed=7 + i,
            max_stage=stage,
            success=stage == 4,
            strict_success=s,
            return_=float(100 * stage),
            steps=400,
            seconds=0.5,
        )
        for i, (stage, s) in enumerate(zip(max_stages, strict, strict=True))
    ]
    return EvalResult(config, records)


def test_stage_names_follow_the_task_definitions():
    assert [s.name for s in STAGES["transfer_cube"]] == ["touch", "lift", "left_touch", "transfer"]
    assert [s.name for s in STAGES["insertion"]] == ["grasp", "lift", "contact", "insert"]
    assert [s.number for stages in STAGES.values() for s in stages] == [1, 2, 3, 4] * 2
    assert all(isinstance(s, Stage) for stages in STAGES.values() for s in stages)
    assert {task: SUITES["aloha"].max_stage(task) for task in STAGES} == {"transfer_cube": 4, "insertion": 4}


def test_summary_counts_every_stage_reached_with_wilson_intervals():
    summary = result("transfer_cube", [0, 1, 2, 4, 4], [False, False, False, True, False]).summary()
    assert summary["episodes"] == 5 and summary["task"] == "transfer_cube"
    assert list(summary["stages"]) == ["touch", "lift", "left_touch", "transfer"]
    counts = {name: stage["successes"] for name, stage in summary["stages"].items()}
    assert counts == {"touch": 4, "lift": 3, "left_touch": 2, "transfer": 2}
    lift = summary["stages"]["lift"]
    assert lift["stage"] == 2 and lift["rate"] == pytest.approx(0.6)
    assert lift["ci95"] == pytest.approx(list(wilson_interval(3, 5)))
    transfer = summary["stages"]["transfer"]
    assert summary["success"] == {k: transfer[k] for k in ("successes", "episodes", "rate", "ci95")}
    assert (summary["success"]["successes"], summary["success"]["rate"]) == (2, 0.4)
    assert summary["strict_success"]["successes"] == 1
    assert summary["strict_success"]["ci95"] == pytest.approx(list(wilson_interval(1, 5)))
    assert summary["mean_return"] == pytest.approx(220.0)


def test_write_puts_config_summary_and_episodes_in_eval_info_json(tmp_path):
    evaluation = result("insertion", [4, 3], [True, False])
    path = evaluation.write(tmp_path / "out")
    assert path == tmp_path / "out" / INFO_FILE and sorted(p.name for p in path.parent.iterdir()) == [
        INFO_FILE
    ]
    info = json.loads(path.read_text())
    assert info["summary"] == json.loads(json.dumps(evaluation.summary()))
    assert info["config"]["env"]["task"] == "insertion" and info["config"]["env"]["cameras"] == []
    assert info["config"] == evaluation.config.to_dict()
    assert [e["seed"] for e in info["episodes"]] == [7, 8]
    second = info["episodes"][1]
    assert second["max_stage"] == 3 and second["return"] == 300.0 and not second["success"]
    assert second["reached"] == {"1": True, "2": True, "3": True, "4": False}
    assert list(info["summary"]["stages"]) == ["grasp", "lift", "contact", "insert"]


def test_format_table_lists_each_stage_with_counts_and_intervals():
    table = result("insertion", [1, 2, 4, 4], [True, True, False, False]).format_table()
    lines = table.splitlines()
    assert lines[0] == "insertion, 50 Hz, physics act2023: 4 episodes (seeds 7..10)"
    low, high = wilson_interval(2, 4)
    assert lines[2].split() == ["1", "grasp", "4/4", "100.0%", "[", "51.0%,", "100.0%]"]
    assert lines[5].split()[:4] == ["4", "insert", "2/4", "50.0%"]
    assert lines[5].endswith(f"[{low:6.1%}, {high:6.1%}]")
    assert lines[6].split()[:4] == ["strict", "success", "2/4", "50.0%"]
    assert lines[7].startswith("mean return 275.0")


def test_a_wilson_interval_holds_its_rate_at_none_and_all():
    """Rounding once left n/n a high bound just short of 1, which a plot's error bar refused."""
    for n in range(1, 401):
        for successes in (0, 1, n - 1, n):
            low, high = wilson_interval(successes, n)
            assert low <= successes / n <= high
        assert wilson_interval(0, n)[0] == 0.0 and wilson_interval(n, n)[1] == 1.0
