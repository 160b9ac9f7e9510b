"""The gymnasium adapter: registration, check_env, bounds, termination and info."""

import itertools
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from aloha_gpa import envs

SMALL = (48, 64)


@pytest.mark.parametrize(
    ("env_id", "mode", "hz"),
    list(itertools.product(envs.GYM_IDS.values(), envs.SUITES["aloha"].modes, (50, 100))),
)
def test_check_env_passes_for_every_variant(env_id, mode, hz):
    env = gymnasium.make(env_id, mode=mode, control_hz=hz, image_size=SMALL, render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any checker warning fails the test, except the advice
        # to normalise Box actions (we expose the true joint and workspace bounds) and the note
        # that velocities and object poses are unbounded.
        warnings.filterwarnings("ignore", message=".*symmetric and normalized space")
        warnings.filterwarnings("ignore", message=".*Box observation space m..imum value is .?infinity")
        check_env(env.unwrapped, skip_render_check=False)
    assert env.unwrapped.metadata["render_fps"] == hz
    env.close()


def test_joint_action_bounds_come_from_the_model():
    env = gymnasium.make("aloha_gpa/TransferCube-v0", cameras=())
    model = env.unwrapped.dm_control_env.physics.named.model
    low, high = env.action_space.low, env.action_space.high
    np.testing.assert_allclose([low[1], high[1]], model.jnt_range["vx300s_left/shoulder"])
    np.testing.assert_allclose([low[9], high[9]], model.jnt_range["vx300s_right/elbow"])
    assert (low[6], high[6], low[13], high[13]) == (0.0, 1.0, 0.0, 1.0)


def test_ee_action_bounds_cover_the_table_workspace():
    env = gymnasium.make("aloha_gpa/Insertion-v0", mode="ee", cameras=())
    low, high = env.action_space.low, env.action_space.high
    observation, _ = env.reset(seed=0)
    for arm_slice, key in ((slice(0, 3), "mocap_pose_left"), (slice(8, 11), "mocap_pose_right")):
        start = observation[key][:3]
        assert np.all(start >= low[arm_slice]) and np.all(start <= high[arm_slice])
    assert low[2] == pytest.approx(0.0, abs=1e-9) and high[2] == pytest.approx(0.5)
    assert (low[7], high[7]) == (0.0, 1.0)


def test_reset_seed_matches_load_seed():
    env = gymnasium.make("aloha_gpa/Insertion-v0", cameras=())
    observation, info = env.reset(seed=11)
    direct = envs.load("insertion", cameras=(), seed=11).reset().observation
    np.testing.assert_array_equal(observation["env_state"], direct["env_state"])
    assert info == {"stage": 0, "max_stage": 0, "is_success": False, "is_strict_success": False}


def test_truncated_at_time_limit_and_info():
    env = gymnasium.make("aloha_gpa/TransferCube-v0", cameras=(), control_hz=100)
    observation, _ = env.reset(seed=0)
    action = observation["qpos"]
    steps, truncated, terminated = 0, False, False
    while not (truncated or terminated):
        observation, reward, terminated, truncated, info = env.step(action)
        steps += 1
    assert (steps, truncated, terminated, reward) == (800, True, False, 0.0)
    assert set(info) == {"stage", "max_stage", "is_success", "is_strict_success"}


@pytest.mark.parametrize("terminate", [True, False])
def test_terminated_at_success_unless_turned_off(terminate):
    from aloha_gpa.envs.aloha.motion import MocapDriver

    env = gymnasium.make("aloha_gpa/TransferCube-v0", mode="ee", cameras=(), terminate_on_success=terminate)
    observation, _ = env.reset(seed=1)
    dm_env = env.unwrapped.dm_control_env
    driver = MocapDriver(dm_env, observation)
    cube = {"left": observation["env_state"][:3]}
    driver.grasp(cube, -0.015)
    driver.lift(cube)  # stage 4, see test_rewards
    assert dm_env.task.progress.success
    _, reward, terminated, truncated, info = env.step(driver.action())
    assert reward == 4.0 and info["is_success"] and info["stage"] == 4
    assert terminated is terminate and not truncated


@pytest.mark.parametrize("obs_type", ["pixels", "pixels_agent_pos"])
@pytest.mark.parametrize("task", ["transfer_cube", "insertion"])
def test_gym_aloha_layouts_match_gym_aloha_itself(task, obs_type):
    """``obs_type``: the observation space equals gym-aloha's ``AlohaEnv`` one for the same task and
    image size, every observation lies in it, ``info["is_success"]`` comes with every step, and
    gymnasium's checker passes."""
    from gym_aloha.env import AlohaEnv

    height, width = SMALL
    theirs = AlohaEnv(task, obs_type=obs_type, observation_height=height, observation_width=width)
    env = gymnasium.make(envs.GYM_IDS[task], obs_type=obs_type, image_size=SMALL, render_mode="rgb_array")
    assert env.observation_space == theirs.observation_space
    observation, info = env.reset(seed=0)
    assert theirs.observation_space.contains(observation) and info["is_success"] is False
    dm_observation = env.unwrapped.dm_control_env.task.get_observation(env.unwrapped.dm_control_env.physics)
    pixels = observation["pixels"] if obs_type == "pixels_agent_pos" else observation
    np.testing.assert_array_equal(pixels["top"], dm_observation["images"]["top"])
    if obs_type == "pixels_agent_pos":
        np.testing.assert_array_equal(observation["agent_pos"], dm_observation["qpos"])
    for _ in range(3):
        observation, _, _, _, info = env.step(env.action_space.sample())
        assert theirs.observation_space.contains(observation) and isinstance(info["is_success"], bool)
    assert env.unwrapped.metadata["render_fps"] == 50
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", message=".*symmetric and normalized space")
        check_env(env.unwrapped, skip_render_check=False)
    env.close()
    theirs.close()


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        ({"task": "insertion", "obs_type": "state"}, r"obs_type: 'state'; allowed: \[None, 'pixels'"),
        ({"task": "insertion", "obs_type": "pixels", "cameras": ()}, "obs_type: gym-aloha's layouts need"),
    ],
)
def test_gym_aloha_layouts_refuse_what_they_cannot_show(settings, message):
    from aloha_gpa.envs.gym_env import SuiteGymEnv

    with pytest.raises(ValueError, match=message):
        SuiteGymEnv(**settings)
