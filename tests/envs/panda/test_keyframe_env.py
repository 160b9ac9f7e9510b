"""The Panda keyframe environment: gymnasium ids, demo-exact resets, keyframe replay, endings, spaces."""

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from aloha_gpa import envs
from aloha_gpa.data.keyframe.episode import read_keyframe_episode
from aloha_gpa.data.keyframe.generate import KeyframeGenerateConfig, generate_keyframes
from aloha_gpa.envs import PANDA_GYM_IDS, EnvConfig, RenderConfig
from aloha_gpa.envs.panda.constants import MAX_KEYFRAMES, TASKS
from aloha_gpa.envs.panda.keyframe_env import LOW_DIM_KEYS, KeyframeEnv
from aloha_gpa.envs.panda.scripted import run_script

ENV_ID = "aloha_gpa/Panda-MeatOffGrill-v0"
SEED, VARIATION = 1, 1
"""A seed and variation whose scripted demo succeeds."""
INFO_KEYS = {"is_success", "description", "descriptions", "variation", "keyframe", "failure"}
"""gymnasium's passive checker warning: the point clouds' background pixels are NaN."""
CHECKER_ADVICE = (
    ".*symmetric and normalized space",  # the action space is the true workspace cube, not [-1, 1]
    ".*Box observation space m..imum value is .?infinity",  # poses, velocities and clouds are unbounded
)


@pytest.fixture(scope="module")
def script():
    """The scripted demo of (SEED, VARIATION) on the continuous environment, and its first qpos."""
    env = envs.load("meat_off_grill", cameras=())
    first = []
    result = run_script(
        env, SEED, variation=VARIATION, on_reset=lambda _: first.append(env.physics.data.qpos.copy())
    )
    env.task.close()
    assert result.success, result.failure
    return result, first[0]


@pytest.fixture(scope="module")
def blind_env():
    """A keyframe environment without cameras (for the tests that only step)."""
    env = KeyframeEnv("meat_off_grill", cameras=())
    yield env
    env.close()


def qpos(env: KeyframeEnv) -> np.ndarray:
    return env.dm_control_env.physics.data.qpos.copy()


def hold_action(observation) -> np.ndarray:
    """Stay where the TCP is, with the gripper as it is (a harmless keyframe)."""
    return np.concatenate([observation["tcp_pose"], observation["gripper_open"], [1.0]])


def test_every_panda_task_has_a_camel_case_gym_id():
    """One id ``aloha_gpa/Panda-<CamelCase>-v0`` per task, registered with the keyframe env's entry point."""
    assert tuple(PANDA_GYM_IDS) == TASKS
    assert PANDA_GYM_IDS["meat_off_grill"] == ENV_ID
    assert PANDA_GYM_IDS["slide_block_to_color_target"] == "aloha_gpa/Panda-SlideBlockToColorTarget-v0"
    assert PANDA_GYM_IDS["insert_onto_square_peg"] == "aloha_gpa/Panda-InsertOntoSquarePeg-v0"
    for task, env_id in PANDA_GYM_IDS.items():
        camel = "".join(part.capitalize() for part in task.split("_"))
        assert env_id == f"aloha_gpa/Panda-{camel}-v0"
        spec = gymnasium.registry[env_id]
        assert spec.entry_point == "aloha_gpa.envs.panda.keyframe_env:KeyframeEnv"
        assert spec.kwargs == {"task": task}


def test_gymnasium_make_and_reset():
    """gymnasium.make builds the keyframe env; reset returns the observation and the info."""
    env = gymnasium.make(ENV_ID, cameras=("front",))
    assert isinstance(env.unwrapped, KeyframeEnv) and env.unwrapped.config.task == "meat_off_grill"
    observation, info = env.reset(seed=SEED, options={"variation": VARIATION})
    assert set(observation) == {*LOW_DIM_KEYS, "rgb", "depth", "point_cloud", "intrinsics", "extrinsics"}
    assert set(observation["rgb"]) == {"front"} and info["variation"] == VARIATION
    env.close()


def test_reset_gives_the_initial_scene_of_the_scripted_demo(blind_env, script):
    """reset(seed=s, options={"variation": v}) puts robot and objects where run_script starts, exactly."""
    _, first = script
    observation, _ = blind_env.reset(seed=0, options={"variation": 0})  # another scene first
    blind_env.step(hold_action(observation))
    observation, info = blind_env.reset(seed=SEED, options={"variation": VARIATION})
    np.testing.assert_array_equal(qpos(blind_env), first)
    assert info["variation"] == VARIATION and "steak" in info["description"]
    blind_env.step(hold_action(observation))  # and again after a step of this scene
    blind_env.reset(seed=SEED, options={"variation": VARIATION})
    np.testing.assert_array_equal(qpos(blind_env), first)


