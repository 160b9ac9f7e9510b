"""open_drawer: pull the bottom, middle or top drawer of a cabinet open by its handle.

RLBench's ``open_drawer`` (3 variations: bottom, middle, top). Success, as RLBench's
``JointCondition``: the named drawer's slide joint moved over 0.15 m. The cabinet is a fixed box
shell on a tall plinth with three drawers on slide joints (0 .. 0.25 m, damped so they stay where
pulled; no friction loss, whose stick-slip would stall the pull into false stops for PerAct's
heuristic), each with a round bar handle on two standoffs, facing the robot. The descriptions are
the PerAct fork's ("open the bottom drawer"; master: "open bottom drawer").

Placement: the handles' horizontal distance from the robot base's axis is drawn uniformly in
``REACH_RANGE`` and their bearing from it in +-``BEARING_RANGE``; the cabinet's yaw, independent of
both, uniformly in +-``YAW_RANGE`` = +-pi/8 (22.5 deg): RLBench's ``base_rotation_bounds`` in both
forks (stepjam master and the PerAct fork), which its ``SpawnBoundary`` samples uniformly.

The grasp: the TCP points into the cabinet along its yaw, pitched down by the drawer's
``GRASP_PITCH``, the fingers closing across the bar in the vertical plane of the approach; the
pre-grasp is 6 cm back along the approach, the pull 0.2 m straight out along the slide. A
horizontal hand pointing away from the Panda's shoulder is out of reach here: joint 6 cannot bend
the hand up far enough past the forearm's line (the asset's 1.75x fingers put the TCP 0.25 m past
link 7). With the handles 0.13 - 0.37 m above the table, the IK path failed at every yaw within
about +-7.5 deg of half the handles' bearing, with either finger on top. Pitching the hand down
lifts that limit, the less the higher the handle (measured over a wider placement range than
drawn: 35 deg needed at 0.37 m, 20 deg at 0.46 m). The pitch is bounded above by the hand, 0.2 m
wide along the finger axis: pitched, its back rises towards the handle of the drawer above (with
0.12 m bays it clears it by 13 mm at 25 deg, 3 mm at 30 deg). So the plinth raises the handles
to 0.46, 0.58 and 0.70 m above the table (the cabinet's top at 0.765 m, inside RVT's cube) and the
pitches are 25, 20 and 15 deg, 5 to 10 deg more than needed; the bar stands 5 cm off its drawer's
front so that the pitched hand's top finger clears the front (by 13 mm). Which finger is on top
(``FINGER_UP``) picks the wrist's branch; either one reaches every placement drawn, so it is fixed.
"""

from __future__ import annotations

import mujoco
import numpy as np

from aloha_gpa.envs.panda.constants import BASE_POSITION, TABLE_TOP_Z
from aloha_gpa.envs.panda.motion import Waypoint
from aloha_gpa.envs.panda.objects import BOX, CYLINDER, place_body, rotate_z
from aloha_gpa.envs.panda.physics import PandaPhysics
from aloha_gpa.envs.panda.task import TaskDefinition

DRAWERS = ("bottom", "middle", "top")
CABINET_HALF = (0.1, 0.16)
"""Cabinet half depth (x, its front at -x faces the robot) and half width (y)."""
PLINTH_HEIGHT = 0.405
"""m: puts the bottom handle 0.46 m above the table, high enough for a 25 deg pitch."""
BAY_PITCH = 0.12
"""Bay i spans ``PLINTH_HEIGHT + [i, i + 1] * BAY_PITCH`` above the table; shelves 1 cm thick."""
DRAWER_BASE = PLINTH_HEIGHT + BAY_PITCH / 2 - 0.005
"""Drawer i's centre (and its handle's) is ``DRAWER_BASE + i * BAY_PITCH`` above the table."""
CABINET_HEIGHT = PLINTH_HEIGHT + 3 * BAY_PITCH
DRAWER_TRAVEL = 0.25
OPEN_THRESHOLD = 0.15
"""m: RLBench's JointCondition on the drawer joint."""
HANDLE_OFFSET = 0.05
"""The handle bar's axis in front of the drawer front: the pitched hand's top finger clears it."""
HANDLE_RADIUS = 0.012
HANDLE_HALF_LENGTH = 0.05
HANDLE_X = -CABINET_HALF[0] - HANDLE_OFFSET
"""The handle bar's x in the cabinet frame."""
REACH_RANGE = (0.63, 0.67)
"""Horizontal distance from the robot base's axis to the handles: the pulled-out handle (0.2 m
nearer) stays in reach, and the turned cabinet inside the cube."""
BEARING_RANGE = 0.25
"""rad: the handles' bearing from the base is drawn in +-this."""
YAW_RANGE = np.pi / 8
"""rad: the cabinet's yaw is drawn uniformly in +-this (RLBench's base_rotation_bounds)."""
GRASP_PITCH = np.deg2rad((25.0, 20.0, 15.0))
"""rad: the hand's downward pitch at the bottom, middle and top handle."""
FINGER_UP = 1.0
"""The TCP's y axis (the finger axis) is this sign times the pitched hand's up direction."""
PRE_GRASP = 0.06
"""m: the pre-grasp is this far back from the grasp along the approach."""
GRASP_DEPTH = 0.01
"""m: the TCP goes this far past the bar's axis, so the bar sits deep between the finger pads."""
PULL = 0.2
FRAME_RGBA = (0.82, 0.8, 0.76, 1.0)
FRONT_RGBA = (0.72, 0.68, 0.62, 1.0)
HANDLE_RGBA = (0.35, 0.35, 0.38, 1.0)


