"""slide_block_to_color_target: push a block with the closed gripper onto the named coloured square.

RLBench's ``slide_block_to_color_target`` of the PerAct/RVT fork (4 variations: the green, blue,
pink or yellow target; the task is not in stepjam's master). Success, as the fork's
``DetectedCondition(block, success<i>)``: the block's centre inside the named target square (and the
block on the table). A free 5.5 cm box block and four flat, collision-free 9 cm target squares at
fixed places around it in the layout's frame (x ahead, y left):

- green (12 cm ahead) and pink (12 cm to the left): one straight push, 2 waypoints (behind the block,
  the push), as the fork's paths for these two;
- blue (ahead-right) and yellow (ahead-left): a push ahead onto green's place, then a rise clear of
  the block, around to its side (the planner's detour) and a second push sideways: 5 waypoints.

The layout turns as RLBench's: its ``Task.base_rotation_bounds`` (not overridden by the fork) turn
the whole task uniformly within +-180 deg about z. Here it turns about ``PIVOT``, the middle of
every TCP position of the pushes, placed per episode in ``PIVOT_X`` x ``PIVOT_Y``: every push then
stays within 14 cm of a point 45-61 cm from the robot's base, which the top-down hand reaches at
every turn (the range has 2 cm to spare on each side), and the squares stay inside RVT's cube.

"pink" is not one of RLBench's 20 colours (the fork colours its square in the scene file, which
cannot be read). Light pink (1.0, 0.75, 0.8) renders pure white (255, 255, 255) in both shoulder
cameras and the wrist camera: the scene's lights and the headlight add up to about 1.4x a colour
facing up, which saturates every channel. (1.0, 0.3, 0.5) renders as hot pink (about 255, 110-125,
175-195) in the shoulder cameras, (255, 85, 145) in the front one and (255, 130-160, 195-230) in the
wrist one: pink in all four, and at least 150 RGB units from the red block, 190 from the other
targets and 80 from the tan table (hue about 330 deg against the table's 30 deg).

Pushes run at the motion layer's speeds, which keep every joint under its damping-limited speed
(see ``motion.MAX_JOINT_SPEED``), so the fingertips stay on their line a centimetre above the table
and the block stops with the finger. The block's friction is 0.3 against everything (its geom's
priority sets it in each of its contacts, against the table's 1): the block slides without tipping.
It ends within 2.5 cm of the target's centre (the squares are 9 cm).
"""

from __future__ import annotations

import mujoco
import numpy as np

from aloha_gpa.envs.panda.constants import TABLE_TOP_Z
from aloha_gpa.envs.panda.motion import Waypoint
from aloha_gpa.envs.panda.objects import BOX, add_table_mark, place_body, place_free_body, rotate_z
from aloha_gpa.envs.panda.physics import PandaPhysics
from aloha_gpa.envs.panda.task import TaskDefinition, top_down_quaternion

TARGETS = (
    ("green", (0.0, 0.5, 0.0)),
    ("blue", (0.0, 0.0, 1.0)),
    ("pink", (1.0, 0.3, 0.5)),
    ("yellow", (1.0, 1.0, 0.0)),
)
"""The variations' target colours, in the fork's order (green, blue and yellow as RLBench's COLORS;
pink chosen to render as pink, see above)."""
SPACING = 0.12
"""m: how far each push moves the block (the distance between neighbouring target centres)."""
TARGET_OFFSETS = {"green": (1, 0), "blue": (1, -1), "pink": (0, 1), "yellow": (1, 1)}
"""Each target's centre relative to the block's start, in the layout's frame, in ``SPACING``s."""
PUSHES = {
    "green": ((1, 0),),
    "blue": ((1, 0), (0, -1)),
    "pink": ((0, 1),),
    "yellow": ((1, 0), (0, 1)),
}
"""The push directions (layout frame) that bring the block onto each target, ``SPACING`` each."""
BLOCK_HALF = 0.0275
BLOCK_MASS = 0.1
BLOCK_FRICTION = 0.3
"""The block's sliding friction against the table and the fingers (the table's own is 1)."""
TARGET_HALF = 0.045
PUSH_HEIGHT = 0.02
"""m: the TCP's height above the table while pushing (the closed fingertips ~1 cm above it)."""
FINGER_REACH = 0.024
"""m: from the TCP to the front of the closed fingers along the TCP's x axis, at the block's height."""
APPROACH_GAP = 0.04
"""m: the gap between the fingers and the block before a push."""
LIFT = 0.075
"""m: how far the fingers rise after a push to clear the block (its top is 5.5 cm up)."""
APPROACH = BLOCK_HALF + FINGER_REACH + APPROACH_GAP
"""m: from the block's centre back to the TCP before a push."""
PIVOT = np.array([(SPACING - APPROACH) / 2, 0.0, 0.0])
"""The layout's pivot relative to the block's start, in the layout's frame: the middle of the box
round every TCP position of the pushes (x from -``APPROACH`` to ``SPACING``, y within
+-``APPROACH``), which keeps them within 14 cm of it at every turn."""
PIVOT_X, PIVOT_Y, MAX_YAW = (0.15, 0.3), (-0.1, 0.1), np.pi
"""The pivot's place (x, y ranges, m) and the layout's turn about it (rad), drawn per episode."""


