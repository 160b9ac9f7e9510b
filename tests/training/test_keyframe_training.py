"""Keyframe policies through the shared trainer and CLI: run folders, round trip, exact resume, eval."""

import json

import numpy as np
import pytest
import torch
from torch.utils.data import default_collate

from aloha_gpa.cli import main
from aloha_gpa.training import TrainConfig, load_policy, load_run_config, make_keyframe_train_config, train
from aloha_gpa.training.families import KEYFRAME

torch.set_num_threads(1)


def smoke_config(data, out, policy="rvt2", **overrides):
    return make_keyframe_train_config(policy, [data], out, preset="smoke", **overrides)


@pytest.fixture(scope="module")
def trained_run(keyframe_tasks, tmp_path_factory):
    out = tmp_path_factory.mktemp("keyframe_run") / "run"
    summary = train(smoke_config(keyframe_tasks, out, policy="c2f_ram"), show_progress=False)
    return out, summary


def test_run_folder_and_checkpoint_round_trip(trained_run):
    run, summary = trained_run
    assert summary.step == 4
    assert {p.name for p in (run / "checkpoints").iterdir()} >= {"best", "last", "step_0000004"}
    assert (run / "loss_curve.png").is_file()
    records = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert {"coarse_heatmap", "fine_heatmap", "rotation", "gripper", "collision"} <= set(records[0])
    policy, info = load_policy(run / "checkpoints" / "last")
    assert info["family"] == "keyframe" and info["policy"] == "c2f_ram"
    assert info["tasks"] == ("meat_off_grill", "push_buttons") and info["cameras"] == ("front", "wrist")
    config = load_run_config(run)
    assert config.input_size is None and "input_size" not in info  # it reads point clouds, not frames
    earlier = {**config.to_dict(), "image_size": [128, 128]}  # runs saved before input_size was named
    del earlier["input_size"]
    assert TrainConfig.from_dict(earlier) == config
    dataset = KEYFRAME.datasets(config, KEYFRAME.read_recording(config)).val
    batch = default_collate([dataset[0], dataset[1]])
    trained = summary.policy.eval().predict(batch)
    loaded = policy.predict(batch)
    assert np.array_equal(trained.actions(), loaded.actions())
    assert torch.equal(trained.fine_heatmaps, loaded.fine_heatmaps)


def test_resume_continues_exactly(keyframe_tasks, tmp_path):
    straight = train(smoke_config(keyframe_tasks, tmp_path / "straight"), show_progress=False)
    train(smoke_config(keyframe_tasks, tmp_path / "split", steps=2), show_progress=False)
    config = load_run_config(tmp_path / "split")
    config.steps = 4
    resumed = train(config, resume=True, show_progress=False)
    assert resumed.step == 4

    def losses(run):
        lines = (run / "metrics.jsonl").read_text().splitlines()
        return [(r["step"], r.get("loss"), r.get("val_loss")) for r in map(json.loads, lines)]

    assert losses(tmp_path / "split") == losses(tmp_path / "straight")
    assert resumed.train_loss == straight.train_loss


def test_cli_train_and_eval_a_smoke_checkpoint(keyframe_tasks, tmp_path, capsys):
    run, out = tmp_path / "run", tmp_path / "eval"
    argv = ["train", "--policy", "rvt2", "--data", str(keyframe_tasks), "--tasks", "all"]
    assert main([*argv, "--preset", "smoke", "--out", str(run)]) == 0
    argv = ["eval", "--checkpoint", str(run), "--tasks", "push_buttons", "--episodes", "2", "--out", str(out)]
    assert main(argv) == 0, capsys.readouterr().err
    info = json.loads((out / "eval_info.json").read_text())
    assert list(info["summary"]["tasks"]) == ["push_buttons"]
    assert [(e["seed"], e["variation"]) for e in info["episodes"]] == [(1000, 0), (1001, 1)]
    assert all(1 <= e["keyframes"] <= 25 for e in info["episodes"])
    assert "average (mean of tasks)" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        (["--tasks", "nonsense"], "--tasks: unknown Panda task(s) ['nonsense']"),
        (["--tasks", "close_jar"], "--tasks: ['close_jar'] not trained on; the checkpoint knows"),
        (["--task", "insertion"], "--task: a keyframe policy is evaluated on --tasks"),
        (["--temporal-ensemble", "0.01"], "--temporal-ensemble: applies to chunk policies only; "),
        (["--compile"], "--compile: applies to chunk policies only; "),
        (["--hz", "100"], "--hz: applies to ALOHA tasks only; "),
        (["--envs", "2"], "--envs: applies to ALOHA tasks only; "),
    ],
)
def test_eval_errors_of_a_keyframe_checkpoint_are_one_line(trained_run, capsys, arguments, message):
    run, _ = trained_run
    assert main(["eval", "--checkpoint", str(run), *arguments]) == 1
    err = capsys.readouterr().err
    assert err.startswith(f"aloha-gpa: error: {message}") and err.count("\n") == 1


