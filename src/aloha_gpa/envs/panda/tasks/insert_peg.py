"""insert_onto_square_peg: put the square ring onto the peg of the named colour.

RLBench's ``insert_onto_square_peg`` (20 variations: the target peg's colour, ``colors[variation]``).
As in RLBench, which of the three pegs is the target is drawn per episode, and the other two get two
different colours drawn from the other 19. Three fixed square pegs stand in a row on a base; the
ring is one free body of four boxes, its hole 6 mm wider than a peg (3 mm a side). The base is
turned uniformly in +-180 deg (RLBench's default base rotation; the task does not narrow it) and
the ring turned +-180 deg (its spawn boundary's default).

Success: the ring around the target peg and resting down it, released. Its centre inside the
target peg's footprint (the hole leaves 3 mm a side) and in the peg's lower half, and nothing
grasped. RLBench's condition is the ring detected by all four ``success_detector`` sensors around
the chosen pillar (both forks), without ``NothingGrasped``; the sensors' volumes live in its binary
scene file (``insert_onto_square_peg.ttm``), not in the task code, so how far down they require is
not known here. Without a depth rule a held ring would count the moment its centre passes the peg's
top, with 1.8 cm of the 5 cm peg inside it; this rule asks what RLBench's other placing tasks ask
(released) and a ring down the peg (on the base, or within half the peg of it).

Script: above the ring, grasp it across its outer faces (yaw aligned with it; the fingers stay
outside the ring, so the hole is free for the peg all the way down), lift, above the target peg
(turned square with it), lower onto it (ignore_collisions), release, retreat. The hand cannot hold
one side of this ring as RLBench's does: the open fingers (7.4 cm apart, 2-3 cm thick) need a hole
over 5 cm wide for the inner finger, which would then stand in the peg's way.
"""

from __future__ import annotations

import mujoco
import numpy as np

from aloha_gpa.envs.panda.constants import TABLE_TOP_Z
from aloha_gpa.envs.panda.motion import Waypoint
from aloha_gpa.envs.panda.objects import BOX, place_body, place_free_body, rotate_z, set_color, spawn_points
from aloha_gpa.envs.panda.physics import PandaPhysics
from aloha_gpa.envs.panda.task import COLORS, TaskDefinition, top_down_quaternion

PEGS = ("peg0", "peg1", "peg2")
PEG_SPACING = 0.11
"""m between neighbouring pegs along the base (its local y)."""
PEG_HALF, PEG_HEIGHT = 0.0125, 0.05
BASE_HALF = (0.035, 0.16, 0.01)
BASE_TOP = TABLE_TOP_Z + 2 * BASE_HALF[2]
PEG_TOP = BASE_TOP + PEG_HEIGHT
CLEARANCE = 0.006
"""m: the ring's hole is this much wider than a peg."""
HOLE_HALF = PEG_HALF + CLEARANCE / 2
WALL, RING_HALF_HEIGHT = 0.0125, 0.0125
RING_HALF = HOLE_HALF + WALL
"""The ring's outer half side (5.6 cm across: the fingers close on it from 7.4 cm)."""
GRASP_HEIGHT = RING_HALF_HEIGHT + 0.002
"""m: the TCP above the ring's bottom when grasping it (the fingertips 6.5 mm above the table)."""
TRANSIT = 0.025
"""m: the held ring's bottom above the pegs' tops on the way to the target peg."""
INSERTED = 0.005
"""m: the ring's bottom above the base when it is released around the peg."""
SPAWN_X, SPAWN_Y = (0.06, 0.36), (-0.3, 0.3)
BASE_LOW, BASE_HIGH = np.array([0.12, -0.12]), np.array([0.3, 0.12])
RING_DISTANCE = 0.11
"""m: the ring's centre at least this far outside the base (the open fingers and the 21 cm wide
hand clear the pegs while grasping)."""
NEUTRALS = {"base": (0.35, 0.25, 0.18), "ring": (0.85, 0.8, 0.7)}


def outside_base(point: np.ndarray, centre: np.ndarray, yaw: float) -> float:
    """How far (x, y) ``point`` lies outside the base's footprint (0 inside)."""
    local = rotate_z(np.array([*(point - centre), 0.0]), -yaw)[:2]
    return float(np.linalg.norm(np.maximum(np.abs(local) - BASE_HALF[:2], 0.0)))


