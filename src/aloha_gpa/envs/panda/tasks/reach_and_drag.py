"""reach_and_drag: pick up a stick by one end and drag a cube with it onto the coloured target.

RLBench's ``reach_and_drag`` of the PerAct/RVT fork (20 variations: the target's colour, RLBench's
20 colours in their order; three distractor squares coloured ``COLORS[(i + 5, i + 6, i + 7) % 20]``
as the fork's). Success, as its ``DetectedCondition(cube, success0)``: the cube's centre over the
target square, on the table; no ``NothingGrasped`` (the fork registers none, so the stick may stay
in the hand).

Layout frame (x ahead, y left; origin at the cube's start): the target 16 cm nearer the robot than
the cube, the distractors beside it and behind it, and the stick lying across the layout 16 cm
beyond the cube (along y, its grasp end at y = ``GRIP_Y``). The script grasps the stick 3 cm from
its end from above (fingers across it), lifts it over to 3 cm beyond the cube, lowers it to 4 mm
over the table and drags it back, its side face pulling the cube onto the target. RLBench's scene
file cannot be read: the stick (a 30 cm, 2.4 cm square box), cube (4 cm) and squares (9 cm) are
sized here so the Panda's hand holds and drags them; the fork's cube, stick and sensor may differ.

The layout turns as RLBench's: the task keeps ``Task.base_rotation_bounds`` (+-180 deg about z).
Here it turns about ``PIVOT``, the middle of the TCP's positions in the script, placed per episode
in ``PIVOT_X`` x ``PIVOT_Y``, as ``slide_block_to_color_target``: every grasp and drag point stays
within 15 cm of a point 45-61 cm from the robot's base, which the top-down hand reaches at every
turn, and the squares and the stick stay inside RVT's cube. The grasp's yaw is folded mod pi
towards the wrist's middle (the fingers are symmetric).
"""

from __future__ import annotations

import mujoco
import numpy as np

from aloha_gpa.envs.panda.constants import TABLE_TOP_Z
from aloha_gpa.envs.panda.motion import Waypoint
from aloha_gpa.envs.panda.objects import (
    add_free_box,
    add_table_mark,
    bearing_from_base,
    half_turn_nearest,
    place_body,
    place_free_body,
    rotate_z,
)
from aloha_gpa.envs.panda.physics import PandaPhysics
from aloha_gpa.envs.panda.task import COLORS, TaskDefinition, top_down_quaternion

CUBE_HALF = 0.02
CUBE_MASS = 0.1
CUBE_FRICTION = 0.3
"""The cube's sliding friction against everything (its geom's priority sets it): it slides, not tips."""
TARGET_HALF = 0.045
TARGET_OFFSET = np.array([-0.16, 0.0])
"""The target square's centre relative to the cube's start, in the layout frame."""
DISTRACTOR_OFFSETS = (np.array([-0.16, 0.11]), np.array([-0.16, -0.11]), np.array([-0.27, 0.0]))
"""The three distractor squares' centres, layout frame."""
DISTRACTOR_SHIFTS = (5, 6, 7)
"""Distractor ``k`` takes colour ``COLORS[(variation + DISTRACTOR_SHIFTS[k]) % 20]``, as the fork's."""
STICK_HALF = (0.012, 0.15, 0.012)
"""The stick: a box along the layout's y, 30 cm long, 2.4 cm square."""
STICK_MASS = 0.03
STICK_X = 0.16
"""The stick's start: its axis this far beyond the cube (layout x), on the table."""
GRIP_Y = -0.15
"""The grasp point's layout y: 3 cm from the stick's end (the stick spans y -0.18 .. 0.12)."""
STICK_CENTRE_Y = GRIP_Y - 0.03 + STICK_HALF[1]
HOVER = 0.004
"""m: the stick's bottom above the table while it drags."""
DRAG_GAP = 0.03
"""m: the gap between the lowered stick and the cube's far face before the drag."""
DRAG_START_X = CUBE_HALF + DRAG_GAP + STICK_HALF[0]
DRAG_END_X = TARGET_OFFSET[0] + CUBE_HALF + STICK_HALF[0]
"""The TCP's layout x at the drag's start and end: the stick's face then leaves the cube centred on
the target."""
LIFT = 0.08
"""m: how high the stick is carried over the cube (its top is 4 cm up)."""
PIVOT = np.array([(STICK_X + DRAG_END_X) / 2, GRIP_Y, 0.0])
"""The layout's pivot relative to the cube's start: the middle of the TCP's x range on its line."""
PIVOT_X, PIVOT_Y, MAX_YAW = (0.15, 0.31), (-0.1, 0.1), np.pi
"""The pivot's place (x, y ranges, m) and the layout's turn about it (rad), drawn per episode."""
CUBE_RGBA = (0.15, 0.15, 0.15, 1.0)
STICK_RGBA = (0.55, 0.35, 0.2, 1.0)


