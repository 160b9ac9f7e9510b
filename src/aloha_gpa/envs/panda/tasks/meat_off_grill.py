"""meat_off_grill: take the chicken or the steak off a grill and put it down beside it.

RLBench's ``meat_off_grill`` (2 variations: chicken, steak). Success, as RLBench's: the named
meat lies in the side region, and nothing is grasped. The grill is a box with two bars; the
chicken a capsule, the steak a flat box.

The layout (grill, meats and side region) turns as RLBench's: ``meat_off_grill`` keeps
``Task.base_rotation_bounds``, which turn the whole task uniformly within +-180 deg about z. Here
it turns about ``PIVOT``, midway between the farther meat and the side region, placed per episode
in ``PIVOT_X`` x ``PIVOT_Y``: every grasp and place then stays within 15 cm of a point 45-61 cm
from the robot's base, which the top-down hand reaches at every turn (the range has 2 cm to spare
on each side), and the grill and the region stay inside RVT's cube. The grasp's yaw is folded mod
pi towards the wrist's middle (:func:`_wrist_yaw`), so joint 7 never nears its limits.
"""

from __future__ import annotations

import mujoco
import numpy as np

from aloha_gpa.envs.panda.constants import TABLE_TOP_Z
from aloha_gpa.envs.panda.motion import Waypoint
from aloha_gpa.envs.panda.objects import (
    BOX,
    CAPSULE,
    add_table_mark,
    bearing_from_base,
    half_turn_nearest,
    place_body,
    place_free_body,
    rotate_z,
)
from aloha_gpa.envs.panda.physics import PandaPhysics
from aloha_gpa.envs.panda.task import TaskDefinition, top_down_quaternion

MEATS = ("chicken", "steak")
GRILL_HALF = (0.12, 0.09, 0.04)
GRILL_TOP = TABLE_TOP_Z + 2 * GRILL_HALF[2]
MEAT_OFFSETS = {"chicken": np.array([0.0, 0.045, 0.0]), "steak": np.array([0.0, -0.045, 0.0])}
SIDE_OFFSET = np.array([0.0, -0.25, 0.0])
"""The side region's centre relative to the grill, in the grill's frame."""
SIDE_HALF = (0.09, 0.07)
PIVOT = (MEAT_OFFSETS["chicken"] + SIDE_OFFSET) / 2
"""The layout's pivot relative to the grill, in the grill's frame: midway between the farther meat
(the chicken) and the side region's centre, which keeps every grasp and place within 15 cm of it."""
PIVOT_X, PIVOT_Y, MAX_YAW = (0.15, 0.3), (-0.08, 0.08), np.pi
"""The pivot's place (x, y ranges, m) and the layout's turn about it (rad), drawn per episode."""
CHICKEN_RADIUS, CHICKEN_HALF_LENGTH = 0.018, 0.035
STEAK_HALF = (0.04, 0.028, 0.012)


