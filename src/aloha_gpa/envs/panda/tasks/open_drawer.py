"""open_drawer: pull the bottom, middle or top drawer of a cabinet open by its handle.

RLBench's ``open_drawer`` (3 variations: bottom, middle, top). Success, as RLBench's
``JointCondition``: the named drawer's slide joint moved over 0.15 m. The cabinet is a fixed box
shell on a plinth with three drawers on slide joints (0 .. 0.25 m, damped so they stay where
pulled; no friction loss, whose stick-slip would stall the pull into false stops for PerAct's
heuristic), each with a horizontal bar handle on two standoffs, facing the robot. Its place and yaw
(the PerAct fork's base rotation, +-22.5 deg; stepjam master's is +-45 deg) are drawn per episode;
the descriptions are the PerAct fork's ("open the bottom drawer"; master: "open bottom drawer").

The hand grasps a handle from the robot side, the TCP pointing into the cabinet and the fingers
closing vertically on the bar. A horizontal hand pointing straight away from the Panda's shoulder
at these heights and distances is out of reach or only reached at joint limits (joint 6 cannot
bend the hand up past the forearm's line by more than ~31 deg), and the IK path from the home pose
fails in a band of yaws around it (measured: about +-0.25 rad around half the handles' bearing
from the base). So the cabinet's yaw is drawn at least ``MIN_TURN`` away from that centre, and the
finger on top is chosen by the side of the band the yaw is on.
"""

from __future__ import annotations

import mujoco
import numpy as np

from aloha_gpa.envs.panda.constants import BASE_POSITION, TABLE_TOP_Z
from aloha_gpa.envs.panda.motion import Waypoint
from aloha_gpa.envs.panda.objects import BOX, place_body, rotate_z
from aloha_gpa.envs.panda.physics import PandaPhysics
from aloha_gpa.envs.panda.task import TaskDefinition

DRAWERS = ("bottom", "middle", "top")
CABINET_HALF = (0.1, 0.16)
"""Cabinet half depth (x, its front at -x faces the robot) and half width (y)."""
PLINTH_HEIGHT = 0.075
BAY_PITCH = 0.12
"""Drawer i's centre is ``DRAWER_BASE + i * BAY_PITCH`` above the table; shelves 1 cm thick between."""
DRAWER_BASE = 0.13
CABINET_HEIGHT = PLINTH_HEIGHT + 3 * BAY_PITCH
DRAWER_TRAVEL = 0.25
OPEN_THRESHOLD = 0.15
"""m: RLBench's JointCondition on the drawer joint."""
HANDLE_OFFSET = 0.035
"""The handle bar's centre in front of the drawer front (its standoffs are 2 cm long)."""
HANDLE_HALF = (0.015, 0.05, 0.015)
HANDLE_X = -CABINET_HALF[0] - HANDLE_OFFSET
"""The handle bar's x in the cabinet frame."""
REACH_RANGE = (0.68, 0.72)
"""Horizontal distance from the robot base's axis to the handles: far enough that the pulled-out
handle stays reachable with a horizontal hand, near enough that the cabinet stays inside the cube."""
BEARING_RANGE = 0.25
"""rad: the handles' bearing from the base is drawn in +-this."""
YAW_RANGE = np.pi / 8
MIN_TURN = 0.28
"""rad: the least angle between the cabinet's yaw and half the base -> handle bearing."""
PRE_GRASP = 0.06
GRASP_DEPTH = 0.01
"""m: the TCP goes this far past the bar's centre, so the bar sits deep between the finger pads."""
PULL = 0.2
FRAME_RGBA = (0.82, 0.8, 0.76, 1.0)
FRONT_RGBA = (0.72, 0.68, 0.62, 1.0)
HANDLE_RGBA = (0.35, 0.35, 0.38, 1.0)


def _add_drawer(cabinet: mujoco.MjsBody, name: str, height: float) -> None:
    """One drawer: a front, a tray (bottom, sides, back) and a handle, on a damped slide joint."""
    drawer = cabinet.add_body(name=f"drawer_{name}", pos=[0.0, 0.0, height])
    drawer.add_joint(
        name=f"drawer_{name}_joint",
        type=mujoco.mjtJoint.mjJNT_SLIDE,
        axis=[-1.0, 0.0, 0.0],
        range=[0.0, DRAWER_TRAVEL],
        damping=3.0,
        armature=0.01,
    )
    front_x = -CABINET_HALF[0] + 0.0075
    parts = {
        "front": ([0.0075, 0.145, 0.052], [front_x, 0.0, 0.0], FRONT_RGBA),
        "tray_bottom": ([0.085, 0.14, 0.004], [0.0, 0.0, -0.045], FRAME_RGBA),
        "tray_left": ([0.085, 0.004, 0.03], [0.0, 0.136, -0.02], FRAME_RGBA),
        "tray_right": ([0.085, 0.004, 0.03], [0.0, -0.136, -0.02], FRAME_RGBA),
        "tray_back": ([0.004, 0.14, 0.03], [0.081, 0.0, -0.02], FRAME_RGBA),
        "handle": (list(HANDLE_HALF), [HANDLE_X, 0.0, 0.0], HANDLE_RGBA),
    }
    for part, (size, pos, rgba) in parts.items():
        drawer.add_geom(
            name=f"drawer_{name}_{part}", type=BOX, size=size, pos=pos, rgba=list(rgba), mass=0.08
        )
    for side in (-1, 1):
        drawer.add_geom(
            name=f"drawer_{name}_standoff{side}",
            type=BOX,
            size=[0.015, 0.006, 0.006],
            pos=[-CABINET_HALF[0] - 0.015, side * 0.045, 0.0],
            rgba=list(HANDLE_RGBA),
            mass=0.01,
        )