def test_reset_matches_the_first_frame_of_a_recorded_episode(blind_env, tmp_path):
    """The recorded episode's first low-dim frame is the keyframe env's reset observation."""
    env = EnvConfig("meat_off_grill", cameras=("front",), image_size=(32, 32), render=RenderConfig.fast())
    config = KeyframeGenerateConfig(env=env, out=tmp_path, episodes=1, variations=(VARIATION,), seed=SEED)
    generate_keyframes(config, show_progress=False)
    episode = read_keyframe_episode(tmp_path / "episode_0.hdf5")
    observation, info = blind_env.reset(seed=episode.seed, options={"variation": episode.variation})
    assert info["descriptions"] == episode.descriptions
    for key, values in episode.low_dim.items():
        np.testing.assert_array_equal(observation[key].reshape(values[0].shape), values[0], err_msg=key)


def test_replaying_the_script_keyframes_succeeds(blind_env, script):
    """The demo's keyframe actions solve the task: success, terminated, within MAX_KEYFRAMES steps."""
    result, _ = script
    assert MAX_KEYFRAMES == 25 and 0 < len(result.keyframe_actions) <= MAX_KEYFRAMES
    blind_env.reset(seed=SEED, options={"variation": VARIATION})
    for index, action in enumerate(result.keyframe_actions, start=1):
        _, reward, terminated, truncated, info = blind_env.step(action)
        assert not truncated and info["failure"] == "" and info["keyframe"] == index
        if terminated:
            break
    assert terminated and info["is_success"] and reward == 1.0
    assert index <= len(result.keyframe_actions)  # success may come before the final retreat


def test_info_describes_the_episode(blind_env):
    """info: success, the variation's phrasings (the first as description), keyframes taken, failure."""
    observation, info = blind_env.reset(seed=SEED, options={"variation": 0})
    assert set(info) == INFO_KEYS
    assert info["is_success"] is False and info["keyframe"] == 0 and info["failure"] == ""
    assert info["variation"] == 0 and info["description"] == info["descriptions"][0]
    assert "chicken" in info["description"] and len(info["descriptions"]) > 1
    *_, info = blind_env.step(hold_action(observation))
    assert set(info) == INFO_KEYS and info["keyframe"] == 1


def test_an_unreachable_keyframe_ends_the_episode_as_a_failure(blind_env):
    """A pose in the workspace cube's far corner with an odd quaternion: terminated, failed, a reason."""
    blind_env.reset(seed=SEED, options={"variation": VARIATION})
    action = np.array([0.7, 0.5, 0.6, 0.3, 0.9, -0.2, 0.1, 1.0, 0.0])
    _, reward, terminated, truncated, info = blind_env.step(action)
    assert terminated and not truncated and reward == 0.0
    assert info["is_success"] is False and info["failure"] != "" and info["keyframe"] == 1
    assert "\n" not in info["failure"]
    _, info = blind_env.reset(seed=SEED)
    assert info["failure"] == ""  # a new episode forgets it


def test_episode_is_truncated_after_max_keyframes(blind_env):
    """Holding still: steps 1..24 go on, step 25 is truncated (not terminated)."""
    observation, _ = blind_env.reset(seed=SEED, options={"variation": VARIATION})
    action = hold_action(observation)
    for step in range(1, MAX_KEYFRAMES + 1):
        _, _, terminated, truncated, info = blind_env.step(action)
        assert not terminated and info["failure"] == ""
        assert truncated == (step == MAX_KEYFRAMES) and info["keyframe"] == step


@pytest.mark.parametrize(
    ("action", "message"),
    [
        (np.zeros(8), r"^action: expected 9 finite numbers"),
        (np.zeros((1, 9)), r"^action: expected 9 finite numbers"),
        (np.array([0.3, 0, 1, np.nan, 0, 0, 0, 1, 0]), r"^action: expected 9 finite numbers"),
        (np.array([0.3, 0, 1, 1, 0, 0, 0, np.inf, 0]), r"^action: expected 9 finite numbers"),
        (np.array([0.3, 0, 1, 0, 0, 0, 0, 1, 0]), r"^action: the quaternion .* must be non-zero"),
    ],
)
def test_bad_actions_are_errors(blind_env, action, message):
    """Wrong shape, non-finite entries and a zero quaternion are ValueErrors (no keyframe is taken)."""
    blind_env.reset(seed=SEED)
    with pytest.raises(ValueError, match=message):
        blind_env.step(action)
    assert blind_env._info()["keyframe"] == 0


def test_bad_variation_option_is_an_error(blind_env):
    """options={"variation": 2} on a two-variation task is a ValueError naming variation."""
    with pytest.raises(ValueError, match=r"^variation: expected None or an integer in \[0, 2\), got 2"):
        blind_env.reset(seed=SEED, options={"variation": 2})


