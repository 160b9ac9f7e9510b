"""stack_blocks: stack N blocks of the named colour on the marked region.

RLBench's ``stack_blocks`` (60 variations). As RLBench maps the index: colour ``COLORS[v // 3]``
and N = ``2 + v % 3`` blocks to stack (v = 0: 2 red, 1: 3 red, 2: 4 red, 3: 2 maroon, ...). Eight
free 5 cm cubes: 4 in the target colour and 4 distractors; as in RLBench (whose distractor loop
indexes its two drawn colours with ``i // 4``) all 4 distractors share one colour drawn per episode
from the other 19. A flat marker without collision shows the stack region. Blocks and marker are
spawned apart, each block and the marker turned uniformly in +-180 deg (RLBench turns the whole
task base +-180 deg and spawns every block turned +-180 deg in it; the marker is square, so its
turn is seen modulo 90 deg).

Success: a stack of at least N target-colour blocks on the marker, and nothing grasped. A stack is
a tower of blocks (any colour) rising from the table over the marker, each block resting on the
level below (its centre one block higher, within ``REST_TOLERANCE``) and its centre within half a
block of the one beneath and over the marker; the target blocks in the tower are counted. RLBench
counts target blocks inside a proximity-sensor volume over the marker (``DetectedSeveralCondition``
plus ``NothingGrasped``, both forks), which also counts four blocks flat in a square on the marker
or two side by side; this rule is stricter than any sensor volume could be: only a stack counts.

Script per block, 6 keyframes (6 N + 1 in all: 25 for N = 4): above the block (yaw aligned with
it), grasp (close), lift, straight down onto the stack's next level, turned square with the marker
(release); a final retreat. RLBench's "above the stack" waypoint is the one left out: each block
goes from its lift along one straight descending line, the lift high enough that this line passes
over every block still on the table (computed per episode, :func:`lift_height`). Leaving out the
pre-grasp or the lift instead would hand a move to the planner's detour, or drag a held block past
its neighbours, where the planner's collision check (which sees the arm, not what it holds) cannot help.
"""

from __future__ import annotations

import mujoco
import numpy as np

from aloha_gpa.envs.panda.constants import TABLE_TOP_Z
from aloha_gpa.envs.panda.motion import Waypoint
from aloha_gpa.envs.panda.objects import (
    add_free_box,
    add_table_mark,
    place_body,
    place_free_body,
    rotate_z,
    set_color,
    spawn_points,
)
from aloha_gpa.envs.panda.physics import PandaPhysics
from aloha_gpa.envs.panda.task import COLORS, TaskDefinition, top_down_quaternion

MAX_STACKED_BLOCKS = 3
"""RLBench's: the variations of one colour stack 2, 3 or 4 blocks."""
TARGETS = tuple(f"target_block{i}" for i in range(4))
DISTRACTORS = tuple(f"distractor_block{i}" for i in range(4))
BLOCK_HALF = 0.025
MARKER_HALF = 0.04
"""The stack region's half side: a stacked block's centre is over the marker."""
REST_TOLERANCE = 0.01
"""m: a block rests on the level below when its centre is one block (5 cm) higher, within this."""
SPAWN_X, SPAWN_Y = (0.06, 0.36), (-0.32, 0.32)
STACK_X, STACK_Y = (0.05, 0.3), (-0.2, 0.2)
"""The marker stays nearer the robot: the top of a 4-block stack must be reachable from above."""
BLOCK_SPACING, STACK_SPACING = 0.12, 0.17
"""Minimum centre distances: block to block (the open fingers, 14 cm across, beside a turned
neighbour) and block to marker (the hand, 21 cm wide, beside a 3-block stack while grasping)."""
TRANSIT_CLEARANCE = 0.1
"""m: the least height of the held block's bottom above the stack's top at the lift (the descent
onto the stack falls at least 1 in 7, so the held block passes the top block's edge 1 cm above it)."""
MAX_LIFT = 0.3
"""m: the highest lift (the held block's bottom above the table); scenes needing more are redrawn."""
SWEEP = ((0.085, 0.058), (0.11, 0.041))
"""(horizontal reach, least height): where the held block's centre passes within 8.5 cm of a block
on the table, the held block's bottom must be 5.8 cm up (5 cm + margin); within 11 cm (the closed
fingers reach 6 cm sideways), 4.1 cm (the fingertips are 1.7 cm above the held block's bottom)."""
PRE_GRASP = 0.1
"""m: the TCP above a block before its grasp, and above the stack at the end."""
DROP = 0.003
"""m: the held block's bottom above the stack's top at release."""