class MeatOffGrill(TaskDefinition):
    name = "meat_off_grill"
    variation_count = 2
    success_variant = "RLBench's: the meat inside the side region's sensor, and NothingGrasped"

    def add_objects(self, spec: mujoco.MjSpec) -> None:
        grill = spec.worldbody.add_body(name="grill", pos=[0.25, 0.0, TABLE_TOP_Z])
        grill.add_geom(
            name="grill_base",
            type=BOX,
            size=list(GRILL_HALF),
            pos=[0, 0, GRILL_HALF[2]],
            rgba=[0.15] * 3 + [1],
        )
        for side in (-1, 1):
            grill.add_geom(
                name=f"grill_bar{side}",
                type=BOX,
                size=[0.005, GRILL_HALF[1], 0.01],
                pos=[side * (GRILL_HALF[0] - 0.005), 0, 2 * GRILL_HALF[2] + 0.01],
                rgba=[0.4] * 3 + [1],
            )
        add_table_mark(spec, "grill_side", "grill_side_mark", SIDE_HALF, (0.9, 0.9, 0.85, 1))
        chicken = spec.worldbody.add_body(name="chicken", pos=[0, 0, GRILL_TOP + CHICKEN_RADIUS])
        chicken.add_freejoint(name="chicken_joint")
        chicken.add_geom(
            name="chicken",
            type=CAPSULE,
            size=[CHICKEN_RADIUS, CHICKEN_HALF_LENGTH, 0],
            quat=[np.cos(np.pi / 4), 0, np.sin(np.pi / 4), 0],
            mass=0.1,
            rgba=[0.85, 0.65, 0.4, 1],
        )
        steak = spec.worldbody.add_body(name="steak", pos=[0, 0, GRILL_TOP + STEAK_HALF[2]])
        steak.add_freejoint(name="steak_joint")
        steak.add_geom(name="steak", type=BOX, size=list(STEAK_HALF), mass=0.1, rgba=[0.55, 0.15, 0.1, 1])

    def initialize(self, physics: PandaPhysics, random: np.random.RandomState, variation: int) -> None:
        self.meat = MEATS[variation]
        pivot = np.array([random.uniform(*PIVOT_X), random.uniform(*PIVOT_Y), TABLE_TOP_Z])
        self.yaw = random.uniform(-MAX_YAW, MAX_YAW)
        centre = pivot - rotate_z(PIVOT, self.yaw)
        place_body(physics, "grill", centre, self.yaw)
        self.side_centre = centre + rotate_z(SIDE_OFFSET, self.yaw)
        place_body(physics, "grill_side", self.side_centre, self.yaw)
        heights = {"chicken": CHICKEN_RADIUS, "steak": STEAK_HALF[2]}
        for meat in MEATS:
            position = centre + rotate_z(MEAT_OFFSETS[meat], self.yaw)
            position[2] = GRILL_TOP + heights[meat] + 0.001
            place_free_body(physics, meat, position, self.yaw)

    def descriptions(self, variation: int) -> tuple[str, ...]:
        meat = MEATS[variation]
        return (
            f"take the {meat} off the grill",
            f"pick up the {meat} and place it next to the grill",
            f"remove the {meat} from the grill and set it down to the side",
        )

    def success(self, physics: PandaPhysics) -> bool:
        offset = rotate_z(physics.body_position(self.meat) - self.side_centre, -self.yaw)
        inside = abs(offset[0]) < SIDE_HALF[0] and abs(offset[1]) < SIDE_HALF[1] and offset[2] < 0.05
        return bool(inside and physics.nothing_grasped())

    def waypoints(self, physics: PandaPhysics) -> list[Waypoint]:
        meat = physics.body_position(self.meat)
        grasp_quat = top_down_quaternion(_wrist_yaw(self.yaw, (meat + self.side_centre) / 2))
        place = self.side_centre + np.array([0.0, 0.0, meat[2] - TABLE_TOP_Z + 0.01])
        above = np.array([0.0, 0.0, 0.12])
        return [
            Waypoint(meat + above, grasp_quat, True, False),
            Waypoint(meat, grasp_quat, False, True),
            Waypoint(meat + above, grasp_quat, False, True),
            Waypoint(place + above, grasp_quat, False, False),
            Waypoint(place, grasp_quat, True, True),
            Waypoint(place + above, grasp_quat, True, True),
        ]


def _wrist_yaw(yaw: float, middle: np.ndarray) -> float:
    """The top-down yaw equal to ``yaw`` mod pi (the fingers close across the grill's y either way:
    the gripper and both meats are symmetric) nearest the bearing of ``middle`` from the base.

    For a top-down hand joint 7 is about the bearing minus the yaw, so this keeps it within
    +-pi/2 of its middle, far from its +-2.9 rad limits, from the grasp to the place.
    """
    return half_turn_nearest(yaw, bearing_from_base(middle))
