"""``benchmarks/keyframe_overfit.py``: the offline metric counts what it says."""

import argparse
import json
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import keyframe_overfit
from aloha_gpa.data.keyframe_dataset import input_steps, keyframe_files
from aloha_gpa.data.keyframe_episode import read_keyframe_episode
from aloha_gpa.models.discrete.policy import keyframe_config
from aloha_gpa.rotation_bins import quaternion_to_bins
from models.discrete.conftest import TINY


class Oracle:
    """Predicts each input's own label, but puts the coarse point ``coarse_off`` metres away."""

    def __init__(self, coarse_off: float) -> None:
        self.config = keyframe_config("rvt2", **TINY)
        self.coarse_off = coarse_off

    def predict(self, batch: dict, zoom_centre=None) -> SimpleNamespace:
        bins = quaternion_to_bins(batch["quaternion"].double().numpy(), self.config.rotation_resolution_deg)
        return SimpleNamespace(
            position=batch["position"],
            zoom_centre=batch["position"] + torch.tensor([self.coarse_off, 0.0, 0.0]),
            rotation_bins=torch.from_numpy(bins),
            gripper_open=batch["gripper_open"],
            ignore_collisions=batch["ignore_collisions"],
        )


def test_offline_metric_of_a_perfect_fine_stage(keyframe_tasks):
    files = keyframe_files([keyframe_tasks], ["meat_off_grill"])
    metrics = keyframe_overfit.offline_metrics(Oracle(coarse_off=0.02), files)
    episodes = [read_keyframe_episode(path) for path in files]
    inputs = {(i, s) for i, e in enumerate(episodes) for s in input_steps(e) if s < e.keyframe_steps[-1]}
    assert metrics["inputs"] == len(inputs)  # every distinct input with a next keyframe, once
    assert metrics["pipeline_within_1cm"] == metrics["fine_within_1cm"] == 1.0
    assert metrics["coarse_within_1cm"] == 0.0 and abs(metrics["coarse_median_error_m"] - 0.02) < 1e-6
    assert metrics["coarse_median_error_xy_m"] == pytest.approx(0.02, abs=1e-6)
    assert metrics["coarse_median_error_z_m"] < 1e-6
    assert metrics["rotation_within_1_bin"] == metrics["gripper_accuracy"] == 1.0
    # 2 cm off lies inside the +-5 cm box of zoom centres the fine stage was trained on
    assert keyframe_overfit.zoom_reach_m(Oracle(0).config) == pytest.approx(0.05)
    assert metrics["coarse_in_zoom_reach"] == metrics["fine_noisy_within_1cm"] == 1.0
    targets = {k for e in episodes for k in range(len(e.keyframe_steps))}  # every keyframe is a target
    assert set(map(int, metrics["pipeline_within_1cm_by_keyframe"])) == targets
    assert set(metrics["pipeline_within_1cm_by_keyframe"].values()) == {1.0}
    far = keyframe_overfit.offline_metrics(Oracle(coarse_off=0.08), files)
    assert far["coarse_in_zoom_reach"] == 0.0


def test_a_probe_names_its_run_by_what_it_changes():
    args = argparse.Namespace(policy="rvt2", steps=3000, view_resolution=None, lr=None)
    assert keyframe_overfit.run_name(args) == "rvt2_3000"
    args.view_resolution, args.lr = 96, 1e-3
    assert keyframe_overfit.run_name(args) == "rvt2_3000_96px_lr0.001"


def test_rows_name_the_commit_they_measured() -> None:
    import subprocess

    import common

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
