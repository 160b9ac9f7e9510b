"""turn_tap: grasp the left or the right lever of a tap and turn it by over a quarter turn.

RLBench's ``turn_tap`` (2 variations: left, right). Success, as RLBench's ``JointCondition``: the
named handle's hinge turned more than 1.57 rad from where it started (either way). The tap is a
fixed base with a spout and two lever handles on vertical hinges, damped so they stay where
turned (no friction loss: its stick-slip under the turning hand stalls the arm at the control
steps, which PerAct's heuristic reads as stops). The tap's place is drawn per episode and its yaw
uniformly in +-180 deg, as RLBench's default base rotation (the task does not narrow it). So, as in
RLBench, "left" and "right" name the tap's own handles (left: +y in the tap's frame, the robot's
left when the tap faces it), which can end up on the robot's right.

The script grasps the lever from above, turns the hand about the hinge axis through 105 deg in
three steps (outwards, away from the spout), releases and lifts. The lever is symmetric under a
half turn of the hand, so the start yaw is the one of the two that centres the sweep of joint 7.
"""

from __future__ import annotations

import mujoco
import numpy as np

from aloha_gpa.envs.panda.constants import TABLE_TOP_Z
from aloha_gpa.envs.panda.motion import Waypoint
from aloha_gpa.envs.panda.objects import BOX, CYLINDER, bearing_from_base, half_turn_nearest, place_body
from aloha_gpa.envs.panda.physics import PandaPhysics
from aloha_gpa.envs.panda.task import TaskDefinition, top_down_quaternion

HANDLES = ("left", "right")
SIDES = {"left": 1.0, "right": -1.0}
"""Each handle's side of the tap (its y sign in the tap frame; left is the robot's left)."""
BASE_HALF = (0.05, 0.16, 0.02)
HANDLE_SPACING = 0.11
"""m: each hinge axis's distance from the tap's centre."""
HINGE_HEIGHT = 2 * BASE_HALF[2]
LEVER_HALF = (0.045, 0.012, 0.008)
LEVER_HEIGHT = 0.032
"""The lever's centre above the hinge body (on top of a 4 cm hub); it points to the tap's -x."""
GRASP_RADIUS = 0.055
"""m: where along the lever (from the hinge axis) the fingers close."""
TURN = np.deg2rad(105.0)
TURN_STEPS = 3
TURNED = 1.57
"""rad: RLBench's JointCondition on the handle's hinge."""
ABOVE = np.array([0.0, 0.0, 0.1])
YAW_RANGE = np.pi
TAP_RGBA = (0.75, 0.75, 0.78, 1.0)
LEVER_RGBA = (0.3, 0.3, 0.33, 1.0)


def _add_handle(tap: mujoco.MjsBody, handle: str) -> None:
    """A lever handle on a hub, on a vertical hinge at its side of the tap."""
    body = tap.add_body(name=f"tap_{handle}", pos=[0.0, SIDES[handle] * HANDLE_SPACING, HINGE_HEIGHT])
    body.add_joint(
        name=f"tap_{handle}_joint",
        type=mujoco.mjtJoint.mjJNT_HINGE,
        axis=[0.0, 0.0, 1.0],
        range=[-2.6, 2.6],
        damping=0.02,
        armature=0.001,
    )
    body.add_geom(
        name=f"tap_{handle}_hub",
        type=CYLINDER,
        size=[0.014, 0.02, 0],
        pos=[0, 0, 0.02],
        rgba=list(TAP_RGBA),
        mass=0.05,
    )
    body.add_geom(
        name=f"tap_{handle}_lever",
        type=BOX,
        size=list(LEVER_HALF),
        pos=[-LEVER_HALF[0], 0, LEVER_HEIGHT],
        rgba=list(LEVER_RGBA),
        mass=0.05,
    )


