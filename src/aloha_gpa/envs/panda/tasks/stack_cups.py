"""stack_cups: stack the two other cups into the cup of the named colour.

RLBench's ``stack_cups`` (20 variations, the same in stepjam's master and the PerAct fork): cup2
takes ``colors[i]``, cup1 and cup3 each a colour drawn from the other 19 (they may share one). The
three cups are drawn in a spawn boundary, upright and unturned (RLBench samples them with zero
rotation, ``min_distance=0.05``; here ``CUP_SPACING`` between their axes), and the boundary turns
uniformly +-180 deg (RLBench's default ``base_rotation_bounds``) about its centre, placed per
episode in ``PIVOT_X`` x ``PIVOT_Y``. Success, as RLBench's: cup1 and cup3 inside the success
sensor of cup2 (here: each one's axis within ``NESTED_OFFSET`` of cup2's and its bottom between
cup2's floor and rim) and ``NothingGrasped``.

The cups are tapered, so that they nest: 16 tilted box segments round a floor disc, 7 cm tall,
5.6 cm across the bottom and 7.6 cm across the rim, walls 3 mm. A cup set into another rests
2.5 cm above it (``NEST_RISE``). RLBench's cup mesh cannot be read; these have its shape
(a plastic cup) at a size this hand holds. The script grasps each cup by its rim (one finger
inside, one outside, the finger axis radial, the TCP 8 mm under the rim so that the outer finger
ends 8 mm above the lower cup's rim once nested), lifts it, carries it over cup2 (cup1 first),
lowers it to 5 mm above its nested height, releases it and lifts.
"""

from __future__ import annotations

import mujoco
import numpy as np

from aloha_gpa.envs.panda.constants import TABLE_TOP_Z
from aloha_gpa.envs.panda.motion import Waypoint
from aloha_gpa.envs.panda.objects import (
    BOX,
    CYLINDER,
    bearing_from_base,
    half_turn_nearest,
    place_free_body,
    rotate_z,
    spawn_points,
)
from aloha_gpa.envs.panda.physics import PandaPhysics
from aloha_gpa.envs.panda.task import COLORS, TaskDefinition, top_down_quaternion

CUPS = ("cup1", "cup2", "cup3")
"""RLBench's names; cup2 is the base of the stack."""
MOVED = ("cup1", "cup3")
"""The cups the script stacks into cup2, in order."""
CUP_HEIGHT = 0.07
BOTTOM_RADIUS, RIM_RADIUS = 0.028, 0.038
"""Outer radii at the bottom and at the rim."""
WALL, FLOOR = 0.003, 0.004
WALL_LIFT = 0.001
"""m: the walls' lower edge above the cup's bottom, so that a cup stands on its floor disc alone
(16 wall boxes on the table would add up to 64 resting contacts a cup)."""
SEGMENTS = 16
CUP_MASS = 0.05
TAPER = np.arctan((RIM_RADIUS - BOTTOM_RADIUS) / CUP_HEIGHT)
NEST_RISE = 0.025
"""m: how far above another cup's bottom a cup set into it rests. The smooth tapers would meet
at 21.2 mm (the wall's thickness over the taper's sine); the segments, as wide as the rim needs,
stand 0.5 mm proud at the bottom, which lifts it to the 24.7 mm measured for a cup dropped in and
settled (26.7 mm after the script's release)."""
GRASP_BELOW_RIM = 0.008
RELEASE_ABOVE = 0.005
"""m: the held cup's bottom above its nested height where it is let go."""
NESTED_OFFSET = 0.015
CUP_SPACING = 0.15
"""m between the cups' axes: the open hand round one rim clears the others."""
BOUNDARY_X, BOUNDARY_Y = (-0.1, 0.1), (-0.14, 0.14)
"""The cups' spawn boundary about its centre (the pivot), in its frame."""
PIVOT_X, PIVOT_Y, MAX_YAW = (0.15, 0.31), (-0.1, 0.1), np.pi
"""The boundary centre's place (x, y ranges, m) and its turn about it (rad), drawn per episode."""
ABOVE = np.array([0.0, 0.0, 0.12])


