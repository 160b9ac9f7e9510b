"""Reward stages reached by building the states in the real simulator.

Grasps are made with the end-effector scenes (act2023 physics, ACT's pick orientation and
timing); mid-air insertion states are set with ``reset_context`` and judged by MuJoCo's own
collision detection.
"""

import numpy as np
import pytest

from aloha_gpa import envs
from aloha_gpa.envs.aloha.base import pair
from aloha_gpa.envs.aloha.insertion import PEG_GEOM, SOCKET_GEOMS
from aloha_gpa.envs.aloha.motion import MocapDriver
from aloha_gpa.envs.aloha.transfer_cube import CUBE_GEOM, LEFT_FINGER, RIGHT_FINGER, TransferCubeTask

PICK_DEPTH = {"transfer_cube": -0.015, "insertion": -0.03}


def ee_env(task, seed=0):
    env = envs.load(task, mode="ee", cameras=(), seed=seed)
    return env, env.reset().observation


def test_no_contact_gives_stage_zero():
    for task in envs.ALL_TASKS:
        env, observation = ee_env(task)
        MocapDriver(env, observation).hold(20)
        assert env.task.progress.stage == 0
        assert env.task.progress.max_stage == 0


def test_cube_right_grasp_is_stage_1_and_lift_is_stage_2():
    env, observation = ee_env("transfer_cube")
    cube = {"right": observation["env_state"][:3]}
    driver = MocapDriver(env, observation)
    driver.grasp(cube, PICK_DEPTH["transfer_cube"])
    assert env.task.progress.stage == 1
    assert pair(CUBE_GEOM, RIGHT_FINGER) in env.physics.contact_pairs()
    driver.lift(cube)
    assert env.task.progress.stage == 2
    assert env.physics.env_state()[2] > 0.1  # the cube really is in the air
    assert not env.task.progress.success


def test_cube_left_grasp_is_stage_3_lift_is_stage_4_and_strict_success():
    env, observation = ee_env("transfer_cube", seed=1)
    cube = {"left": observation["env_state"][:3]}
    driver = MocapDriver(env, observation)
    driver.grasp(cube, PICK_DEPTH["transfer_cube"])
    assert env.task.progress.stage == 3
    driver.lift(cube)
    assert env.task.progress.stage == 4
    assert env.task.progress.success
    driver.hold(10)  # 0.2 s held by the left gripper alone
    assert env.task.progress.strict_success


def test_strict_transfer_rejects_a_two_handed_hold():
    task = TransferCubeTask
    left_only = {pair(CUBE_GEOM, LEFT_FINGER)}
    both = left_only | {pair(CUBE_GEOM, RIGHT_FINGER)}
    on_table = left_only | {pair(CUBE_GEOM, "table")}
    probe = task.__new__(task)
    assert probe.stage(both) == 4 and probe.strict_condition(left_only)
    assert not probe.strict_condition(both) and not probe.strict_condition(on_table)


def test_insertion_both_grasps_stage_1_and_lift_stage_2():
    env, observation = ee_env("insertion")
    state = observation["env_state"]
    targets = {"right": state[:3], "left": state[7:10]}
    driver = MocapDriver(env, observation)
    driver.grasp(targets, PICK_DEPTH["insertion"])
    assert env.task.progress.stage == 1
    driver.lift(targets)
    assert env.task.progress.stage == 2


def place_insertion_objects(peg_offset, height=0.3):
    """Socket in mid-air at the origin of the workspace, peg displaced by ``peg_offset``."""
    env = envs.load("insertion", cameras=(), seed=0)
    env.reset()
    socket = np.array([0.0, 0.5, height])
    with env.physics.reset_context():
        identity = [1.0, 0.0, 0.0, 0.0]
        env.physics.set_env_state(np.concatenate([socket + peg_offset, identity, socket, identity]))
    contacts = env.physics.contact_pairs()
    return env.task.stage(contacts), env.task.strict_condition(contacts), contacts


def test_peg_against_socket_wall_in_the_air_is_stage_3():
    # The peg's end 1 cm inside the socket's mouth (walls reach x = 6 cm, the pin only 4 cm),
    # pushed 1 mm into the wall socket-3 (inner face at y = 1.8 cm; peg half-width 1 cm).
    stage, strict, contacts = place_insertion_objects(np.array([0.11, 0.009, 0.0]))
    assert pair(PEG_GEOM, "pin") not in contacts
    assert any(pair(PEG_GEOM, s) in contacts for s in SOCKET_GEOMS)
    assert stage == 3 and not strict


def test_peg_tip_on_the_pin_is_stage_4():
    # Pin half-length 4 cm, peg half-length 6 cm: 9.9 cm apart along x overlaps them by 1 mm.
    stage, strict, contacts = place_insertion_objects(np.array([0.099, 0.0, 0.0]))
    assert pair(PEG_GEOM, "pin") in contacts
    assert stage == 4 and strict


def test_pin_touch_on_the_table_is_legacy_but_not_strict_success():
    stage, strict, _ = place_insertion_objects(np.array([0.099, 0.0, 0.0]), height=0.019)
    assert stage == 4 and not strict


@pytest.mark.parametrize("hz", [50, 100])
def test_strict_hold_is_measured_in_seconds(hz):
    env = envs.load("transfer_cube", control_hz=hz, cameras=())
    assert env.task.strict_hold_steps * (1.0 / hz) == pytest.approx(0.2)
