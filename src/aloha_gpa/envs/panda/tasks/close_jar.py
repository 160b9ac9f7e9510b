"""close_jar: pick the lid up from the table and put it on the jar of the named colour.

RLBench's ``close_jar`` (20 variations: the target jar's colour, ``colors[variation]``; the other
jar gets one of the 19 other colours, drawn per episode; as in RLBench the target is jar
``variation % 2``). Success, as stepjam's master and the PerAct fork (``MohitShridhar/RLBench``,
branch ``peract``): the lid inside a region up to 5 cm above the target jar's top (its centre within
2 cm of the jar's axis), and nothing grasped. The RLBench commit RVT pins
(``buttomnutstoast/RLBench@587a6a0e``) drops ``NothingGrasped``, so a lid held above the jar counts
there; not here. There is no thread: the lid is a free short cylinder that rests on the jar's neck.
Each jar is a fixed solid cylinder with a narrower neck; the jars and the lid are spawned apart,
each uniformly in the spawn area. RLBench turns the task base +-108 deg (``0.6 pi``) before it spawns
the jars in their boundary; jars and lid are round and placed independently here, so a turn of
their layout would add nothing the placement does not already draw.
"""

from __future__ import annotations

import mujoco
import numpy as np

from aloha_gpa.envs.panda.constants import TABLE_TOP_Z
from aloha_gpa.envs.panda.motion import Waypoint
from aloha_gpa.envs.panda.objects import CYLINDER, place_body, place_free_body, set_color, spawn_points
from aloha_gpa.envs.panda.physics import PandaPhysics
from aloha_gpa.envs.panda.task import COLORS, TaskDefinition, top_down_quaternion

JARS = ("jar0", "jar1")
JAR_RADIUS, JAR_BODY_HEIGHT = 0.04, 0.09
NECK_RADIUS, NECK_HEIGHT = 0.026, 0.01
JAR_TOP = TABLE_TOP_Z + JAR_BODY_HEIGHT + NECK_HEIGHT
LID_RADIUS, LID_HALF_HEIGHT = 0.028, 0.0125
LID_RGB = (0.85, 0.8, 0.7)
GRASP_HEIGHT = 0.0145
"""m above the table: the TCP when grasping the lid (the fingertips 6 mm above the table)."""
SUCCESS_HEIGHT, SUCCESS_RADIUS = 0.05, 0.02
"""The success region: the lid's centre up to 5 cm above the jar's top, within 2 cm of its axis."""
SPAWN_X, SPAWN_Y = (0.06, 0.34), (-0.28, 0.28)
JAR_SPACING, LID_SPACING = 0.15, 0.19
"""Minimum centre distances: jar to jar (the open fingers beside the other jar when placing), and
lid to jar (the hand, 21 cm wide, beside a jar while the fingers grasp the lid)."""
TRANSIT_CLEARANCE = 0.08
"""m: the held lid's bottom above the jar's top during the transit."""


class CloseJar(TaskDefinition):
    name = "close_jar"
    variation_count = 20
    success_variant = (
        "stepjam master's and the PerAct fork's: the lid inside the sensor 5 cm above the target jar, "
        "and NothingGrasped (RVT's pinned commit drops NothingGrasped)"
    )

    def add_objects(self, spec: mujoco.MjSpec) -> None:
        for name in JARS:
            jar = spec.worldbody.add_body(name=name, pos=[0.2, 0.0, TABLE_TOP_Z])
            jar.add_geom(
                name=f"{name}_body",
                type=CYLINDER,
                size=[JAR_RADIUS, JAR_BODY_HEIGHT / 2, 0],
                pos=[0, 0, JAR_BODY_HEIGHT / 2],
            )
            jar.add_geom(
                name=f"{name}_neck",
                type=CYLINDER,
                size=[NECK_RADIUS, NECK_HEIGHT / 2, 0],
                pos=[0, 0, JAR_BODY_HEIGHT + NECK_HEIGHT / 2],
            )
        lid = spec.worldbody.add_body(name="lid", pos=[0.2, 0.2, TABLE_TOP_Z + LID_HALF_HEIGHT])
        lid.add_freejoint(name="lid_joint")
        lid.add_geom(
            name="lid", type=CYLINDER, size=[LID_RADIUS, LID_HALF_HEIGHT, 0], mass=0.03, rgba=[*LID_RGB, 1]
        )

    def initialize(self, physics: PandaPhysics, random: np.random.RandomState, variation: int) -> None:
        self.target = JARS[variation % 2]
        distractor = int(random.choice([i for i in range(len(COLORS)) if i != variation]))
        *jars, lid = spawn_points(random, 3, SPAWN_X, SPAWN_Y, (0.0, JAR_SPACING, LID_SPACING))
        for name, point in zip(JARS, jars, strict=True):
            colour = variation if name == self.target else distractor
            place_body(physics, name, np.array([*point, TABLE_TOP_Z]))
            set_color(physics, (f"{name}_body", f"{name}_neck"), COLORS[colour][1])
        place_free_body(physics, "lid", np.array([*lid, TABLE_TOP_Z + LID_HALF_HEIGHT]))

    def descriptions(self, variation: int) -> tuple[str, ...]:
        colour = COLORS[variation][0]
        return (
            f"close the {colour} jar",
            f"screw on the {colour} jar lid",
            f"grasping the lid, lift it from the table and use it to seal the {colour} jar",
            f"pick up the lid from the table and put it on the {colour} jar",
        )

    def success(self, physics: PandaPhysics) -> bool:
        offset = physics.body_position("lid") - physics.body_position(self.target)
        height = offset[2] - (JAR_TOP - TABLE_TOP_Z)
        inside = np.linalg.norm(offset[:2]) < SUCCESS_RADIUS and 0.0 < height < SUCCESS_HEIGHT
        return bool(inside and physics.nothing_grasped())

    def waypoints(self, physics: PandaPhysics) -> list[Waypoint]:
        lid = physics.body_position("lid")
        lid[2] = TABLE_TOP_Z + GRASP_HEIGHT
        jar = physics.body_position(self.target)
        place = np.array([*jar[:2], JAR_TOP + GRASP_HEIGHT + 0.002])  # the lid 2 mm above the neck
        transit = JAR_TOP + TRANSIT_CLEARANCE + GRASP_HEIGHT
        quat = top_down_quaternion(0.0)
        return [
            Waypoint(lid + [0.0, 0.0, 0.1], quat, True, False),
            Waypoint(lid, quat, False, True),
            Waypoint(np.array([*lid[:2], transit]), quat, False, True),
            Waypoint(np.array([*place[:2], transit]), quat, False, False),
            Waypoint(place, quat, True, True),
            Waypoint(place + [0.0, 0.0, 0.1], quat, True, True),
        ]