def _add_cup(spec: mujoco.MjSpec, name: str) -> None:
    """A free tapered cup: a floor disc and ``SEGMENTS`` wall boxes leaning out by ``TAPER``."""
    body = spec.worldbody.add_body(name=name, pos=[0.2, 0.0, TABLE_TOP_Z])
    body.add_freejoint(name=f"{name}_joint")
    segment_mass = CUP_MASS / (SEGMENTS + 2)
    body.add_geom(
        name=f"{name}_floor",
        type=CYLINDER,
        size=[BOTTOM_RADIUS - 0.001, FLOOR / 2, 0],
        pos=[0, 0, FLOOR / 2],
        mass=2 * segment_mass,
    )
    middle = (BOTTOM_RADIUS + RIM_RADIUS) / 2 - WALL / 2
    half_width = RIM_RADIUS * np.tan(np.pi / SEGMENTS) + 0.0005
    for index in range(SEGMENTS):
        angle = 2 * np.pi * index / SEGMENTS
        turn = np.array([np.cos(angle / 2), 0.0, 0.0, np.sin(angle / 2)])
        lean = np.array([np.cos(TAPER / 2), 0.0, np.sin(TAPER / 2), 0.0])
        quat = np.empty(4)
        mujoco.mju_mulQuat(quat, turn, lean)
        body.add_geom(
            name=f"{name}_wall{index}",
            type=BOX,
            size=[WALL / 2, half_width, (CUP_HEIGHT - WALL_LIFT) / 2 / np.cos(TAPER)],
            pos=[middle * np.cos(angle), middle * np.sin(angle), (CUP_HEIGHT + WALL_LIFT) / 2],
            quat=quat,
            mass=segment_mass,
        )


class StackCups(TaskDefinition):
    name = "stack_cups"
    variation_count = len(COLORS)
    success_variant = "RLBench's (both forks): cup1 and cup3 detected in cup2's sensor, and NothingGrasped"

    def add_objects(self, spec: mujoco.MjSpec) -> None:
        for cup in CUPS:
            _add_cup(spec, cup)

    def initialize(self, physics: PandaPhysics, random: np.random.RandomState, variation: int) -> None:
        self.colour = COLORS[variation][0]
        others = [index for index in range(len(COLORS)) if index != variation]
        colours = {"cup2": COLORS[variation][1]}
        for cup in ("cup1", "cup3"):
            colours[cup] = COLORS[random.choice(others)][1]
        pivot = np.array([random.uniform(*PIVOT_X), random.uniform(*PIVOT_Y), TABLE_TOP_Z])
        self.yaw = random.uniform(-MAX_YAW, MAX_YAW)
        points = spawn_points(random, len(CUPS), BOUNDARY_X, BOUNDARY_Y, CUP_SPACING)
        model = physics.model.ptr
        for cup, point in zip(CUPS, points, strict=True):
            place_free_body(physics, cup, pivot + rotate_z(np.array([*point, 0.0]), self.yaw))
            for geom in [f"{cup}_floor"] + [f"{cup}_wall{k}" for k in range(SEGMENTS)]:
                model.geom(geom).rgba[:] = [*colours[cup], 1.0]

    def descriptions(self, variation: int) -> tuple[str, ...]:
        colour = COLORS[variation][0]
        return (
            f"stack the other cups on top of the {colour} cup",
            "place two of the cups onto the odd cup out",
            f"put the remaining two cups on top of the {colour} cup",
            f"pick up and set the cups down into the {colour} cup",
            f"create a stack of cups with the {colour} cup as its base",
            f"keeping the {colour} cup on the table, stack the other two onto it",
        )

    def in_base(self, physics: PandaPhysics, cup: str) -> bool:
        """Whether ``cup`` is inside cup2 (the success sensor's test alone)."""
        offset = physics.body_position(cup) - physics.body_position("cup2")
        return bool(np.hypot(offset[0], offset[1]) < NESTED_OFFSET and FLOOR < offset[2] < CUP_HEIGHT)

    def success(self, physics: PandaPhysics) -> bool:
        return all(self.in_base(physics, cup) for cup in MOVED) and physics.nothing_grasped()

    def waypoints(self, physics: PandaPhysics) -> list[Waypoint]:
        base = physics.body_position("cup2")
        script: list[Waypoint] = []
        for level, cup in enumerate(MOVED, start=1):
            bottom = physics.body_position(cup)
            # the rim point facing cup2: the finger axis radial, the held cup's far side free
            towards = (base - bottom)[:2] / np.linalg.norm((base - bottom)[:2])
            rim = np.array([*(RIM_RADIUS - WALL / 2) * towards, CUP_HEIGHT - GRASP_BELOW_RIM])
            radial = float(np.arctan2(towards[1], towards[0]))
            # the TCP's y axis (the fingers) along the radius: yaw = radial + 90 deg, mod 180 deg
            yaw = half_turn_nearest(radial + np.pi / 2, bearing_from_base((bottom + base) / 2))
            quat = top_down_quaternion(yaw)
            grasp = bottom + rim
            release = base + rim + [0.0, 0.0, level * NEST_RISE + RELEASE_ABOVE]
            script += [
                Waypoint(grasp + ABOVE, quat, True, False),
                Waypoint(grasp, quat, False, True),
                Waypoint(grasp + ABOVE + [0.0, 0.0, level * NEST_RISE], quat, False, True),
                Waypoint(release + ABOVE, quat, False, False),
                Waypoint(release, quat, True, True),
                Waypoint(release + ABOVE, quat, True, True),
            ]
        return script