def _add_drawer(cabinet: mujoco.MjsBody, name: str, height: float) -> None:
    """One drawer: a front, a tray (bottom, sides, back) and a bar handle, on a damped slide joint."""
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
        "front": ([0.0075, 0.145, BAY_PITCH / 2 - 0.008], [front_x, 0.0, 0.0], FRONT_RGBA),
        "tray_bottom": ([0.085, 0.14, 0.004], [0.0, 0.0, -0.045], FRAME_RGBA),
        "tray_left": ([0.085, 0.004, 0.03], [0.0, 0.136, -0.02], FRAME_RGBA),
        "tray_right": ([0.085, 0.004, 0.03], [0.0, -0.136, -0.02], FRAME_RGBA),
        "tray_back": ([0.004, 0.14, 0.03], [0.081, 0.0, -0.02], FRAME_RGBA),
    }
    for part, (size, pos, rgba) in parts.items():
        drawer.add_geom(
            name=f"drawer_{name}_{part}", type=BOX, size=size, pos=pos, rgba=list(rgba), mass=0.08
        )
    drawer.add_geom(
        name=f"drawer_{name}_handle",
        type=CYLINDER,
        size=[HANDLE_RADIUS, HANDLE_HALF_LENGTH, 0.0],
        pos=[HANDLE_X, 0.0, 0.0],
        quat=[np.sqrt(0.5), np.sqrt(0.5), 0.0, 0.0],  # its axis along y
        rgba=list(HANDLE_RGBA),
        mass=0.08,
    )
    for side in (-1, 1):
        drawer.add_geom(
            name=f"drawer_{name}_standoff{side}",
            type=BOX,
            size=[HANDLE_OFFSET / 2, 0.006, 0.006],
            pos=[-CABINET_HALF[0] - HANDLE_OFFSET / 2, side * 0.045, 0.0],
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


def _pitched_grasp(yaw: float, pitch: float) -> tuple[np.ndarray, np.ndarray]:
    """The TCP quaternion (wxyz) pointing along ``yaw`` pitched down by ``pitch``, its finger axis
    (TCP y) ``FINGER_UP`` times the hand's up direction; and the approach direction (3,)."""
    approach = np.array([np.cos(yaw) * np.cos(pitch), np.sin(yaw) * np.cos(pitch), -np.sin(pitch)])
    up = np.array([np.cos(yaw) * np.sin(pitch), np.sin(yaw) * np.sin(pitch), np.cos(pitch)])
    fingers = FINGER_UP * up
    matrix = np.column_stack([np.cross(fingers, approach), fingers, approach])
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, matrix.flatten())
    return quat, approach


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
        bearing = random.uniform(-BEARING_RANGE, BEARING_RANGE)
        self.place(physics, reach, bearing, random.uniform(-YAW_RANGE, YAW_RANGE))
        for drawer in DRAWERS:
            joint = physics.model.ptr.joint(f"drawer_{drawer}_joint")
            physics.data.qpos[joint.qposadr[0]] = 0.0
            physics.data.qvel[joint.dofadr[0]] = 0.0

    def place(self, physics: PandaPhysics, reach: float, bearing: float, yaw: float) -> None:
        """Put the cabinet's handles ``reach`` from the base's axis at ``bearing``, turned by ``yaw``."""
        self.reach, self.bearing, self.yaw = reach, bearing, yaw
        handle = np.array(BASE_POSITION) + reach * np.array([np.cos(bearing), np.sin(bearing), 0.0])
        centre = handle - rotate_z(np.array([HANDLE_X, 0.0, 0.0]), yaw)
        centre[2] = TABLE_TOP_Z
        place_body(physics, "cabinet", centre, yaw)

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
        quat, approach = _pitched_grasp(self.yaw, GRASP_PITCH[DRAWERS.index(self.drawer)])
        handle = physics.data.ptr.geom(f"drawer_{self.drawer}_handle").xpos + GRASP_DEPTH * approach
        slide = np.array([np.cos(self.yaw), np.sin(self.yaw), 0.0])
        return [
            Waypoint(handle - PRE_GRASP * approach, quat, True, False),
            Waypoint(handle, quat, False, True),
            Waypoint(handle - PULL * slide, quat, False, True),
        ]
