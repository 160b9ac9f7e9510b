"""A toy Panda task defined outside the package, as docs/extending.md shows: touch the marker.

A flat marker lies on the table (red or blue: two variations); the closed gripper moves above it
and down onto it. Success: the TCP within 2 cm above the marker's centre.
"""

from __future__ import annotations

import mujoco
import numpy as np

from aloha_gpa.envs.panda.constants import TABLE_TOP_Z
from aloha_gpa.envs.panda.motion import Waypoint
from aloha_gpa.envs.panda.objects import BOX, place_body
from aloha_gpa.envs.panda.physics import PandaPhysics
from aloha_gpa.envs.panda.task import TaskDefinition, top_down_quaternion

COLOURS = {"red": (0.9, 0.1, 0.1, 1.0), "blue": (0.1, 0.2, 0.9, 1.0)}


class TouchMarker(TaskDefinition):
    name = "touch_marker"
    variation_count = 2
    success_variant = "a toy task of this project's tests (no RLBench counterpart)"
    initial_gripper_open = False

    def add_objects(self, spec: mujoco.MjSpec) -> None:
        marker = spec.worldbody.add_body(name="marker", pos=[0.25, 0.0, TABLE_TOP_Z])
        marker.add_geom(name="marker", type=BOX, size=[0.03, 0.03, 0.002], pos=[0, 0, 0.002])

    def initialize(self, physics: PandaPhysics, random: np.random.RandomState, variation: int) -> None:
        self.colour = tuple(COLOURS)[variation]
        place = np.array([random.uniform(0.15, 0.3), random.uniform(-0.1, 0.1), TABLE_TOP_Z])
        place_body(physics, "marker", place)
        physics.named.model.geom_rgba["marker"] = COLOURS[self.colour]

    def descriptions(self, variation: int) -> tuple[str, ...]:
        return (f"touch the {tuple(COLOURS)[variation]} marker",)

    def success(self, physics: PandaPhysics) -> bool:
        offset = physics.tcp_pose()[:3] - physics.body_position("marker")
        return bool(np.linalg.norm(offset[:2]) < 0.02 and 0.0 <= offset[2] < 0.03)

    def waypoints(self, physics: PandaPhysics) -> list[Waypoint]:
        marker = physics.body_position("marker")
        down = top_down_quaternion()
        return [
            Waypoint(marker + np.array([0.0, 0.0, 0.12]), down, False, False),
            Waypoint(marker + np.array([0.0, 0.0, 0.015]), down, False, True),
        ]
