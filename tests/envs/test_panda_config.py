"""EnvConfig and the suite registry for the Panda suite: defaults, variation, JSON, light imports."""

import re
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from aloha_gpa.envs import SUITES, EnvConfig, suite_of
from aloha_gpa.envs.panda.constants import VARIATIONS


def test_panda_defaults():
    """A Panda task defaults to the four RLBench cameras at 128x128, 20 Hz joint control."""
    config = EnvConfig("open_drawer")
    assert config.cameras == ("front", "left_shoulder", "right_shoulder", "wrist")
    assert config.image_size == (128, 128) and config.control_hz == 20 and config.mode == "joint"
    assert config.physics == "default" and config.seed is None and config.variation is None
    assert config.suite.name == "panda"


@pytest.mark.parametrize("variation", [0, 2, np.int64(1)])
def test_variation_in_range_is_accepted(variation):
    """0 .. count - 1 (numpy integers too, stored as int)."""
    config = EnvConfig("open_drawer", variation=variation)
    assert config.variation == int(variation) and type(config.variation) is int


@pytest.mark.parametrize("variation", [-1, 3, 1.5, "1", True])
def test_variation_out_of_range_is_an_error_naming_variation(variation):
    """open_drawer has 3 variations: -1, 3, non-integers and bools are one-line errors."""
    message = f"variation: expected None or an integer in [0, 3), got {variation!r}"
    with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
        EnvConfig("open_drawer", variation=variation)


@pytest.mark.parametrize("task", ["transfer_cube", "insertion"])
def test_aloha_tasks_accept_none_and_zero_only(task):
    """ALOHA tasks have one variation: None and 0 are fine, 1 is an error."""
    assert EnvConfig(task).variation is None and EnvConfig(task, variation=0).variation == 0
    with pytest.raises(ValueError, match=r"^variation: expected None or an integer in \[0, 1\), got 1$"):
        EnvConfig(task, variation=1)


def test_variation_survives_replace():
    """replace() keeps and re-checks the variation."""
    config = EnvConfig("turn_tap", variation=1)
    assert config.replace(seed=3).variation == 1 and config.replace(variation=None).variation is None
    with pytest.raises(ValueError, match=r"^variation: "):
        config.replace(variation=2)


def test_to_dict_from_dict_round_trip_with_variation():
    """to_dict is JSON-ready and from_dict inverts it, variation included."""
    config = EnvConfig("close_jar", cameras=("front", "wrist"), image_size=(64, 96), seed=4, variation=17)
    values = config.to_dict()
    assert values["variation"] == 17 and values["cameras"] == ["front", "wrist"]
    assert EnvConfig.from_dict(values) == config


def test_from_dict_without_variation_loads_as_none():
    """A dict from before the field (older manifests and checkpoints) loads with variation None."""
    values = EnvConfig("transfer_cube").to_dict()
    del values["variation"]
    assert EnvConfig.from_dict(values).variation is None
    values = EnvConfig("open_drawer").to_dict()
    del values["variation"]
    assert EnvConfig.from_dict(values) == EnvConfig("open_drawer")


def test_suite_registry_knows_the_panda_tasks():
    """The panda suite: its tasks, their variation counts, and suite_of finding them."""
    panda = SUITES["panda"]
    assert panda.variation_count("push_buttons") == 50
    assert {task: panda.variation_count(task) for task in panda.tasks} == VARIATIONS
    assert suite_of("turn_tap").name == "panda" and suite_of("transfer_cube").name == "aloha"
    assert SUITES["aloha"].variation_count("transfer_cube") == 1
    assert set(panda.tasks).isdisjoint(SUITES["aloha"].tasks)


def test_importing_the_package_loads_no_panda_scene():
    """`import aloha_gpa` and `aloha_gpa.envs` import no Panda scene, motion layer or simulator."""
    script = textwrap.dedent(
        """
        import sys
        import aloha_gpa
        import aloha_gpa.envs

        heavy = ("aloha_gpa.envs.panda.scene", "aloha_gpa.envs.panda.motion", "mujoco", "dm_control")
        print("\\n".join(name for name in heavy if name in sys.modules))
        """
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == []


def test_register_task_refuses_what_it_cannot_add():
    """A taken name, a definition that is not module:Class, no variations: one-line errors, no change."""
    from aloha_gpa.envs.panda import register_task

    tasks = SUITES["panda"].tasks
    with pytest.raises(ValueError, match=r"^register_task: a task named 'insertion' exists already$"):
        register_task("insertion", "pkg.mod:Task", variations=1, success="done")
    with pytest.raises(ValueError, match=r"^definition: expected 'module:Class', got 'pkg.Task'$"):
        register_task("new_task", "pkg.Task", variations=1, success="done")
    with pytest.raises(ValueError, match=r"^variations: expected an integer >= 1, got 0$"):
        register_task("new_task", "pkg.mod:Task", variations=0, success="done")
    assert SUITES["panda"].tasks == tasks