def _add_shell(cabinet: mujoco.MjsBody) -> None:
    """The fixed shell: plinth, back, two sides, shelves between the bays and the top."""
    depth, width = CABINET_HALF
    half_height = CABINET_HEIGHT / 2
    panels = {
        "plinth": ([depth, width, PLINTH_HEIGHT / 2], [0.0, 0.0, PLINTH_HEIGHT / 2]),
        "back": ([0.005, width, half_height], [depth - 0.005, 0.0, half_height]),
        "left": ([depth, 0.005, half_height], [0.0, width - 0.005, half_height]),
        "right": ([depth, 0.005, half_height], [0.0, -(width - 0.005), half_height]),
    }
    for shelf in range(1, 4):
        height = PLINTH_HEIGHT + shelf * BAY_PITCH - 0.005
        panels[f"shelf{shelf}"] = ([depth, width, 0.005], [0.0, 0.0, height])
    for panel, (size, pos) in panels.items():
        cabinet.add_geom(name=f"cabinet_{panel}", type=BOX, size=size, pos=pos, rgba=list(FRAME_RGBA))


def _horizontal_grasp(yaw: float, finger_up: float) -> np.ndarray:
    """The TCP pointing horizontally along ``yaw``, its finger axis (TCP y) along ``finger_up`` * world z."""
    approach = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    fingers = np.array([0.0, 0.0, finger_up])
    matrix = np.column_stack([np.cross(fingers, approach), fingers, approach])
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, matrix.flatten())
    return quat


class OpenDrawer(TaskDefinition):
    name = "open_drawer"
    variation_count = 3
    success_variant = "RLBench's (both forks): JointCondition(drawer joint, 0.15 m)"

    def add_objects(self, spec: mujoco.MjSpec) -> None:
        cabinet = spec.worldbody.add_body(name="cabinet", pos=[0.4, 0.0, TABLE_TOP_Z])
        _add_shell(cabinet)
        for index, drawer in enumerate(DRAWERS):
            _add_drawer(cabinet, drawer, DRAWER_BASE + index * BAY_PITCH)

    def initialize(self, physics: PandaPhysics, random: np.random.RandomState, variation: int) -> None:
        self.drawer = DRAWERS[variation]
        reach = random.uniform(*REACH_RANGE)
        self.bearing = random.uniform(-BEARING_RANGE, BEARING_RANGE)
        self.yaw = _yaw_outside(random, self.bearing / 2)
        handle = np.array(BASE_POSITION) + reach * np.array([np.cos(self.bearing), np.sin(self.bearing), 0.0])
        centre = handle - rotate_z(np.array([HANDLE_X, 0.0, 0.0]), self.yaw)
        centre[2] = TABLE_TOP_Z
        place_body(physics, "cabinet", centre, self.yaw)
        for drawer in DRAWERS:
            joint = physics.model.ptr.joint(f"drawer_{drawer}_joint")
            physics.data.qpos[joint.qposadr[0]] = 0.0
            physics.data.qvel[joint.dofadr[0]] = 0.0

    def descriptions(self, variation: int) -> tuple[str, ...]:
        drawer = DRAWERS[variation]
        return (
            f"open the {drawer} drawer",
            f"grip the {drawer} handle and pull the {drawer} drawer open",
            f"slide the {drawer} drawer open",
        )

    def success(self, physics: PandaPhysics) -> bool:
        return physics.joint_value(f"drawer_{self.drawer}_joint") > OPEN_THRESHOLD

    def waypoints(self, physics: PandaPhysics) -> list[Waypoint]:
        approach = np.array([np.cos(self.yaw), np.sin(self.yaw), 0.0])
        handle = physics.data.ptr.geom(f"drawer_{self.drawer}_handle").xpos + GRASP_DEPTH * approach
        # which finger is on top decides the wrist's branch; each side of the band needs its own
        finger_up = 1.0 if self.yaw < self.bearing / 2 else -1.0
        quat = _horizontal_grasp(self.yaw, finger_up)
        return [
            Waypoint(handle - PRE_GRASP * approach, quat, True, False),
            Waypoint(handle, quat, False, True),
            Waypoint(handle - PULL * approach, quat, False, True),
        ]


def _yaw_outside(random: np.random.RandomState, centre: float) -> float:
    """A yaw uniform in +-``YAW_RANGE`` outside ``centre`` +- ``MIN_TURN``."""
    below = max(0.0, centre - MIN_TURN + YAW_RANGE)
    above = max(0.0, YAW_RANGE - centre - MIN_TURN)
    draw = random.uniform(0.0, below + above)
    return float(-YAW_RANGE + draw if draw < below else centre + MIN_TURN + (draw - below))