def lift_height(start: np.ndarray, end: np.ndarray, end_bottom: float, obstacles: list[np.ndarray]) -> float:
    """The held block's bottom above the table at the lift over ``start`` (x, y) so that the straight
    line down to ``end_bottom`` over ``end`` passes over every block at ``obstacles`` (``SWEEP``)."""
    height = end_bottom + TRANSIT_CLEARANCE
    direction = end - start
    a = direction @ direction
    for obstacle in obstacles:
        offset = start - obstacle
        b = offset @ direction
        for reach, least in SWEEP:
            discriminant = b * b - a * (offset @ offset - reach**2)
            leave = (-b + np.sqrt(max(discriminant, 0.0))) / a  # where the line leaves the reach
            if discriminant > 0 and leave > 0:
                leave = min(leave, 0.99)
                height = max(height, (least - end_bottom * leave) / (1.0 - leave))
    return float(height)


def nearest_yaw(yaw: float, reference: float, period: float) -> float:
    """The yaw equivalent to ``yaw`` (modulo ``period``) nearest ``reference``, within [-90, 90] deg."""
    yaw = yaw + period * np.round((reference - yaw) / period)
    while yaw > np.pi / 2 + 1e-9:
        yaw -= period
    while yaw < -np.pi / 2 - 1e-9:
        yaw += period
    return float(yaw)


