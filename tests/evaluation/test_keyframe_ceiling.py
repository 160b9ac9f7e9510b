"""The label ceiling: loss-optimal predictions per group of inputs, replayed in the keyframe env."""

import numpy as np
import pytest

from aloha_gpa.data.keyframe.dataset import input_steps, keyframe_files
from aloha_gpa.data.keyframe.episode import read_keyframe_episode
from aloha_gpa.evaluation.keyframe.ceiling import (
    ScriptTimeline,
    ceiling_actions,
    ceiling_replay,
    label_groups,
    optimal_bins,
    optimal_position,
)
from aloha_gpa.models.keyframe.policy import keyframe_config
from aloha_gpa.training.config import preset_keyframe_model

CPU = keyframe_config("rvt2", **preset_keyframe_model("cpu"))


def every_later_keyframe(timeline, every: int) -> list[tuple[int, int]]:
    """The labels the policies were once trained on: every input with every later keyframe."""
    steps = timeline.keyframe_steps
    return [(s, k) for s in input_steps(timeline, every) for k in range(len(steps)) if steps[k] > s]


def made_timeline() -> ScriptTimeline:
    actions = np.zeros((3, 9))
    actions[:, :3] = [[0.3, 0.0, 0.9], [0.4, 0.1, 0.8], [0.2, -0.1, 1.0]]
    actions[:, 3] = 1.0
    actions[:, 7] = [1, 0, 1]
    return ScriptTimeline(np.array([12, 25, 40]), actions, np.arange(41), 41)


def test_groups_hold_the_next_keyframe_only():
    groups = label_groups(made_timeline())
    assert [set(group.tolist()) for group in groups] == [{0}, {1}, {2}]
    assert len(groups[2]) > len(groups[0])  # every chain passes through the later keyframes
    mixed = label_groups(made_timeline(), every_later_keyframe)
    assert set(mixed[0].tolist()) == {0, 1, 2}  # the old labels mix all three into the first group


def test_loss_optimal_position_bins_and_flags():
    target = np.array([[0.31, -0.02, 0.93]])
    assert np.linalg.norm(optimal_position(target, CPU) - target[0]) < 0.004  # half a fine pixel x sqrt 3
    coarse = keyframe_config("c_ram", **preset_keyframe_model("cpu"))
    assert np.linalg.norm(optimal_position(target, coarse) - target[0]) < 0.014  # coarse pixels: 1.6 cm
    majority = np.repeat(target, 3, axis=0)
    mixed = np.concatenate([majority, [[0.0, 0.2, 1.2]]])
    assert np.linalg.norm(optimal_position(mixed, CPU) - target[0]) < 0.004  # the mode, not the mean
    # x's majority is 3; among those, y's is 5 (not the overall majority 7); then z
    bins = np.array([[3, 5, 1], [3, 5, 1], [3, 7, 2], [4, 7, 2], [4, 7, 2]])
    assert optimal_bins(bins).tolist() == [3, 5, 1]
    actions = ceiling_actions(made_timeline(), CPU)
    assert actions.shape == (3, 9) and actions[:, 7].tolist() == [1, 0, 1]
    assert np.allclose(np.linalg.norm(actions[:, 3:7], axis=1), 1)


@pytest.fixture(scope="module")
def meat_off_grill_demo(keyframe_tasks):
    from aloha_gpa.envs.panda.keyframe_env import KeyframeEnv

    episode = read_keyframe_episode(keyframe_files([keyframe_tasks], ["meat_off_grill"])[0])
    env = KeyframeEnv("meat_off_grill", cameras=())
    yield episode, env
    env.close()


def test_the_ceiling_of_a_recorded_demo_succeeds(meat_off_grill_demo):
    episode, env = meat_off_grill_demo
    assert len(episode.keyframe_steps) == 8
    settings = {"index": 0, "seed": episode.seed, "variation": episode.variation}
    record = ceiling_replay(env, episode, CPU, **settings)
    assert record.success and record.keyframes == 8, record.failure
    errors = np.linalg.norm(ceiling_actions(episode, CPU)[:, :3] - episode.keyframe_actions[:, :3], axis=1)
    assert errors.max() < 0.004


def test_the_ceiling_fails_on_labels_that_mix_keyframes(meat_off_grill_demo):
    episode, env = meat_off_grill_demo
    settings = {"index": 0, "seed": episode.seed, "variation": episode.variation}
    assert not ceiling_replay(env, episode, CPU, pairs=every_later_keyframe, **settings).success