class SlideBlockToColorTarget(TaskDefinition):
    name = "slide_block_to_color_target"
    variation_count = 4
    success_variant = "the PerAct/RVT fork's (only there): the block detected in the target's success square"
    initial_gripper_open = False

    def add_objects(self, spec: mujoco.MjSpec) -> None:
        for colour, rgb in TARGETS:
            add_table_mark(
                spec, f"target_{colour}", f"target_{colour}", (TARGET_HALF, TARGET_HALF), (*rgb, 1.0)
            )
        block = spec.worldbody.add_body(name="block", pos=[0.1, 0.0, TABLE_TOP_Z + BLOCK_HALF])
        block.add_freejoint(name="block_joint")
        block.add_geom(
            name="block",
            type=BOX,
            size=[BLOCK_HALF] * 3,
            mass=BLOCK_MASS,
            rgba=[0.8, 0.1, 0.1, 1.0],
            friction=[BLOCK_FRICTION, 0.005, 0.0001],
            priority=1,
        )

    def initialize(self, physics: PandaPhysics, random: np.random.RandomState, variation: int) -> None:
        self.colour = TARGETS[variation][0]
        x, y = random.uniform(*PIVOT_X), random.uniform(*PIVOT_Y)
        self.yaw = random.uniform(-MAX_YAW, MAX_YAW)
        self.start = np.array([x, y, TABLE_TOP_Z + BLOCK_HALF]) - rotate_z(PIVOT, self.yaw)
        place_free_body(physics, "block", self.start, self.yaw)
        self.target_centres = {}
        for colour, _ in TARGETS:
            centre = self.start + rotate_z(SPACING * np.array([*TARGET_OFFSETS[colour], 0.0]), self.yaw)
            centre[2] = TABLE_TOP_Z
            self.target_centres[colour] = centre
            place_body(physics, f"target_{colour}", centre, self.yaw)

    def descriptions(self, variation: int) -> tuple[str, ...]:
        colour = TARGETS[variation][0]
        return (
            f"slide the block to {colour} target",
            f"slide the block onto the {colour} square",
            f"push the block until it is sitting on top of the {colour} target",
            f"slide the block towards the {colour} plane",
            f"cover the {colour} target with the block by pushing the block in its direction",
        )

    def success(self, physics: PandaPhysics) -> bool:
        offset = rotate_z(physics.body_position("block") - self.target_centres[self.colour], -self.yaw)
        inside = abs(offset[0]) < TARGET_HALF and abs(offset[1]) < TARGET_HALF
        return bool(inside and offset[2] < BLOCK_HALF + 0.02)

    def waypoints(self, physics: PandaPhysics) -> list[Waypoint]:
        block = physics.body_position("block")
        block[2] = TABLE_TOP_Z + PUSH_HEIGHT
        script: list[Waypoint] = []
        for direction in PUSHES[self.colour]:
            push = rotate_z(np.array([*direction, 0.0]), self.yaw)
            square_on = _square_on_yaw(push)
            behind = block - push * (BLOCK_HALF + FINGER_REACH)
            if script:  # after a push: rise clear of the block; the planner goes around to its side
                last = script[-1]
                script.append(Waypoint(last.position + [0.0, 0.0, LIFT], last.quaternion, False, True))
            approach = block - push * APPROACH
            script.append(Waypoint(approach, top_down_quaternion(square_on), False, False))
            script.append(Waypoint(behind + push * SPACING, top_down_quaternion(square_on), False, True))
            block = block + push * SPACING
        return script


def _square_on_yaw(push: np.ndarray) -> float:
    """The top-down yaw in [-pi/2, pi/2) whose TCP x axis (the closed fingers' flat side) is along
    +-``push`` (the fingertips are symmetric)."""
    yaw = float(np.arctan2(push[1], push[0]))
    return (yaw + np.pi / 2) % np.pi - np.pi / 2
