"""``evaluation.keyframe_offline``: the per-stage metric counts what it says."""

from types import SimpleNamespace

import pytest
import torch

from aloha_gpa.data.keyframe.dataset import input_steps, keyframe_files
from aloha_gpa.data.keyframe.episode import read_keyframe_episode
from aloha_gpa.evaluation.keyframe.offline import offline_metrics, offline_metrics_per_task, zoom_reach_m
from aloha_gpa.models.keyframe.policy import keyframe_config
from aloha_gpa.rotation_bins import quaternion_to_bins
from models.keyframe.conftest import TINY  # tests/ is on sys.path (rootdir conftest)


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
    metrics = offline_metrics(Oracle(coarse_off=0.02), files)
    episodes = [read_keyframe_episode(path) for path in files]
    inputs = {(i, s) for i, e in enumerate(episodes) for s in input_steps(e) if s < e.keyframe_steps[-1]}
    assert metrics["inputs"] == len(inputs)  # every distinct input with a next keyframe, once
    assert metrics["pipeline_within_1cm"] == metrics["fine_within_1cm"] == 1.0
    assert metrics["coarse_within_1cm"] == 0.0 and abs(metrics["coarse_median_error_m"] - 0.02) < 1e-6
    assert metrics["coarse_median_error_xy_m"] == pytest.approx(0.02, abs=1e-6)
    assert metrics["coarse_median_error_z_m"] < 1e-6
    assert metrics["rotation_within_1_bin"] == metrics["gripper_accuracy"] == 1.0
    # 2 cm off lies inside the +-5 cm box of zoom centres the fine stage was trained on
    assert zoom_reach_m(Oracle(0).config) == pytest.approx(0.05)
    assert metrics["coarse_in_zoom_reach"] == metrics["fine_noisy_within_1cm"] == 1.0
    targets = {k for e in episodes for k in range(len(e.keyframe_steps))}  # every keyframe is a target
    assert set(map(int, metrics["pipeline_within_1cm_by_keyframe"])) == targets
    assert set(metrics["pipeline_within_1cm_by_keyframe"].values()) == {1.0}
    far = offline_metrics(Oracle(coarse_off=0.08), files)
    assert far["coarse_in_zoom_reach"] == 0.0


def test_per_task_metrics_group_the_files_by_their_task(keyframe_tasks):
    files = keyframe_files([keyframe_tasks])
    per_task = offline_metrics_per_task(Oracle(coarse_off=0.0), files)
    assert list(per_task) == ["meat_off_grill", "push_buttons"]
    for task, metrics in per_task.items():
        alone = offline_metrics(Oracle(coarse_off=0.0), keyframe_files([keyframe_tasks], [task]))
        assert metrics["inputs"] == alone["inputs"] > 0
        assert metrics["pipeline_within_1cm"] == 1.0