class InsertOntoSquarePeg(TaskDefinition):
    name = "insert_onto_square_peg"
    variation_count = 20
    success_variant = (
        "RLBench's (both forks): the ring detected by all four detectors around the target pillar"
    )

    def add_objects(self, spec: mujoco.MjSpec) -> None:
        base = spec.worldbody.add_body(name="peg_base", pos=[0.2, 0.0, TABLE_TOP_Z])
        base.add_geom(
            name="peg_base",
            type=BOX,
            size=list(BASE_HALF),
            pos=[0, 0, BASE_HALF[2]],
            rgba=[*NEUTRALS["base"], 1],
        )
        for index, name in enumerate(PEGS):
            base.add_geom(
                name=name,
                type=BOX,
                size=[PEG_HALF, PEG_HALF, PEG_HEIGHT / 2],
                pos=[0, (index - 1) * PEG_SPACING, 2 * BASE_HALF[2] + PEG_HEIGHT / 2],
            )
        ring = spec.worldbody.add_body(name="ring", pos=[0.2, 0.2, TABLE_TOP_Z + RING_HALF_HEIGHT])
        ring.add_freejoint(name="ring_joint")
        offset = HOLE_HALF + WALL / 2
        walls = (
            ((RING_HALF, WALL / 2), (0, offset)),
            ((RING_HALF, WALL / 2), (0, -offset)),
            ((WALL / 2, HOLE_HALF), (offset, 0)),
            ((WALL / 2, HOLE_HALF), (-offset, 0)),
        )
        for index, ((hx, hy), (x, y)) in enumerate(walls):
            ring.add_geom(
                name=f"ring_wall{index}",
                type=BOX,
                size=[hx, hy, RING_HALF_HEIGHT],
                pos=[x, y, 0],
                mass=0.008,
                rgba=[*NEUTRALS["ring"], 1],
            )

    def initialize(self, physics: PandaPhysics, random: np.random.RandomState, variation: int) -> None:
        self.target = PEGS[random.randint(len(PEGS))]
        others = random.choice([i for i in range(len(COLORS)) if i != variation], size=2, replace=False)
        colours = iter(others)
        for name in PEGS:
            set_color(physics, (name,), COLORS[variation if name == self.target else int(next(colours))][1])
        self.base_centre = random.uniform(BASE_LOW, BASE_HIGH)
        self.base_yaw = random.uniform(-np.pi, np.pi)
        place_body(physics, "peg_base", np.array([*self.base_centre, TABLE_TOP_Z]), self.base_yaw)
        (ring,) = spawn_points(
            random,
            1,
            SPAWN_X,
            SPAWN_Y,
            accept=lambda point: outside_base(point, self.base_centre, self.base_yaw) >= RING_DISTANCE,
        )
        place_free_body(
            physics, "ring", np.array([*ring, TABLE_TOP_Z + RING_HALF_HEIGHT]), random.uniform(-np.pi, np.pi)
        )

    def descriptions(self, variation: int) -> tuple[str, ...]:
        colour = COLORS[variation][0]
        return (
            f"put the ring on the {colour} spoke",
            f"slide the ring onto the {colour} colored spoke",
            f"place the ring onto the {colour} spoke",
        )

    def peg_position(self, name: str) -> np.ndarray:
        """The (x, y) of peg ``name``'s axis."""
        local = np.array([0.0, (PEGS.index(name) - 1) * PEG_SPACING, 0.0])
        return self.base_centre + rotate_z(local, self.base_yaw)[:2]

    def success(self, physics: PandaPhysics) -> bool:
        ring = physics.body_position("ring")
        offset = rotate_z(np.array([*(ring[:2] - self.peg_position(self.target)), 0.0]), -self.base_yaw)
        down = ring[2] < BASE_TOP + PEG_HEIGHT / 2
        return bool(np.all(np.abs(offset[:2]) < PEG_HALF) and down and physics.nothing_grasped())

    def waypoints(self, physics: PandaPhysics) -> list[Waypoint]:
        ring = physics.body_position("ring")
        ring_yaw = 2.0 * np.arctan2(physics.body_quaternion("ring")[3], physics.body_quaternion("ring")[0])
        grasp_yaw = (ring_yaw + np.pi / 4) % (np.pi / 2) - np.pi / 4
        peg_yaw = self.base_yaw + np.pi / 2 * np.round((grasp_yaw - self.base_yaw) / (np.pi / 2))
        grasp = np.array([*ring[:2], TABLE_TOP_Z + GRASP_HEIGHT])
        above_peg = PEG_TOP + TRANSIT + GRASP_HEIGHT
        inserted = np.array([*self.peg_position(self.target), BASE_TOP + INSERTED + GRASP_HEIGHT])
        grasp_quat, peg_quat = top_down_quaternion(grasp_yaw), top_down_quaternion(peg_yaw)
        return [
            Waypoint(grasp + [0.0, 0.0, 0.1], grasp_quat, True, False),
            Waypoint(grasp, grasp_quat, False, True),
            Waypoint(np.array([*grasp[:2], above_peg]), grasp_quat, False, True),
            Waypoint(np.array([*inserted[:2], above_peg]), peg_quat, False, False),
            Waypoint(inserted, peg_quat, True, True),
            Waypoint(np.array([*inserted[:2], above_peg + 0.05]), peg_quat, True, True),
        ]
