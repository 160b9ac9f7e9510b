"""``benchmarks/keyframe_overfit.py``: runs and rows named by their probe, fp32, no retraining."""

import argparse
import json
from pathlib import Path

from benchmarks import keyframe_overfit


def test_a_probe_names_its_run_by_what_it_changes():
    args = argparse.Namespace(policy="rvt2", steps=3000, view_resolution=None, lr=None)
    assert keyframe_overfit.run_name(args) == "rvt2_3000"
    args.view_resolution, args.lr = 96, 1e-3
    assert keyframe_overfit.run_name(args) == "rvt2_3000_96px_lr0.001"


def test_rows_name_the_commit_they_measured() -> None:
    import subprocess

    from benchmarks import common

    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
    assert common.code_commit() == (head.stdout.strip() or None)


def test_a_rerun_of_a_probe_replaces_its_row(tmp_path: Path) -> None:
    path = tmp_path / "keyframe_overfit.json"
    probe = {"task": "meat_off_grill", "policy": "rvt2", "steps": 3000, "training_demos": 10}
    probe |= {"view_resolution": 64, "lr": 3e-4}
    keyframe_overfit.store_row(path, {**probe, "held_out": 10})
    keyframe_overfit.store_row(path, {**probe, "lr": 1e-3, "held_out": 11})
    keyframe_overfit.store_row(path, {**probe, "held_out": 13})
    rows = json.loads(path.read_text())["rows"]
    assert sorted((row["lr"], row["held_out"]) for row in rows) == [(3e-4, 13), (1e-3, 11)]


def test_a_finished_run_is_not_trained_again(tmp_path: Path, monkeypatch) -> None:
    args = argparse.Namespace(policy="rvt2", steps=3000, view_resolution=None, lr=None, task="meat_off_grill")
    last = tmp_path / "runs" / "rvt2_3000" / "checkpoints" / "last"
    last.mkdir(parents=True)
    (last / "trainer.json").write_text(json.dumps({"step": 3000}))

    def no_command(*_) -> None:
        raise AssertionError("a finished run was trained again")

    monkeypatch.setattr(keyframe_overfit, "run_command", no_command)
    assert keyframe_overfit.train(tmp_path, args) == last.parents[1]


def test_a_new_run_trains_in_fp32(tmp_path: Path, monkeypatch) -> None:
    args = argparse.Namespace(policy="rvt2", steps=10, view_resolution=None, lr=None, task="meat_off_grill")
    args.preset, ran = "smoke", []
    monkeypatch.setattr(keyframe_overfit, "run_command", lambda argv, threads, log: ran.append(argv))
    monkeypatch.setattr(keyframe_overfit, "require_trained", lambda run, steps: None)
    keyframe_overfit.train(tmp_path, args)
    assert ran[0][:3] == ["train", "--policy", "rvt2"] and ran[0][-1] == "--no-bf16"
