"""Every name and number of the ALOHA suite, spelled once (plain values: no simulator import).

Values follow ACT's ``constants.py`` and the scene files shipped by ``gym_aloha`` so that episodes
recorded here line up with the original benchmark (DESIGN section 4).
"""

from __future__ import annotations

TASKS = ("transfer_cube", "insertion")
"""The ALOHA tasks (one Task file each)."""
MODES = ("joint", "ee")
"""Control modes: joint-space position targets (the default) or end-effector (mocap) poses."""

ARMS = ("left", "right")
"""Arm order used in every 14-D vector: the left arm comes first."""

ARM_JOINTS = ("waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate")
"""The six revolute joints of one ViperX 300s arm, in actuator order."""

FINGER_JOINTS = ("left_finger", "right_finger")
"""The two slide joints of one gripper; the right finger mirrors the left (``-q``)."""

JOINT_NAMES = tuple(f"{arm}_{joint}" for arm in ARMS for joint in (*ARM_JOINTS, "gripper"))
"""Names of the 14 entries of ``qpos``, ``qvel`` and the joint-space action."""

STATE_SIZE = len(JOINT_NAMES)
"""Width of ``qpos`` and ``qvel`` (both modes): per arm 6 joints + the normalised gripper."""
ACTION_SIZES = {"joint": STATE_SIZE, "ee": 2 * (3 + 4 + 1)}
"""Width of an action per mode: joint targets (14), or per arm mocap xyz + wxyz + gripper (16)."""
GRIPPER_COLUMNS = {"left": len(ARM_JOINTS), "right": 2 * len(ARM_JOINTS) + 1}
"""Column of each arm's normalised gripper in a 14-D qpos / joint action."""

START_ARM_POSE = (0.0, -0.96, 1.16, 0.0, -0.3, 0.0, 0.02239, -0.02239)
"""Reset pose of one arm: six joint angles then the two finger positions (metres)."""

GRIPPER_POSITION_OPEN = 0.05800
"""Finger position (m) that the normalised gripper value 1 maps to."""
GRIPPER_POSITION_CLOSE = 0.01844
"""Finger position (m) that the normalised gripper value 0 maps to."""

MOCAP_START_POSE = {
    "left": ((-0.31718881, 0.5, 0.29525084), (1.0, 0.0, 0.0, 0.0)),
    "right": ((0.31718881, 0.49999888, 0.29525084), (1.0, 0.0, 0.0, 0.0)),
}
"""Mocap (position, quaternion wxyz) per arm at reset in the end-effector scenes (ACT's values)."""

PHYSICS_TIMESTEP = 0.002
"""MuJoCo integration step (s) of both scenes."""
CONTROL_RATES = (50, 100)
"""Supported control rates (Hz): 10 or 5 physics steps per control step; 50 is the default."""
EPISODE_DURATION_S = 8.0
"""Episode length in seconds: 400 steps at 50 Hz, 800 at 100 Hz."""
STRICT_HOLD_S = 0.2
"""How long (s) the strict-success condition must hold: 10 steps at 50 Hz, 20 at 100 Hz."""

CAMERAS = ("top", "angle", "front_close", "left_pillar", "right_pillar", "left_wrist", "right_wrist")
"""Every camera in the scenes."""
DEFAULT_CAMERAS = ("top",)
"""The camera ACT trains on."""
DEFAULT_IMAGE_SIZE = (480, 640)
"""(height, width) of ACT's camera images."""

MAX_STAGE = 4
"""The last reward stage of both tasks; reaching it is (ACT's) success."""

TABLE_GEOM = "table"
EE_WORKSPACE_HEIGHT = 0.5
"""Height (m) above the table top that bounds end-effector targets (the arms reach about 0.5 m)."""

EE_MAX_SPEED = 1.0
"""Fastest a mocap target moves (m/s). ACT's scripts move under 0.3 m/s; a larger jump is split
over steps so an arbitrary action cannot tear the stiff weld of the act2023 profile apart."""
EE_MAX_ANGULAR_SPEED = 3.14159
"""Fastest a mocap target turns (rad/s); ACT's scripts turn under 1 rad/s."""

TRANSFER_CUBE_RANGES = {"box": ((0.0, 0.2), (0.4, 0.6), (0.05, 0.05))}
"""Cube position ranges (x, y, z) at reset, drawn uniformly; orientation is the identity."""
INSERTION_RANGES = {
    "peg": ((0.1, 0.2), (0.4, 0.6), (0.05, 0.05)),
    "socket": ((-0.2, -0.1), (0.4, 0.6), (0.05, 0.05)),
}
"""Peg and socket position ranges (x, y, z) at reset, drawn in this order; identity orientation."""


def finger_geom(arm: str, finger: str) -> str:
    """Name of a finger's collision geom, e.g. ``vx300s_left/10_left_gripper_finger``."""
    return f"vx300s_{arm}/10_{finger}_gripper_finger"


def gripper_body(arm: str) -> str:
    """Name of the body the end-effector mocap is welded to."""
    return f"vx300s_{arm}/gripper_link"


def joint_name(arm: str, joint: str) -> str:
    """MJCF name of one arm joint, e.g. ``vx300s_left/waist``."""
    return f"vx300s_{arm}/{joint}"


def normalize_gripper_position(position: float) -> float:
    """Finger position (m) -> normalised gripper value (0 closed, 1 open)."""
    return (position - GRIPPER_POSITION_CLOSE) / (GRIPPER_POSITION_OPEN - GRIPPER_POSITION_CLOSE)


def unnormalize_gripper_position(value: float) -> float:
    """Normalised gripper value (0 closed, 1 open) -> finger position (m)."""
    return value * (GRIPPER_POSITION_OPEN - GRIPPER_POSITION_CLOSE) + GRIPPER_POSITION_CLOSE


def normalize_gripper_velocity(velocity: float) -> float:
    """Finger velocity (m/s) -> normalised gripper velocity, ACT's convention."""
    return velocity / (GRIPPER_POSITION_OPEN - GRIPPER_POSITION_CLOSE)


SCENE_FILES = {
    ("transfer_cube", "joint"): "bimanual_viperx_transfer_cube.xml",
    ("transfer_cube", "ee"): "bimanual_viperx_end_effector_transfer_cube.xml",
    ("insertion", "joint"): "bimanual_viperx_insertion.xml",
    ("insertion", "ee"): "bimanual_viperx_end_effector_insertion.xml",
}
"""Scene XML per (task, mode), loaded from the installed ``gym_aloha`` package's assets."""
