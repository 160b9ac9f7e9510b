"""Bimanual insertion: the left arm grasps the socket, the right arm the peg, and the peg goes in.

Reward stages (ACT's, from unordered contact pairs):
  1 the left finger touches the socket and the right finger touches the peg;
  2 both grasped and neither object touches the table;
  3 the peg touches the socket and neither object touches the table;
  4 the peg touches the pin inside the socket.
Strict success: the peg touches the pin while neither object touches the table, for
``STRICT_HOLD_S`` seconds (the legacy rule also counts a pin touch with objects on the table).
"""

from __future__ import annotations

import numpy as np

from aloha_gpa.envs.aloha.base import AlohaTask, Contacts, pair
from aloha_gpa.envs.aloha.constants import INSERTION_RANGES, TABLE_GEOM, finger_geom

PEG_GEOM = "red_peg"
PIN_GEOM = "pin"
SOCKET_GEOMS = ("socket-1", "socket-2", "socket-3", "socket-4")
LEFT_FINGER = finger_geom("left", "left")
RIGHT_FINGER = finger_geom("right", "right")
IDENTITY_QUAT = np.array([1.0, 0.0, 0.0, 0.0])


class InsertionTask(AlohaTask):
    """Bimanual peg insertion (ACT's ``sim_insertion``)."""

    name = "insertion"

    def sample_env_state(self) -> np.ndarray:
        """Peg then socket, positions uniform in ``INSERTION_RANGES``, identity orientations."""
        poses = []
        for body in ("peg", "socket"):
            low, high = np.array(INSERTION_RANGES[body]).T
            poses.append(np.concatenate([self.random.uniform(low, high), IDENTITY_QUAT]))
        return np.concatenate(poses)

    def stage(self, contacts: Contacts) -> int:
        if pair(PEG_GEOM, PIN_GEOM) in contacts:
            return 4
        off_table = not self._objects_on_table(contacts)
        if off_table and any(pair(PEG_GEOM, s) in contacts for s in SOCKET_GEOMS):
            return 3
        left_grasp = any(pair(LEFT_FINGER, s) in contacts for s in SOCKET_GEOMS)
        right_grasp = pair(RIGHT_FINGER, PEG_GEOM) in contacts
        if left_grasp and right_grasp:
            return 2 if off_table else 1
        return 0

    def strict_condition(self, contacts: Contacts) -> bool:
        return pair(PEG_GEOM, PIN_GEOM) in contacts and not self._objects_on_table(contacts)

    @staticmethod
    def _objects_on_table(contacts: Contacts) -> bool:
        return any(pair(geom, TABLE_GEOM) in contacts for geom in (PEG_GEOM, *SOCKET_GEOMS))
