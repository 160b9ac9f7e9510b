"""Scripted end-effector policies for the two ALOHA tasks (ACT's waypoints, times in seconds).

Each policy reads the true object pose from the first observation, builds one list of timed
waypoints per arm and linearly interpolates position, quaternion and gripper between them, as
ACT's ``scripted_policy.py`` does. Waypoint times are ACT's 50 Hz step numbers divided by 50, so
the same script runs at any control rate.
"""

from __future__ import annotations

import abc
import itertools
from dataclasses import dataclass

import mujoco
import numpy as np

from aloha_gpa import batch as keys
from aloha_gpa.envs.aloha.constants import ARMS

SCRIPT_RATE_HZ = 50
"""The rate ACT's waypoint step numbers were written for."""


@dataclass(frozen=True)
class TimedWaypoint:
    """Where one arm's mocap target and gripper should be at time ``t`` (seconds).

    A knot of a trajectory the script interpolates through, unlike the Panda suite's
    :class:`~aloha_gpa.envs.panda.motion.Waypoint` (an untimed keyframe target that a motion
    planner reaches, with its collision rule): the two scripts share no waypoint type.
    """

    t: float
    xyz: np.ndarray
    quat: np.ndarray
    gripper: float


def rotation(axis: tuple[float, float, float], degrees: float) -> np.ndarray:
    """Quaternion (wxyz) of a rotation about ``axis``."""
    quat = np.empty(4)
    mujoco.mju_axisAngle2Quat(quat, np.asarray(axis, dtype=np.float64), np.deg2rad(degrees))
    return quat


def compose(first: np.ndarray, second: np.ndarray) -> np.ndarray:
    """Quaternion product ``first * second``."""
    out = np.empty(4)
    mujoco.mju_mulQuat(out, first, second)
    return out


def at(step: float, xyz, quat, gripper: float) -> TimedWaypoint:
    """A waypoint at ACT's 50 Hz ``step``."""
    return TimedWaypoint(step / SCRIPT_RATE_HZ, np.asarray(xyz, dtype=np.float64), np.asarray(quat), gripper)


class ScriptedPolicy(abc.ABC):
    """Open-loop waypoint policy producing the 16-D end-effector action.

    Args:
        control_hz: the environment's control rate.
        noise: half-width (m) of uniform noise added to each arm's xyz every step (0 = off).
        seed: seed of the noise.
    """

    def __init__(self, control_hz: int, *, noise: float = 0.0, seed: int | None = None) -> None:
        self.control_hz = control_hz
        self.noise = noise
        self._rng = np.random.default_rng(seed)
        self.trajectories: dict[str, list[TimedWaypoint]] = {}
        self._step = 0

    @abc.abstractmethod
    def waypoints(self, observation: dict[str, np.ndarray]) -> dict[str, list[TimedWaypoint]]:
        """The timed waypoints per arm for the episode whose first observation is given."""

    def reset(self, observation: dict[str, np.ndarray]) -> None:
        """Plan the episode from its first observation (needs ``mocap_pose_*`` and ``env_state``)."""
        self.trajectories = self.waypoints(observation)
        self._step = 0

    def close_times(self) -> dict[str, list[float]]:
        """Per arm, the times (s) at which a closing motion of the gripper ends (open -> closed)."""
        times = {}
        for arm, trajectory in self.trajectories.items():
            times[arm] = [b.t for a, b in itertools.pairwise(trajectory) if a.gripper > b.gripper]
        return times

    def _interpolate(self, trajectory: list[TimedWaypoint], t: float) -> np.ndarray:
        times = [w.t for w in trajectory]
        index = min(max(int(np.searchsorted(times, t, side="right")) - 1, 0), len(trajectory) - 2)
        current, following = trajectory[index], trajectory[index + 1]
        fraction = min((t - current.t) / (following.t - current.t), 1.0)
        xyz = current.xyz + (following.xyz - current.xyz) * fraction
        quat = current.quat + (following.quat - current.quat) * fraction
        gripper = current.gripper + (following.gripper - current.gripper) * fraction
        if self.noise:
            xyz = xyz + self._rng.uniform(-self.noise, self.noise, 3)
        return np.concatenate([xyz, quat, [gripper]])

    def __call__(self) -> np.ndarray:
        """The action for the next control step."""
        if not self.trajectories:
            raise RuntimeError("call reset(first_observation) before asking for actions")
        t = self._step / self.control_hz
        self._step += 1
        return np.concatenate([self._interpolate(self.trajectories[arm], t) for arm in ARMS])