class StackBlocks(TaskDefinition):
    name = "stack_blocks"
    variation_count = 60
    success_variant = (
        "RLBench's (both forks): N target blocks in the stack region's sensor, and NothingGrasped"
    )

    def add_objects(self, spec: mujoco.MjSpec) -> None:
        add_table_mark(
            spec, "stack_region", "stack_region_mark", (MARKER_HALF, MARKER_HALF), (0.9, 0.9, 0.85, 1)
        )
        for name in TARGETS + DISTRACTORS:
            add_free_box(spec, name, (BLOCK_HALF,) * 3, mass=0.05)

    def initialize(self, physics: PandaPhysics, random: np.random.RandomState, variation: int) -> None:
        colour, self.count = variation // MAX_STACKED_BLOCKS, 2 + variation % MAX_STACKED_BLOCKS
        distractor = int(random.choice([i for i in range(len(COLORS)) if i != colour]))
        while True:  # redraw the rare scene whose blocks are too crowded for the lifts
            self.stack = spawn_points(random, 1, STACK_X, STACK_Y)[0]
            blocks = spawn_points(
                random,
                len(TARGETS + DISTRACTORS),
                SPAWN_X,
                SPAWN_Y,
                BLOCK_SPACING,
                accept=lambda point: np.linalg.norm(point - self.stack) >= STACK_SPACING,
            )
            positions = dict(zip(TARGETS + DISTRACTORS, blocks, strict=True))
            if max(lift for _, lift in self.plan(positions)) <= MAX_LIFT:
                break
        self.stack_yaw = random.uniform(-np.pi, np.pi)
        place_body(physics, "stack_region", np.array([*self.stack, TABLE_TOP_Z]), self.stack_yaw)
        for name, point in zip(TARGETS + DISTRACTORS, blocks, strict=True):
            place_free_body(
                physics, name, np.array([*point, TABLE_TOP_Z + BLOCK_HALF]), random.uniform(-np.pi, np.pi)
            )
            set_color(physics, (name,), COLORS[colour if name in TARGETS else distractor][1])

    def descriptions(self, variation: int) -> tuple[str, ...]:
        colour, count = COLORS[variation // MAX_STACKED_BLOCKS][0], 2 + variation % MAX_STACKED_BLOCKS
        return (
            f"stack {count} {colour} blocks",
            f"place {count} of the {colour} cubes on top of each other",
            f"pick up and set down {count} {colour} blocks on top of each other",
            f"build a tall tower out of {count} {colour} cubes",
            f"arrange {count} {colour} blocks in a vertical stack on the table top",
            f"set {count} {colour} cubes on top of each other",
        )

    def stacked(self, physics: PandaPhysics) -> int:
        """How many target blocks the tallest tower on the marker holds (module docstring)."""
        blocks = {name: physics.body_position(name) for name in TARGETS + DISTRACTORS}
        on_marker = {
            name: position
            for name, position in blocks.items()
            if np.all(np.abs(rotate_z(position - [*self.stack, 0.0], -self.stack_yaw)[:2]) < MARKER_HALF)
        }

        def tower(below: np.ndarray | None) -> int:
            """The most target blocks in a tower standing on ``below`` (``None``: the table)."""
            best = 0
            for name, position in on_marker.items():
                base = TABLE_TOP_Z - BLOCK_HALF if below is None else below[2]
                rests = abs(position[2] - base - 2 * BLOCK_HALF) < REST_TOLERANCE
                centred = below is None or np.linalg.norm(position[:2] - below[:2]) < BLOCK_HALF
                if rests and centred:
                    best = max(best, (name in TARGETS) + tower(position))
            return best

        return tower(None)

    def success(self, physics: PandaPhysics) -> bool:
        return bool(self.stacked(physics) >= self.count and physics.nothing_grasped())

    def plan(self, positions: dict[str, np.ndarray]) -> list[tuple[str, float]]:
        """The N target blocks in stacking order with their lift heights (:func:`lift_height`); at
        each level the block that needs the lowest lift goes next."""
        remaining, plan = list(TARGETS[: self.count]), []
        on_table = set(TARGETS + DISTRACTORS)
        for level in range(self.count):
            end_bottom = 2 * level * BLOCK_HALF + DROP
            lifts = {}
            for name in remaining:
                obstacles = [positions[other] for other in on_table if other != name]
                lifts[name] = lift_height(positions[name], self.stack, end_bottom, obstacles)
            name = min(remaining, key=lambda candidate: lifts[candidate])
            plan.append((name, lifts[name]))
            remaining.remove(name)
            on_table.remove(name)
        return plan

    def waypoints(self, physics: PandaPhysics) -> list[Waypoint]:
        plan, yaw, waypoints = self.plan(self._positions(physics)), 0.0, []
        for level, (name, lift) in enumerate(plan):
            block = physics.body_position(name)
            block_yaw = 2.0 * np.arctan2(physics.body_quaternion(name)[3], physics.body_quaternion(name)[0])
            yaw = nearest_yaw(block_yaw, yaw, np.pi / 2)  # the block's faces, the turn nearest the last
            grasp = top_down_quaternion(yaw)
            yaw = nearest_yaw(self.stack_yaw, yaw, np.pi / 2)  # square with the marker, nearest the grasp
            aligned = top_down_quaternion(yaw)
            place = np.array([*self.stack, TABLE_TOP_Z + (2 * level + 1) * BLOCK_HALF + DROP])
            waypoints += [
                Waypoint(block + [0.0, 0.0, PRE_GRASP], grasp, True, False),
                Waypoint(block, grasp, False, True),
                Waypoint(np.array([*block[:2], TABLE_TOP_Z + lift + BLOCK_HALF]), grasp, False, True),
                Waypoint(place, aligned, True, False),
            ]
        retreat = waypoints[-1].position + [0.0, 0.0, PRE_GRASP]
        return [*waypoints, Waypoint(retreat, waypoints[-1].quaternion, True, True)]

    def _positions(self, physics: PandaPhysics) -> dict[str, np.ndarray]:
        return {name: physics.body_position(name)[:2] for name in TARGETS + DISTRACTORS}