class TurnTap(TaskDefinition):
    name = "turn_tap"
    variation_count = 2
    success_variant = "RLBench's (both forks): JointCondition(handle hinge, 1.57 rad), either way"

    def add_objects(self, spec: mujoco.MjSpec) -> None:
        tap = spec.worldbody.add_body(name="tap", pos=[0.2, 0.0, TABLE_TOP_Z])
        tap.add_geom(
            name="tap_base", type=BOX, size=list(BASE_HALF), pos=[0, 0, BASE_HALF[2]], rgba=list(TAP_RGBA)
        )
        tap.add_geom(
            name="tap_column",
            type=CYLINDER,
            size=[0.02, 0.045, 0],
            pos=[0, 0, HINGE_HEIGHT + 0.045],
            rgba=list(TAP_RGBA),
        )
        tap.add_geom(
            name="tap_spout",
            type=BOX,
            size=[0.045, 0.012, 0.012],
            pos=[-0.045, 0, HINGE_HEIGHT + 0.078],
            rgba=list(TAP_RGBA),
        )
        for handle in HANDLES:
            _add_handle(tap, handle)

    def initialize(self, physics: PandaPhysics, random: np.random.RandomState, variation: int) -> None:
        self.handle = HANDLES[variation]
        self.joint = f"tap_{self.handle}_joint"
        centre = np.array([random.uniform(0.15, 0.35), random.uniform(-0.15, 0.15), TABLE_TOP_Z])
        self.yaw = random.uniform(-YAW_RANGE, YAW_RANGE)
        place_body(physics, "tap", centre, self.yaw)
        for handle in HANDLES:
            joint = physics.model.ptr.joint(f"tap_{handle}_joint")
            physics.data.qpos[joint.qposadr[0]] = 0.0
            physics.data.qvel[joint.dofadr[0]] = 0.0
        self.start = physics.joint_value(self.joint)  # RLBench's condition keeps the start angle

    def descriptions(self, variation: int) -> tuple[str, ...]:
        handle = HANDLES[variation]
        return (f"turn {handle} tap", f"rotate the {handle} tap", f"grasp the {handle} tap and turn it")

    def success(self, physics: PandaPhysics) -> bool:
        return abs(physics.joint_value(self.joint) - self.start) > TURNED

    def waypoints(self, physics: PandaPhysics) -> list[Waypoint]:
        axis = physics.body_position(f"tap_{self.handle}")
        axis[2] = physics.data.ptr.geom(f"tap_{self.handle}_lever").xpos[2]
        lever = self.yaw + np.pi  # the lever's direction from the axis
        sense = -SIDES[self.handle]  # turn outwards: the left lever clockwise, the right one anticlockwise
        yaw = _start_yaw(axis + GRASP_RADIUS * _direction(lever), lever, sense)
        angles = np.linspace(0.0, sense * TURN, TURN_STEPS + 1)  # the grasp, then the turned poses
        positions = [axis + GRASP_RADIUS * _direction(lever + angle) for angle in angles]
        quats = [top_down_quaternion(yaw + angle) for angle in angles]
        waypoints = [
            Waypoint(positions[0] + ABOVE, quats[0], True, False),
            Waypoint(positions[0], quats[0], False, True),
        ]
        for step in range(1, TURN_STEPS + 1):  # the gripper opens at the last turned pose
            waypoints.append(Waypoint(positions[step], quats[step], step == TURN_STEPS, True))
        waypoints.append(Waypoint(positions[-1] + ABOVE, quats[-1], True, True))
        return waypoints


def _direction(angle: float) -> np.ndarray:
    return np.array([np.cos(angle), np.sin(angle), 0.0])


def _start_yaw(grasp: np.ndarray, lever: float, sense: float) -> float:
    """The grasp yaw (fingers across the lever, so ``lever`` mod pi) that centres joint 7's sweep.

    For a top-down hand, joint 7 is about the grasp's bearing from the base minus the yaw; the sweep
    is centred when the start yaw is the bearing minus half the turn.
    """
    return half_turn_nearest(lever, bearing_from_base(grasp) - sense * TURN / 2)
