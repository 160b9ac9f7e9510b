"""Suites and EnvConfig: the suite describes the tasks, EnvConfig checks settings against it,
and every way of making an environment (``make``, ``load``, gymnasium) agrees on it."""

import dataclasses
import json

import gymnasium
import numpy as np
import pytest

from aloha_gpa import envs
from aloha_gpa.envs import EnvConfig, RenderConfig
from aloha_gpa.envs.aloha import constants
from aloha_gpa.envs.aloha.loading import TASK_CLASSES
from aloha_gpa.envs.gym_env import SuiteGymEnv

ALOHA = envs.SUITES["aloha"]
SMALL = (24, 32)


def test_aloha_suite_holds_the_aloha_tasks():
    assert ALOHA.name == "aloha" and "aloha" in envs.SUITES
    assert ALOHA.tasks == envs.ALL_TASKS == constants.TASKS
    assert ALOHA.modes == ("joint", "ee")
    assert dict(ALOHA.state_sizes) == {"joint": 14, "ee": 14}
    assert dict(ALOHA.action_sizes) == {"joint": 14, "ee": 16}
    assert ALOHA.steps(50) == 400 and ALOHA.steps(100) == 800


@pytest.mark.parametrize("task", envs.ALL_TASKS)
def test_stages_are_numbered_one_to_max_stage(task):
    suite = envs.suite_of(task)
    assert suite is ALOHA
    stages = suite.stages[task]
    assert len(stages) == constants.MAX_STAGE == suite.max_stage(task)
    assert [stage.number for stage in stages] == list(range(1, suite.max_stage(task) + 1))
    assert all(isinstance(stage, envs.Stage) and stage.name and stage.description for stage in stages)
    assert len({stage.name for stage in stages}) == len(stages)


def test_every_task_has_a_task_class():
    assert tuple(TASK_CLASSES) == ALOHA.tasks
    assert all(cls.name == task for task, cls in TASK_CLASSES.items())


def test_suite_of_an_unknown_task_names_the_known_tasks():
    known = [task for suite in envs.SUITES.values() for task in suite.tasks]
    with pytest.raises(ValueError) as error:
        envs.suite_of("fold_laundry")
    assert str(error.value) == f"task: unknown task 'fold_laundry'; allowed: {known}"
    assert all(repr(task) in str(error.value) for task in envs.ALL_TASKS)


def test_env_config_fills_the_suite_defaults():
    config = EnvConfig("transfer_cube")
    assert (config.mode, config.control_hz, config.cameras, config.image_size, config.physics) == (
        "joint",
        50,
        ("top",),
        (480, 640),
        "act2023",
    )
    assert config.render == RenderConfig() and config.seed is None
    assert config.suite is ALOHA
    assert (config.steps, config.state_size, config.action_size) == (400, 14, 14)
    ee = config.replace(mode="ee", control_hz=100)
    assert (ee.steps, ee.state_size, ee.action_size) == (800, 14, 16)
    assert config.mode == "joint"  # replace made a copy
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.mode = "ee"
    with pytest.raises(ValueError, match=r"^control_hz: "):
        config.replace(control_hz=30)  # replace checks too


def test_render_config_fast():
    assert RenderConfig.fast() == RenderConfig(shadows=False, reflections=True, multisampling=False)
    assert RenderConfig.fast().is_fast and not RenderConfig().is_fast


def test_env_config_round_trips_through_dict_and_json():
    config = EnvConfig(
        "insertion",
        mode="ee",
        control_hz=100,
        cameras=("left_wrist", "angle"),
        image_size=SMALL,
        physics="current",
        render=RenderConfig(shadows=False, reflections=False, multisampling=True),
        seed=12,
    )
    values = config.to_dict()
    assert values == {
        "task": "insertion",
        "mode": "ee",
        "control_hz": 100,
        "cameras": ["left_wrist", "angle"],
        "image_size": [24, 32],
        "physics": "current",
        "render": {"shadows": False, "reflections": False, "multisampling": True, "shadow_size": None},
        "seed": 12,
        "variation": None,
    }
    assert EnvConfig.from_dict(values) == config
    assert EnvConfig.from_dict(json.loads(json.dumps(values))) == config
    default = EnvConfig("transfer_cube")
    assert EnvConfig.from_dict(json.loads(json.dumps(default.to_dict()))) == default


def test_env_config_from_dict_rejects_unknown_fields():
    values = {**EnvConfig("transfer_cube").to_dict(), "fast_render": True}
    with pytest.raises(ValueError, match=r"unknown field\(s\) \['fast_render'\]"):
        EnvConfig.from_dict(values)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("task", "fold_laundry"),
        ("mode", "torque"),
        ("control_hz", 30),
        ("cameras", ("top", "ceiling")),
        ("cameras", ("top", "top")),
        ("image_size", (0, 64)),
        ("image_size", 64),
        ("image_size", (48, 64, 3)),
        ("physics", "mujoco2"),
        ("render", {"shadows": False}),
        ("render", None),
        ("seed", -1),
    ],
)
def test_each_invalid_field_gives_a_one_line_error_naming_it(field, value):
    settings = {"task": "transfer_cube", field: value}
    with pytest.raises(ValueError) as error:
        EnvConfig(settings.pop("task"), **settings)
    message = str(error.value)
    assert message.startswith(f"{field}: ") and "\n" not in message, message


@pytest.mark.parametrize("task", envs.ALL_TASKS)
def test_make_and_load_give_the_same_environment(task):
    made = envs.make(EnvConfig(task, mode="ee", cameras=(), seed=4)).reset().observation
    loaded = envs.load(task, mode="ee", cameras=(), seed=4).reset().observation
    assert list(made) == list(loaded)
    assert made["images"] == loaded["images"] == {}
    for key in made:
        if key != "images":
            np.testing.assert_array_equal(made[key], loaded[key], err_msg=key)
    other = envs.make(EnvConfig(task, mode="ee", cameras=(), seed=5)).reset().observation
    assert not np.array_equal(made["env_state"], other["env_state"])  # the seed is used


def test_suite_gym_env_from_a_config_matches_gymnasium_make():
    config = EnvConfig("transfer_cube", mode="ee", control_hz=100, cameras=("top",), image_size=SMALL)
    direct = SuiteGymEnv(config=config)
    made = gymnasium.make(envs.GYM_IDS["transfer_cube"], mode="ee", control_hz=100, image_size=SMALL)
    assert made.unwrapped.config == config
    assert direct.observation_space == made.observation_space
    assert direct.action_space == made.action_space
    assert direct.observation_space["images"]["top"].shape == (*SMALL, 3)
    direct.close()
    made.close()


@pytest.mark.parametrize(
    "arguments",
    [
        {"config": EnvConfig("insertion", cameras=()), "mode": "ee"},
        {"task": "insertion", "config": EnvConfig("insertion", cameras=())},
        {},
    ],
)
def test_suite_gym_env_takes_a_config_or_task_settings(arguments):
    with pytest.raises(ValueError, match="either config=EnvConfig"):
        SuiteGymEnv(**arguments)
