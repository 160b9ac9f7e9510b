"""The Panda suite's fixed numbers: geometry (RLBench's), cameras, joints and control rates.

World frame as RLBench's: +x away from the robot towards the front camera, +z up. RVT-2's
workspace cube ``aloha_gpa.geometry.SCENE_BOUNDS`` holds the table top and every task object.
"""

from __future__ import annotations

import numpy as np

PHYSICS_TIMESTEP = 0.002
"""Seconds per physics step (the asset's own)."""
CONTROL_HZ = 20
"""Control rate of the continuous environment and of the recorded trajectories (RLBench's 20 Hz)."""

TABLE_TOP_Z = 0.752
"""Height of the table top (RLBench's table is 0.752 m high)."""
TABLE_HALF_SIZE = (0.6, 0.6, 0.2)
"""Table (half length x, half width y, centre x): it spans x in [-0.4, 0.8], y in [-0.6, 0.6]."""
BASE_POSITION = (-0.3, 0.0, TABLE_TOP_Z)
"""Where the Panda's base (link 0) stands: on the table, at the cube's -x face, facing +x."""

ARM_JOINTS = tuple(f"robot:panda0_joint{i}" for i in range(1, 8))
FINGER_JOINTS = ("robot:panda0_finger_joint1", "robot:panda0_finger_joint2")
ARM_BODIES = tuple(f"panda0_link{i}" for i in range(8)) + ("panda0_leftfinger", "panda0_rightfinger")
FINGER_OPEN = 0.04
"""Finger joint travel when fully open (each finger; metres)."""
ARM_GAINS = (3000.0,) * 4 + (1000.0,) * 3
"""Position-servo gains of joints 1-7 (N m / rad). The asset's 870 / 120 lag so far that the arm
falls under PerAct's 0.1 rad/s stop threshold 3-5 mm short of its target; these settle within 1 mm
of it as the threshold is crossed, inside the asset's torque limits (87 / 12 N m)."""
FINGER_DAMPING = 20.0
FINGER_ARMATURE = 0.1
"""Finger joint damping and armature (the asset's 100 and 5 take about 0.3 s to close a grasp;
these close it within two control steps, inside the keyframe dwell)."""
GRIPPER_OPEN_THRESHOLD = 0.95
"""RLBench's rule: the gripper counts as open when the first finger is over 95% open."""
TCP_OFFSET = 0.2529
"""The fingertip centre along link 7's z axis (the fingers are scaled 1.75x in the asset)."""

HOME_QPOS = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 0.0, 0.0])
"""Franka's "ready" pose in this model's joint values (joints 6, 7 are offset by pi/2, pi/4)."""

CAMERAS = ("front", "left_shoulder", "right_shoulder", "wrist")
IMAGE_SIZE = (128, 128)
CAMERA_POSES = {
    "front": ((1.35, 0.0, 1.58), (-0.906, 0.0, -0.423), 40.0),
    "left_shoulder": ((-0.175, 0.20, 1.98), (0.42, -0.07, -0.91), 40.0),
    "right_shoulder": ((-0.175, -0.20, 1.98), (0.42, 0.07, -0.91), 40.0),
}
"""RLBench's fixed cameras as its observations record them (docs/panda.md, Scene): position, optical
axis, fovy (degrees)."""
WRIST_CAMERA = ((0.0, -0.06, 0.11), 60.0)
"""The wrist camera on link 7: position in link 7's frame (beside the hand), fovy (degrees)."""

MAX_KEYFRAMES = 25
"""Keyframe steps per episode (RVT's evaluation limit; also L of the ``low_dim_state`` time channel)."""
EPISODE_DURATION_S = 60.0
"""Time limit of the continuous environment (a scripted demo takes 5-30 s)."""

VARIATIONS = {
    "open_drawer": 3,
    "slide_block_to_color_target": 4,
    "push_buttons": 50,
    "stack_blocks": 60,
    "close_jar": 20,
    "meat_off_grill": 2,
    "turn_tap": 2,
    "insert_onto_square_peg": 20,
    "reach_and_drag": 20,
    "light_bulb_in": 20,
    "stack_cups": 20,
}
"""The tasks and their variation counts (RLBench's)."""
TASKS = tuple(VARIATIONS)
SUCCESS = {
    "open_drawer": "the named drawer's slide joint moved over 0.15 m (RLBench's JointCondition)",
    "slide_block_to_color_target": "the block's centre inside the named colour's target square",
    "push_buttons": "the named buttons pressed in the given order (each over 1 mm, the PerAct/RVT fork's)",
    "stack_blocks": "a stack of at least N target-colour blocks on the marker (each resting on the level "
    "below, within half a block of it), and nothing grasped",
    "close_jar": "the lid's centre within 5 cm above the target jar's top and 2 cm of its axis, "
    "and nothing grasped",
    "meat_off_grill": "the named meat in the side region, and nothing grasped",
    "turn_tap": "the named handle's hinge turned over 1.57 rad either way (RLBench's JointCondition)",
    "insert_onto_square_peg": "the square ring around the target-colour peg, in its lower half, and released",
    "reach_and_drag": "the cube's centre over the named colour's target square, on the table",
    "light_bulb_in": "the named holder's bulb seated in the lamp's socket, and nothing grasped",
    "stack_cups": "the two other cups inside the named colour's cup, and nothing grasped",
}
"""Each task's success condition in words (for the README's table and the suite's stages)."""
