"""GPA for keyframe policies through the CLI: detector pretraining, gpa_* and c_ram training, refusals."""

import json

import pytest
import torch

from aloha_gpa.cli import main
from aloha_gpa.training import load_policy

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def keyframe_detector(keyframe_tasks, tmp_path_factory):
    out = tmp_path_factory.mktemp("keyframe_detector") / "detector"
    argv = ["pretrain-grasp", "--data", str(keyframe_tasks), "--tasks", "all", "--preset", "smoke"]
    assert main([*argv, "--out", str(out)]) == 0
    return out


def test_pretrain_grasp_on_panda_data_reports_validation(keyframe_detector):
    meta = json.loads((keyframe_detector / "config.json").read_text())
    assert meta["kind"] == "keyframe" and meta["model"]["network"] == "rvt2"
    validation = meta["validation"]
    assert set(validation["tasks"]) == {"meat_off_grill", "push_buttons"}
    assert 0 < validation["samples"] <= meta["val_items"]  # each distinct item once
    assert 0.0 <= validation["pending_accuracy"] <= 1.0
    assert validation["pending_samples"] > 0 and validation["position_error_mm"] >= 0


@pytest.mark.parametrize("policy", ["gpa_rvt2", "gpa_c2f_ram"])
def test_gpa_policies_train_with_a_detector_and_load_back(
    policy, keyframe_tasks, keyframe_detector, tmp_path
):
    run = tmp_path / "run"
    argv = ["train", "--policy", policy, "--data", str(keyframe_tasks), "--preset", "smoke"]
    assert main([*argv, "--grasp-checkpoint", str(keyframe_detector), "--out", str(run)]) == 0
    loaded, info = load_policy(run)
    assert info["policy"] == policy and loaded.network.grasp is not None
    assert not any(p.requires_grad for p in loaded.network.grasp.parameters())


def test_c_ram_trains_through_the_cli(keyframe_tasks, tmp_path):
    run = tmp_path / "run"
    argv = [
        "train",
        "--policy",
        "c_ram",
        "--data",
        str(keyframe_tasks),
        "--preset",
        "smoke",
        "--out",
        str(run),
    ]
    assert main(argv) == 0
    loaded, _ = load_policy(run)
    assert loaded.config.coarse_only and loaded.network.fine is None


def test_refusals_are_one_line(
    keyframe_tasks, keyframe_detector, data_folder, detector_folder, tmp_path, capsys
):
    def error(argv) -> str:
        capsys.readouterr()
        assert main(argv) == 1
        err = capsys.readouterr().err
        assert err.count("\n") == 1, err
        return err

    keyframe = ["train", "--policy", "gpa_rvt2", "--data", str(keyframe_tasks), "--preset", "smoke"]
    assert "need a pretrained grasp detector" in error([*keyframe, "--out", str(tmp_path / "a")])
    aloha_detector = ["--grasp-checkpoint", str(detector_folder), "--out", str(tmp_path / "b")]
    assert "an ALOHA grasp detector" in error([*keyframe, *aloha_detector])
    aloha = ["train", "--policy", "gpa_act", "--data", str(data_folder), "--preset", "smoke", "--steps", "1"]
    panda_detector = ["--grasp-checkpoint", str(keyframe_detector), "--out", str(tmp_path / "c")]
    assert "a Panda keyframe grasp detector" in error([*aloha, *panda_detector])


def test_an_interrupted_pretraining_resumes_exactly(keyframe_tasks, tmp_path, monkeypatch):
    from aloha_gpa.models.keyframe.grasp import KeyframeGraspDetector
    from aloha_gpa.training.checkpoint import read_tensors
    from aloha_gpa.training.keyframe.grasp import make_keyframe_grasp_config, pretrain_keyframe_grasp

    def config(out):
        return make_keyframe_grasp_config([keyframe_tasks], out, preset="smoke")

    pretrain_keyframe_grasp(config(tmp_path / "straight"), show_progress=False)
    forward, calls = KeyframeGraspDetector.forward, []

    def interrupted(self, batch):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return forward(self, batch)

    monkeypatch.setattr(KeyframeGraspDetector, "forward", interrupted)
    with pytest.raises(KeyboardInterrupt):
        pretrain_keyframe_grasp(config(tmp_path / "split"), show_progress=False)
    assert (tmp_path / "split" / "resume" / "state.json").is_file()
    monkeypatch.setattr(KeyframeGraspDetector, "forward", forward)
    pretrain_keyframe_grasp(config(tmp_path / "split"), show_progress=False)
    assert not (tmp_path / "split" / "resume").exists()
    straight = read_tensors(tmp_path / "straight" / "model.safetensors")
    resumed = read_tensors(tmp_path / "split" / "model.safetensors")
    assert all(torch.equal(straight[k], resumed[k]) for k in straight)
    lines = [(tmp_path / run / "metrics.jsonl").read_text() for run in ("straight", "split")]
    assert lines[0] == lines[1]