def test_eval_of_an_aloha_checkpoint_rejects_tasks(data_folder, tmp_path, capsys):
    run = tmp_path / "act"
    assert main(["train", "--policy", "act", "--data", str(data_folder), "--preset", "smoke",
                 "--steps", "2", "--out", str(run)]) == 0  # fmt: skip
    capsys.readouterr()
    assert main(["eval", "--checkpoint", str(run), "--tasks", "open_drawer"]) == 1
    err = capsys.readouterr().err
    message = f"aloha-gpa: error: --tasks: applies to keyframe policies only; {run} holds a chunk policy\n"
    assert err == message


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        (["--policy", "act", "--tasks", "open_drawer"], "--tasks: applies to keyframe policies only; act is"),
        (["--policy", "rvt2", "--tasks", "close_jar"], "tasks: no episodes of ['close_jar']"),
        (["--policy", "act", "--view-resolution", "96"], "--view-resolution: applies to keyframe policies"),
        (["--policy", "rvt2", "--cameras", "front"], "--cameras: applies to chunk policies only; rvt2 is"),
        (["--policy", "rvt2", "--input-size", "64x64"], "--input-size: applies to chunk policies only;"),
        (["--policy", "rvt2", "--chunk-size", "10"], "--chunk-size: applies to chunk policies only;"),
        (["--policy", "rvt2", "--lr-backbone", "1e-5"], "--lr-backbone: applies to chunk policies only;"),
        (["--policy", "rvt2", "--backbone-weights", "w.pt"], "--backbone-weights: applies to chunk policies"),
        (["--policy", "rvt2", "--view-resolution", "18"], "StageConfig.resolution: 18 is not divisible"),
    ],
)
def test_train_errors_are_one_line(keyframe_tasks, tmp_path, capsys, arguments, message):
    argv = [
        "train",
        *arguments,
        "--data",
        str(keyframe_tasks),
        "--preset",
        "smoke",
        "--out",
        str(tmp_path / "r"),
    ]
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert err.startswith(f"aloha-gpa: error: {message}") and err.count("\n") == 1


def test_eval_rerun_logs_views_heatmaps_labels_and_poses(trained_run, tmp_path, capsys):
    from rerun.chunk import RrdReader

    run, _ = trained_run
    path = tmp_path / "eval.rrd"
    argv = ["eval", "--checkpoint", str(run), "--tasks", "push_buttons", "--episodes", "1"]
    assert main([*argv, "--out", str(tmp_path / "eval"), "--rerun", str(path)]) == 0, capsys.readouterr().err
    schema = RrdReader(path).store().schema()
    assert "keyframe" in {column.name for column in schema.index_columns()}
    entities = set(schema.entity_paths())
    name = "/push_buttons_000"
    expected = {f"{name}/world/{part}" for part in ("cloud", "predicted", "zoom_centre", "demo")}
    for stage in ("coarse", "fine"):
        for view in ("top", "front", "right"):
            expected |= {f"{name}/{kind}/{stage}/{view}" for kind in ("views", "heatmaps", "labels")}
    assert expected <= entities, sorted(expected - entities)


def test_sigterm_stops_after_a_step_with_the_checkpoint_saved(keyframe_tasks, tmp_path):
    """A run told to stop (SIGTERM) finishes its step, saves checkpoints/last there and exits 0;
    a resume continues from that step (exactness of resume itself: test_resume_continues_exactly)."""
    import os
    import signal
    import subprocess
    import sys
    import time

    run = tmp_path / "run"
    argv = [sys.executable, "-m", "aloha_gpa.cli", "train", "--policy", "rvt2", "--data", str(keyframe_tasks),
            "--preset", "smoke", "--steps", "400", "--out", str(run)]  # fmt: skip
    process = subprocess.Popen(
        argv, env={**os.environ, "OMP_NUM_THREADS": "1"}, stdout=subprocess.PIPE, text=True
    )
    metrics = run / "metrics.jsonl"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not (
        metrics.is_file() and len(metrics.read_text().splitlines()) >= 4
    ):
        time.sleep(0.2)
    process.send_signal(signal.SIGTERM)
    out, _ = process.communicate(timeout=120)
    assert process.returncode == 0 and "stopped by SIGTERM at step" in out
    step = json.loads((run / "checkpoints" / "last" / "trainer.json").read_text())["step"]
    assert 3 <= step < 400
    config = load_run_config(run)
    config.steps = step + 2
    assert train(config, resume=True, show_progress=False).step == step + 2


def test_an_interrupted_evaluation_resumes_from_its_journal(trained_run, tmp_path):
    from aloha_gpa.evaluation.keyframe.rollout import evaluate_keyframes

    run, _ = trained_run
    policy, info = load_policy(run)
    journal = tmp_path / "episodes.jsonl"
    settings = {"tasks": ["push_buttons"], "episodes": 2, "show_progress": False, "journal": journal}
    straight = evaluate_keyframes(policy, info, **settings)
    header, first, _ = journal.read_text().splitlines()
    journal.write_text(f"{header}\n{first}\n{first[:10]}")  # killed while writing episode 2
    resumed = evaluate_keyframes(policy, info, **settings)
    assert resumed.records[0] == straight.records[0]  # taken from the journal, seconds and all

    def outcome(record):
        return record.task, record.index, record.seed, record.success, record.keyframes, record.failure

    assert [outcome(r) for r in resumed.records] == [outcome(r) for r in straight.records]
    assert len(journal.read_text().splitlines()) == 3
    journal.write_text(f"{header[:10]}\n{first}\n")  # no readable header: nothing to trust
    afresh = evaluate_keyframes(policy, info, **settings)
    assert afresh.records[0] != straight.records[0]  # rerun (its seconds differ), not reused
    assert [outcome(r) for r in afresh.records] == [outcome(r) for r in straight.records]
    with pytest.raises(ValueError, match="journal of another evaluation"):
        evaluate_keyframes(policy, info, **{**settings, "seed": 7})
