"""light_bulb_in: take the bulb out of the named colour's holder and screw it into the lamp.

RLBench's ``light_bulb_in`` (20 variations, the same in stepjam's master and the PerAct fork):
variation i colours holder ``i % 2`` with ``colors[i]`` and the other holder with a colour drawn
from the other 19; the bulb to screw in is the one in holder ``i % 2``. The two holders are drawn
in a spawn boundary beside the lamp (RLBench's ``SpawnBoundary.sample(holder, min_distance=0.01)``;
here ``HOLDER_SPACING`` apart)
and the whole layout turns uniformly +-180 deg about z (the task keeps RLBench's default
``base_rotation_bounds``), about ``PIVOT``, placed per episode in ``PIVOT_X`` x ``PIVOT_Y``, so
that every grasp and the socket stay within 16 cm of a point 45-61 cm from the robot's base.

Success, as RLBench's: that bulb detected in the lamp's socket (``DetectedCondition(bulb,
success)``; here its metal base inside the socket: its axis within ``SEATED_OFFSET`` of the
socket's, its bottom within ``SEATED_DEPTH`` of the socket's floor) and ``NothingGrasped``.

The screw: RLBench solves it with no thread (its condition is a proximity sensor, and its
waypoints turn the hand as they lower it); here too. The socket is a ring of boxes with 4 mm of
radial clearance around the bulb's base, the bulb is a base cylinder under a glass sphere, each
holder a smaller ring of the same clearance. The script grasps the glass from above at its
equator, lifts the bulb clear of its holder, carries it over the socket and lowers it in two
clockwise quarter turns (seen from above, as RLBench's "screw it down ... in a clockwise fashion"),
releases and lifts. The hand starts turned a quarter turn anticlockwise of the wrist's middle, so
the half turn leaves joint 7 as far the other side. RLBench's scene file cannot be read: the lamp,
holders and bulbs are sized here; RLBench lights the glass yellow once detected (shown only, not
built here).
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
    place_body,
    place_free_body,
    rotate_z,
    spawn_points,
)
from aloha_gpa.envs.panda.physics import PandaPhysics
from aloha_gpa.envs.panda.task import COLORS, TaskDefinition, top_down_quaternion

BULB_BASE_RADIUS, BULB_BASE_HALF = 0.012, 0.015
GLASS_RADIUS = 0.025
GLASS_ABOVE_BASE = 0.035
"""The glass sphere's centre above the base's centre (the sphere overlaps the base's top by 5 mm)."""
BULB_MASS = 0.05
RING_INNER = 0.016
"""Inner radius of the socket's and the holders' rings: 4 mm of clearance around the bulb's base."""
RING_WALL = 0.004
RING_SEGMENTS = 12
SOCKET_DEPTH = 0.03
HOLDER_DEPTH = 0.02
FLOOR = 0.01
"""Thickness of the holders' floors (on the table)."""
LAMP_HEIGHT = 0.1
"""The socket's floor above the table (on the lamp's column)."""
SEATED_OFFSET = 0.005
SEATED_DEPTH = 0.005
"""m: the bulb is in the socket when its base's axis is within this of the socket's and its
bottom within ``SEATED_DEPTH`` above the socket's floor."""
HOLDER_X, HOLDER_Y = (-0.1, 0.1), (0.12, 0.24)
"""The holders' spawn boundary in the layout frame (the lamp at its origin): to the lamp's left."""
HOLDER_SPACING = 0.1
"""m between the holders' centres: the open hand (7.4 cm between the fingers, each 2-3 cm thick)
round one bulb's 5 cm glass clears the other's at any yaw. RLBench asks 1 cm between the holders'
outlines; with these bulbs that leaves no room for the fingers."""
PIVOT = np.array([0.0, 0.12, 0.0])
"""The layout's pivot (layout frame): midway between the lamp and the far side of the boundary."""
PIVOT_X, PIVOT_Y, MAX_YAW = (0.15, 0.31), (-0.1, 0.1), np.pi
"""The pivot's place (x, y ranges, m) and the layout's turn about it (rad), drawn per episode."""
ABOVE = np.array([0.0, 0.0, 0.1])
CLEAR = 0.03
"""m: the base's bottom above the socket's top before the bulb is lowered into it."""
LAMP_RGBA = (0.2, 0.2, 0.22, 1.0)
METAL_RGBA = (0.7, 0.7, 0.72, 1.0)
GLASS_RGBA = (1.0, 1.0, 1.0, 1.0)


def _add_ring(body: mujoco.MjsBody, name: str, bottom: float, depth: float, rgba) -> None:
    """A ring wall of ``RING_SEGMENTS`` boxes around ``body``'s z axis, ``depth`` tall from ``bottom``."""
    radius = RING_INNER + RING_WALL / 2
    half_chord = radius * np.tan(np.pi / RING_SEGMENTS) + RING_WALL / 2
    for index in range(RING_SEGMENTS):
        angle = 2 * np.pi * index / RING_SEGMENTS
        body.add_geom(
            name=f"{name}_wall{index}",
            type=BOX,
            size=[RING_WALL / 2, half_chord, depth / 2],
            pos=[radius * np.cos(angle), radius * np.sin(angle), bottom + depth / 2],
            quat=[np.cos(angle / 2), 0.0, 0.0, np.sin(angle / 2)],
            rgba=list(rgba),
        )


class LightBulbIn(TaskDefinition):
    name = "light_bulb_in"
    variation_count = len(COLORS)
    success_variant = "RLBench's (both forks): DetectedCondition(bulb, success) and NothingGrasped"

    def add_objects(self, spec: mujoco.MjSpec) -> None:
        lamp = spec.worldbody.add_body(name="lamp", pos=[0.2, 0.0, TABLE_TOP_Z])
        lamp.add_geom(
            name="lamp_foot", type=CYLINDER, size=[0.05, 0.006, 0], pos=[0, 0, 0.006], rgba=list(LAMP_RGBA)
        )
        lamp.add_geom(
            name="lamp_column",
            type=CYLINDER,
            size=[0.015, (LAMP_HEIGHT - 0.012) / 2, 0],
            pos=[0, 0, 0.012 + (LAMP_HEIGHT - 0.012) / 2],
            rgba=list(LAMP_RGBA),
        )
        lamp.add_geom(
            name="socket_floor",
            type=CYLINDER,
            size=[RING_INNER + RING_WALL, 0.003, 0],
            pos=[0, 0, LAMP_HEIGHT - 0.003],
            rgba=list(LAMP_RGBA),
        )
        _add_ring(lamp, "socket", LAMP_HEIGHT, SOCKET_DEPTH, LAMP_RGBA)
        for index in range(2):
            holder = spec.worldbody.add_body(name=f"holder{index}", pos=[0.2, 0.1 * (index + 1), TABLE_TOP_Z])
            holder.add_geom(
                name=f"holder{index}",
                type=CYLINDER,
                size=[RING_INNER + RING_WALL, FLOOR / 2, 0],
                pos=[0, 0, FLOOR / 2],
                rgba=[0.5, 0.5, 0.5, 1.0],
            )
            _add_ring(holder, f"holder{index}", FLOOR, HOLDER_DEPTH, (0.5, 0.5, 0.5, 1.0))
            bulb = spec.worldbody.add_body(name=f"bulb{index}", pos=[0.2, 0.1 * (index + 1), 0.9])
            bulb.add_freejoint(name=f"bulb{index}_joint")
            bulb.add_geom(
                name=f"bulb{index}_base",
                type=CYLINDER,
                size=[BULB_BASE_RADIUS, BULB_BASE_HALF, 0],
                mass=BULB_MASS / 2,
                rgba=list(METAL_RGBA),
            )
            bulb.add_geom(
                name=f"bulb{index}_glass",
                type=mujoco.mjtGeom.mjGEOM_SPHERE,
                size=[GLASS_RADIUS, 0, 0],
                pos=[0, 0, GLASS_ABOVE_BASE],
                mass=BULB_MASS / 2,
                rgba=list(GLASS_RGBA),
            )

    def initialize(self, physics: PandaPhysics, random: np.random.RandomState, variation: int) -> None:
        self.colour = COLORS[variation][0]
        self.bulb = f"bulb{variation % 2}"
        pivot = np.array([random.uniform(*PIVOT_X), random.uniform(*PIVOT_Y), TABLE_TOP_Z])
        self.yaw = random.uniform(-MAX_YAW, MAX_YAW)
        self.origin = pivot - rotate_z(PIVOT, self.yaw)
        place_body(physics, "lamp", self.origin, self.yaw)
        holders = spawn_points(random, 2, HOLDER_X, HOLDER_Y, HOLDER_SPACING)
        others = [index for index in range(len(COLORS)) if index != variation]
        colours = {variation % 2: COLORS[variation][1], 1 - variation % 2: COLORS[random.choice(others)][1]}
        model = physics.model.ptr
        for index, local in enumerate(holders):
            centre = self.origin + rotate_z(np.array([*local, 0.0]), self.yaw)
            place_body(physics, f"holder{index}", centre, self.yaw)
            for geom in [f"holder{index}"] + [f"holder{index}_wall{k}" for k in range(RING_SEGMENTS)]:
                model.geom(geom).rgba[:3] = colours[index]
            place_free_body(physics, f"bulb{index}", centre + [0.0, 0.0, FLOOR + BULB_BASE_HALF + 0.001])

    def descriptions(self, variation: int) -> tuple[str, ...]:
        colour = COLORS[variation][0]
        return (
            f"screw in the {colour} light bulb",
            f"screw the light bulb from the {colour} holder into the lamp",
            f"pick up the light bulb from the {colour} stand, lift it up to just above the lamp, then screw "
            "it down into the lamp in a clockwise fashion",
            f"put the light bulb from the {colour} casing into the lamp",
        )

    def seated(self, physics: PandaPhysics, bulb: str) -> bool:
        """Whether ``bulb``'s base is in the socket (the geometry of the success test alone)."""
        offset = physics.body_position(bulb) - self.socket_floor()
        bottom = offset[2] - BULB_BASE_HALF
        return bool(np.hypot(offset[0], offset[1]) < SEATED_OFFSET and -0.002 < bottom < SEATED_DEPTH)

    def socket_floor(self) -> np.ndarray:
        """The centre of the socket's floor (world)."""
        return self.origin + np.array([0.0, 0.0, LAMP_HEIGHT])

    def success(self, physics: PandaPhysics) -> bool:
        return self.seated(physics, self.bulb) and physics.nothing_grasped()

    def waypoints(self, physics: PandaPhysics) -> list[Waypoint]:
        glass = physics.body_position(self.bulb) + [0.0, 0.0, GLASS_ABOVE_BASE]
        socket_glass = self.socket_floor() + [0.0, 0.0, BULB_BASE_HALF + GLASS_ABOVE_BASE]
        start = bearing_from_base(socket_glass) + np.pi / 2  # a quarter turn anticlockwise of the middle
        turns = [top_down_quaternion(start - k * np.pi / 2) for k in range(3)]
        over = socket_glass + [0.0, 0.0, SOCKET_DEPTH + CLEAR]
        return [
            Waypoint(glass + ABOVE, turns[0], True, False),
            Waypoint(glass, turns[0], False, True),
            Waypoint(glass + ABOVE, turns[0], False, True),
            Waypoint(over, turns[0], False, False),
            Waypoint(socket_glass + [0.0, 0.0, SOCKET_DEPTH / 2], turns[1], False, True),
            Waypoint(socket_glass + [0.0, 0.0, 0.002], turns[2], True, True),
            Waypoint(socket_glass + ABOVE, turns[2], True, True),
        ]