class TransferCubePolicy(ScriptedPolicy):
    """Right arm picks the cube and carries it to the meeting point; left arm takes it over."""

    meet_xyz = np.array([0.0, 0.5, 0.25])

    def waypoints(self, observation: dict[str, np.ndarray]) -> dict[str, list[TimedWaypoint]]:
        left, right = observation["mocap_pose_left"], observation["mocap_pose_right"]
        cube = observation[keys.ENV_STATE][:3]
        pick = compose(right[3:], rotation((0, 1, 0), -60))
        meet_left = rotation((1, 0, 0), 90)
        identity = np.array([1.0, 0.0, 0.0, 0.0])
        meet = self.meet_xyz
        return {
            "left": [
                at(0, left[:3], left[3:], 0),  # sleep
                at(100, meet + [-0.1, 0, -0.02], meet_left, 1),  # approach the meeting point
                at(260, meet + [0.02, 0, -0.02], meet_left, 1),  # move to the meeting point
                at(310, meet + [0.02, 0, -0.02], meet_left, 0),  # close the gripper
                at(360, meet + [-0.1, 0, -0.02], identity, 0),  # move left
                at(400, meet + [-0.1, 0, -0.02], identity, 0),  # stay
            ],
            "right": [
                at(0, right[:3], right[3:], 0),  # sleep
                at(90, cube + [0, 0, 0.08], pick, 1),  # approach the cube
                at(130, cube + [0, 0, -0.015], pick, 1),  # go down
                at(170, cube + [0, 0, -0.015], pick, 0),  # close the gripper
                at(200, meet + [0.05, 0, 0], pick, 0),  # approach the meeting point
                at(220, meet, pick, 0),  # move to the meeting point
                at(310, meet, pick, 1),  # open the gripper
                at(360, meet + [0.1, 0, 0], pick, 1),  # move right
                at(400, meet + [0.1, 0, 0], pick, 1),  # stay
            ],
        }


class InsertionPolicy(ScriptedPolicy):
    """Left arm picks the socket, right arm the peg; they meet in the air and insert."""

    meet_xyz = np.array([0.0, 0.5, 0.15])
    lift_right = 0.00715

    def waypoints(self, observation: dict[str, np.ndarray]) -> dict[str, list[TimedWaypoint]]:
        left, right = observation["mocap_pose_left"], observation["mocap_pose_right"]
        peg, socket = observation[keys.ENV_STATE][:3], observation[keys.ENV_STATE][7:10]
        pick_right = compose(right[3:], rotation((0, 1, 0), -60))
        pick_left = compose(right[3:], rotation((0, 1, 0), 60))
        meet, lift = self.meet_xyz, self.lift_right
        return {
            "left": [
                at(0, left[:3], left[3:], 0),  # sleep
                at(120, socket + [0, 0, 0.08], pick_left, 1),  # approach the socket
                at(170, socket + [0, 0, -0.03], pick_left, 1),  # go down
                at(220, socket + [0, 0, -0.03], pick_left, 0),  # close the gripper
                at(285, meet + [-0.1, 0, 0], pick_left, 0),  # approach the meeting point
                at(340, meet + [-0.05, 0, 0], pick_left, 0),  # insertion
                at(400, meet + [-0.05, 0, 0], pick_left, 0),  # stay
            ],
            "right": [
                at(0, right[:3], right[3:], 0),  # sleep
                at(120, peg + [0, 0, 0.08], pick_right, 1),  # approach the peg
                at(170, peg + [0, 0, -0.03], pick_right, 1),  # go down
                at(220, peg + [0, 0, -0.03], pick_right, 0),  # close the gripper
                at(285, meet + [0.1, 0, lift], pick_right, 0),  # approach the meeting point
                at(340, meet + [0.05, 0, lift], pick_right, 0),  # insertion
                at(400, meet + [0.05, 0, lift], pick_right, 0),  # stay
            ],
        }


POLICIES: dict[str, type[ScriptedPolicy]] = {
    "transfer_cube": TransferCubePolicy,
    "insertion": InsertionPolicy,
}
"""Scripted policy class per task."""