def test_observations_match_the_observation_space():
    """Keys, shapes and dtypes of reset's and step's observations are the observation space's."""
    env = KeyframeEnv("meat_off_grill", cameras=("front", "wrist"))
    space = env.observation_space
    per_camera = {"rgb", "depth", "point_cloud", "intrinsics", "extrinsics"}
    assert set(space.spaces) == {*LOW_DIM_KEYS, *per_camera}
    observation, _ = env.reset(seed=SEED)
    observations = [observation, env.step(hold_action(observation))[0]]
    for observation in observations:
        assert set(observation) == set(space.spaces)
        for key, size in LOW_DIM_KEYS.items():
            assert space[key].shape == (size,) and observation[key].shape == (size,), key
            assert observation[key].dtype == space[key].dtype == np.float64, key
            assert observation[key] in space[key], key
        for key in per_camera:
            assert set(observation[key]) == set(space[key].spaces) == {"front", "wrist"}, key
            for camera, box in space[key].spaces.items():
                value = observation[key][camera]
                assert value.shape == box.shape and value.dtype == box.dtype, (key, camera)
                if key != "point_cloud":
                    assert value in box, (key, camera)
    assert space["rgb"]["front"].shape == (128, 128, 3) and space["depth"]["wrist"].shape == (128, 128)
    cloud = observations[0]["point_cloud"]["front"]
    assert np.isnan(cloud).any() and np.isfinite(cloud).any()  # background pixels are NaN
    env.close()


def test_check_env_passes_without_cameras():
    """gymnasium's env checker accepts the keyframe env (low-dim observations only)."""
    env = KeyframeEnv("meat_off_grill", cameras=())
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any other checker warning fails the test
        for advice in CHECKER_ADVICE:
            warnings.filterwarnings("ignore", message=advice)
        check_env(env, skip_render_check=True)
    env.close()


def test_check_env_with_cameras_fails_only_on_nan_equality():
    """With a camera, check_env's one complaint is its determinism check, whose equality treats the
    clouds' NaN background as unequal; the same seed and action do give equal observations."""
    env = KeyframeEnv("meat_off_grill", cameras=("front",))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            for advice in CHECKER_ADVICE:
                warnings.filterwarnings("ignore", message=advice)
            with pytest.raises(AssertionError, match="Deterministic step observations are not equivalent"):
                check_env(env, skip_render_check=True)
        action = env.action_space.sample()
        first = []
        for _ in range(2):
            env.reset(seed=SEED)
            first.append(env.step(action)[0])
        for key, value in first[0].items():
            for name, array in value.items() if isinstance(value, dict) else [(key, value)]:
                other = first[1][key][name] if isinstance(value, dict) else first[1][key]
                assert np.array_equal(array, other, equal_nan=True), (key, name)
        assert np.isnan(first[0]["point_cloud"]["front"]).any()
        assert env.observation_space.contains(first[0])
    finally:
        env.close()


def test_render_rgb_array_is_the_front_image():
    """render_mode="rgb_array": render() is the front camera's 128x128 image; None without it."""
    env = gymnasium.make(ENV_ID, cameras=("front",), render_mode="rgb_array")
    observation, _ = env.reset(seed=SEED)
    image = env.render()
    assert image.shape == (128, 128, 3) and image.dtype == np.uint8
    np.testing.assert_array_equal(image, observation["rgb"]["front"])
    env.close()
    assert KeyframeEnv("meat_off_grill", cameras=()).render() is None
    with pytest.raises(ValueError, match=r"^render_mode: 'human'; allowed"):
        KeyframeEnv("meat_off_grill", cameras=(), render_mode="human")


def test_render_works_without_observation_cameras():
    """render() draws the front view even when the observation has no cameras (as the ALOHA env does)."""
    env = KeyframeEnv("meat_off_grill", cameras=(), render_mode="rgb_array")
    env.reset(seed=SEED)
    image = env.render()
    assert image.shape == (128, 128, 3) and image.dtype == np.uint8


def test_variation_option_applies_to_that_reset_only():
    """A reset without options after one with {"variation": v} draws the variation from the seed again."""
    env = KeyframeEnv("meat_off_grill", cameras=())
    _, fresh = env.reset(seed=0)
    env.reset(seed=0, options={"variation": 1 - fresh["variation"]})
    _, again = env.reset(seed=0)
    env.close()
    assert again["variation"] == fresh["variation"]


def test_the_task_owns_its_episode_state(blind_env):
    """reset and run_script start episodes through the task: its config and RNG object stay its own."""
    task = blind_env.dm_control_env.task
    config, rng = task.config, task.random
    blind_env.reset(seed=SEED, options={"variation": 1})
    assert task.variation == 1
    run_script(blind_env.dm_control_env, SEED, variation=0)
    assert task.variation == 0
    assert task.config is config and task.random is rng
    with pytest.raises(ValueError, match=r"^variation: expected None or an integer in \[0, 2\), got 5"):
        task.begin_episode(SEED, 5)
