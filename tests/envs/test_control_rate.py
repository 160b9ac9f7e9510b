"""50 Hz and 100 Hz run the same physics; only the control period differs."""

import numpy as np
import pytest

from aloha_gpa import envs


@pytest.mark.parametrize("mode", envs.SUITES["aloha"].modes)
def test_100hz_has_twice_the_steps_for_the_same_duration(mode):
    counts = {}
    for hz in (50, 100):
        env = envs.load("transfer_cube", mode=mode, control_hz=hz, cameras=(), seed=0)
        time_step = env.reset()
        action = np.zeros(env.action_spec().shape)
        if mode == "ee":
            observation = time_step.observation
            action = np.concatenate(
                [observation["mocap_pose_left"], [1.0], observation["mocap_pose_right"], [1.0]]
            )
        steps = 0
        while not time_step.last():
            time_step = env.step(action)
            steps += 1
        counts[hz] = steps
        assert env.physics.data.time == pytest.approx(8.0)
    assert counts == {50: 400, 100: 800}


@pytest.mark.parametrize("task", envs.ALL_TASKS)
def test_holding_an_action_for_one_second_reaches_the_same_state(task):
    """The physics steps at 2 ms at both rates and a held action writes the same controls, so
    the two rates run the identical sequence of mj_step calls; only how they are grouped into
    control steps differs. We therefore allow only floating-point noise (1e-9)."""
    final = {}
    for hz in (50, 100):
        env = envs.load(task, control_hz=hz, cameras=(), seed=3)
        qpos = env.reset().observation["qpos"]
        action = qpos + np.array([0.3, -0.2, 0.2, 0.1, 0.2, 0.3, -0.4] * 2)  # a real motion
        for _ in range(hz):  # one second
            env.step(action)
        final[hz] = env.physics.get_state().copy()
    np.testing.assert_allclose(final[50], final[100], atol=1e-9)