class ReachAndDrag(TaskDefinition):
    name = "reach_and_drag"
    variation_count = len(COLORS)
    success_variant = "the PerAct/RVT fork's: DetectedCondition(cube, success0), with three distractors"

    def add_objects(self, spec: mujoco.MjSpec) -> None:
        for name in ["target"] + [f"distractor{index}" for index in range(len(DISTRACTOR_OFFSETS))]:
            add_table_mark(spec, name, name, (TARGET_HALF, TARGET_HALF), (0.5, 0.5, 0.5, 1.0))
        add_free_box(
            spec,
            "cube",
            (CUBE_HALF,) * 3,
            CUBE_MASS,
            CUBE_RGBA,
            friction=[CUBE_FRICTION, 0.005, 0.0001],
            priority=1,
        )
        add_free_box(spec, "stick", STICK_HALF, STICK_MASS, STICK_RGBA)

    def initialize(self, physics: PandaPhysics, random: np.random.RandomState, variation: int) -> None:
        self.colour = COLORS[variation][0]
        pivot = np.array([random.uniform(*PIVOT_X), random.uniform(*PIVOT_Y), TABLE_TOP_Z])
        self.yaw = random.uniform(-MAX_YAW, MAX_YAW)
        self.origin = pivot - rotate_z(PIVOT, self.yaw)
        place_free_body(physics, "cube", self._at(0.0, 0.0, CUBE_HALF), self.yaw)
        place_free_body(physics, "stick", self._at(STICK_X, STICK_CENTRE_Y, STICK_HALF[2]), self.yaw)
        self.target_centre = self._at(*TARGET_OFFSET, 0.0)
        place_body(physics, "target", self.target_centre, self.yaw)
        physics.model.ptr.geom("target").rgba[:3] = COLORS[variation][1]
        for index, (offset, shift) in enumerate(zip(DISTRACTOR_OFFSETS, DISTRACTOR_SHIFTS, strict=True)):
            place_body(physics, f"distractor{index}", self._at(*offset, 0.0), self.yaw)
            physics.model.ptr.geom(f"distractor{index}").rgba[:3] = COLORS[(variation + shift) % len(COLORS)][
                1
            ]

    def _at(self, x: float, y: float, height: float) -> np.ndarray:
        """The world point at layout (x, y), ``height`` above the table."""
        return self.origin + rotate_z(np.array([x, y, height]), self.yaw)

    def descriptions(self, variation: int) -> tuple[str, ...]:
        colour = COLORS[variation][0]
        return (
            f"use the stick to drag the cube onto the {colour} target",
            f"pick up the stick and use it to push or pull the cube onto the {colour} target",
            f"drag the block towards the {colour} square on the table top",
            f"grasping the stick by one end, pick it up and use the its other end to move the block onto "
            f"the {colour} target",
        )

    def success(self, physics: PandaPhysics) -> bool:
        offset = rotate_z(physics.body_position("cube") - self.target_centre, -self.yaw)
        inside = abs(offset[0]) < TARGET_HALF and abs(offset[1]) < TARGET_HALF
        return bool(inside and offset[2] < CUBE_HALF + 0.02)

    def waypoints(self, physics: PandaPhysics) -> list[Waypoint]:
        grip = self._at(STICK_X, GRIP_Y, STICK_HALF[2])
        drag_start = self._at(DRAG_START_X, GRIP_Y, STICK_HALF[2] + HOVER)
        drag_end = self._at(DRAG_END_X, GRIP_Y, STICK_HALF[2] + HOVER)
        # the fingers close across the stick: the TCP's y axis along the layout's x
        quat = top_down_quaternion(half_turn_nearest(self.yaw + np.pi / 2, bearing_from_base(grip)))
        up = np.array([0.0, 0.0, LIFT])
        return [
            Waypoint(grip + up, quat, True, False),
            Waypoint(grip, quat, False, True),
            Waypoint(drag_start + up, quat, False, True),
            Waypoint(drag_start, quat, False, True),
            Waypoint(drag_end, quat, False, True),
        ]
