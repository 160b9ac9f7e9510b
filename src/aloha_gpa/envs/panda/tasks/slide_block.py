"""slide_block_to_color_target: push a block with the closed gripper onto the named coloured square.

RLBench's ``slide_block_to_color_target`` of the PerAct/RVT fork (4 variations: the green, blue,
pink or yellow target; the task is not in stepjam's master). Success, as the fork's
``DetectedCondition(block, success<i>)``: the block's centre inside the named target square (and the
block on the table). A free 5.5 cm box block and four flat, collision-free 9 cm target squares at
fixed places around it in the layout's frame (x ahead, y left); the block's place and the layout's
turn are drawn per episode:

- green (12 cm ahead) and pink (12 cm to the left): one straight push, 2 waypoints (behind the block,
  the push), as the fork's paths for these two;
- blue (ahead-right) and yellow (ahead-left): a push ahead onto green's place, then a rise clear of
  the block, around to its side (the planner's detour) and a second push sideways: 5 waypoints.

"pink" is not one of RLBench's 20 colours (the fork colours its square in the scene file): it is
(1.0, 0.75, 0.8) here.

Pushes run at the motion layer's speeds, which keep every joint under its damping-limited speed
(see ``motion.MAX_JOINT_SPEED``), so the fingertips stay on their line a centimetre above the table
and the block stops with the finger. Block-table friction is 0.3 (an explicit contact pair),
block-finger friction 0.05 (the block geom's priority): the block slides without tipping. It ends
within 2.5 cm of the target's centre (the squares are 9 cm).
"""

from __future__ import annotations

import mujoco
import numpy as np

from aloha_gpa.envs.panda.constants import TABLE_TOP_Z
from aloha_gpa.envs.panda.motion import Waypoint
from aloha_gpa.envs.panda.objects import BOX, place_body, place_free_body, rotate_z
from aloha_gpa.envs.panda.physics import PandaPhysics
from aloha_gpa.envs.panda.task import TaskDefinition, top_down_quaternion

TARGETS = (
    ("green", (0.0, 0.5, 0.0)),
    ("blue", (0.0, 0.0, 1.0)),
    ("pink", (1.0, 0.75, 0.8)),
    ("yellow", (1.0, 1.0, 0.0)),
)
"""The variations' target colours, in the fork's order (green and blue as RLBench's COLORS)."""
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
START_X, START_Y, MAX_YAW = (0.15, 0.24), (-0.1, 0.1), 0.4
"""The block's start (x, y ranges, m) and the layout's turn (rad), drawn per episode."""
BLOCK_HALF = 0.0275
BLOCK_MASS = 0.1
BLOCK_FRICTION = 0.3
"""Block-table sliding friction (the table's own is 1)."""
FINGER_FRICTION = 0.05
"""The block's friction against everything else (the fingers)."""
TARGET_HALF = 0.045
PUSH_HEIGHT = 0.02
"""m: the TCP's height above the table while pushing (the closed fingertips ~1 cm above it)."""
FINGER_REACH = 0.024
"""m: from the TCP to the front of the closed fingers along the TCP's x axis, at the block's height."""
APPROACH_GAP = 0.04
"""m: the gap between the fingers and the block before a push."""
LIFT = 0.075
"""m: how far the fingers rise after a push to clear the block (its top is 5.5 cm up)."""


class SlideBlockToColorTarget(TaskDefinition):
    name = "slide_block_to_color_target"
    variation_count = 4
    success_variant = "the PerAct/RVT fork's (only there): the block detected in the target's success square"
    initial_gripper_open = False

    def add_objects(self, spec: mujoco.MjSpec) -> None:
        for colour, rgb in TARGETS:
            target = spec.worldbody.add_body(name=f"target_{colour}", pos=[0.2, 0.0, TABLE_TOP_Z])
            target.add_geom(
                name=f"target_{colour}",
                type=BOX,
                size=[TARGET_HALF, TARGET_HALF, 0.0005],
                pos=[0, 0, 0.0005],
                rgba=[*rgb, 1.0],
                contype=0,
                conaffinity=0,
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
        x, y = random.uniform(*START_X), random.uniform(*START_Y)
        self.start = np.array([x, y, TABLE_TOP_Z + BLOCK_HALF])
        self.yaw = random.uniform(-MAX_YAW, MAX_YAW)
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
            approach = behind - push * APPROACH_GAP
            script.append(Waypoint(approach, top_down_quaternion(square_on), False, False))
            script.append(Waypoint(behind + push * SPACING, top_down_quaternion(square_on), False, True))
            block = block + push * SPACING
        return script


def _square_on_yaw(push: np.ndarray) -> float:
    """The top-down yaw in [-pi/2, pi/2) whose TCP x axis (the closed fingers' flat side) is along
    +-``push`` (the fingertips are symmetric)."""
    yaw = float(np.arctan2(push[1], push[0]))
    return (yaw + np.pi / 2) % np.pi - np.pi / 2
