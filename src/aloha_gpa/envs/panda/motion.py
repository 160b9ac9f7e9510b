"""The motion layer: TCP waypoints -> timed joint paths -> steps of the continuous environment.

Every move is planned in the TCP space (a straight line, or retract / transit / descend when a
collision-aware move's straight line would hit the scene), turned into joint targets by warm-started
IK at the control rate, and sent with velocity feed-forward so the servo does not lag. The timing is
designed for PerAct's keyframe heuristic (atol 0.1 rad/s, a 4-frame stop buffer), so that it finds
exactly one keyframe where the arm comes to rest at a waypoint and one where the gripper changes:

- a move keeps its fastest joint at ``CRUISE`` of its speed limit until its last step (unless the
  TCP's own speed limits bind), and the arm comes to rest
  (every joint under ``REST_SPEED``) within about a millimetre of the target: the *stop frame*;
- after the stop frame the arm dwells ``DWELL_STEPS`` steps (inside the heuristic's buffer); a
  gripper change starts on the second of them, so the stop frame's gripper window stays constant;
- the next move starts right after, so the arm is moving again before the buffer runs out.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass

import dm_env
import mujoco
import numpy as np

from aloha_gpa.envs.panda.constants import CONTROL_HZ
from aloha_gpa.envs.panda.kinematics import Kinematics, quaternion_error

REST_SPEED = 0.1
"""rad/s: the arm is at rest when every joint is slower (PerAct's ``stopping_delta``)."""
MAX_JOINT_SPEED = np.array([0.6] * 4 + [0.9] * 3)
"""rad/s: the fastest each joint is commanded. Against their torque limits (87 / 12 N m) the joints'
own damping (100 / 10 N m s) caps them at 0.87 / 1.2 rad/s; faster, the servo saturates and the
TCP leaves its line."""
CRUISE = 0.8
"""Moves run the fastest joint at this fraction of its ``MAX_JOINT_SPEED`` (0.48 / 0.72 rad/s): far
above PerAct's 0.1 rad/s stop threshold on every step but the first and last."""
DENSE_STEP = 0.005
DENSE_ANGLE = np.deg2rad(2.0)
"""Path samples solved by IK before timing: every 5 mm and 2 deg."""
TCP_SPEED = 0.3
"""m/s: the TCP's cruise speed."""
ROTATION_SPEED = 1.5
"""rad/s: the TCP's cruise angular speed."""
DWELL_STEPS = 3
"""Steps held after a stop frame (the heuristic's 4-frame buffer covers them)."""
MAX_DWELL_STEPS = 8
"""A gripper change that takes longer extends the dwell up to this many steps, else the move failed."""
SETTLE_STEPS = 25
"""At most this many steps after a move for the arm to come to rest, else the move failed."""
SAFE_HEIGHT = 0.15
"""m above the highest of the start and target: the transit height of a collision-aware detour."""


class MotionError(RuntimeError):
    """A pose is unreachable, or no path to it is free of collisions, or the arm did not settle."""


@dataclass(frozen=True)
class Waypoint:
    """A TCP target and what happens there.

    Attributes:
        position: TCP position (3,), metres, world frame.
        quaternion: TCP orientation (4,), wxyz.
        gripper_open: the gripper's state once the waypoint is reached (changed at the waypoint).
        ignore_collisions: ``True``: go in a straight TCP line (contact moves); ``False``: a path
            checked against the scene (a detour over the obstacles when the straight line collides).
    """

    position: np.ndarray
    quaternion: np.ndarray
    gripper_open: bool
    ignore_collisions: bool

    def action(self) -> np.ndarray:
        """RVT's 9-D keyframe action ``[x, y, z, qw, qx, qy, qz, gripper_open, ignore_collisions]``."""
        return np.concatenate(
            [self.position, self.quaternion, [float(self.gripper_open), float(self.ignore_collisions)]]
        )

    @classmethod
    def from_action(cls, action: np.ndarray) -> Waypoint:
        """The inverse of :meth:`action`; the quaternion is normalised, flags thresholded at 0.5."""
        action = np.asarray(action, dtype=float)
        quaternion = action[3:7] / np.linalg.norm(action[3:7])
        return cls(action[:3].copy(), quaternion, bool(action[7] > 0.5), bool(action[8] > 0.5))


def _slerp(start: np.ndarray, end: np.ndarray, fraction: float) -> np.ndarray:
    """The rotation ``fraction`` of the way from ``start`` to ``end`` (wxyz) on the shortest arc."""
    conjugate, local = np.empty(4), np.empty(4)
    mujoco.mju_negQuat(conjugate, start)
    mujoco.mju_mulQuat(local, conjugate, end)
    if local[0] < 0:
        local = -local
    velocity = np.empty(3)
    mujoco.mju_quat2Vel(velocity, local, 1.0)
    out = np.array(start, dtype=float)
    mujoco.mju_quatIntegrate(out, velocity, fraction)
    return out / np.linalg.norm(out)


class Planner:
    """Joint paths between TCP poses: IK per control step, collision checks on a scratch copy."""

    def __init__(self, model: mujoco.MjModel, robot_bodies: frozenset[int]) -> None:
        self.kinematics = Kinematics(model)
        self.model = model
        self.robot_bodies = robot_bodies
        self._check = mujoco.MjData(model)

    def _polyline_path(self, q_start: np.ndarray, points: list[np.ndarray], quats: tuple) -> np.ndarray:
        """Joint targets (N, 7), one per control step, along ``points`` (rotation slerped by path
        fraction), timed so that on every stretch the fastest joint moves at ``CRUISE`` of its
        ``MAX_JOINT_SPEED`` unless the TCP's own speed limits bind; half speed on the first and
        last step."""
        lengths = [float(np.linalg.norm(b - a)) for a, b in itertools.pairwise(points)]
        total = max(sum(lengths), 1e-12)
        angle = float(np.linalg.norm(quaternion_error(quats[1], quats[0])))
        samples = max(8, int(np.ceil(total / DENSE_STEP)), int(np.ceil(angle / DENSE_ANGLE)))
        fractions = np.linspace(0.0, 1.0, samples + 1)
        dense = self._ik_samples(q_start, points, lengths, quats, fractions)
        joint_time = (np.abs(np.diff(dense, axis=0)) / (CRUISE * MAX_JOINT_SPEED)).max(axis=1)
        tcp_time = np.diff(fractions) * max(total / TCP_SPEED, angle / ROTATION_SPEED)
        times = np.concatenate([[0.0], np.cumsum(np.maximum(joint_time, tcp_time))])
        steps = max(2, int(np.ceil(times[-1] * CONTROL_HZ)))
        speed = np.ones(steps)
        speed[0] = speed[-1] = 0.5
        targets = np.cumsum(speed) / speed.sum() * times[-1]
        path = np.stack([np.interp(targets, times, column) for column in dense.T], axis=1)
        path[-1] = dense[-1]  # the goal's own IK solution, exactly
        return path

    def _ik_samples(self, q_start, points, lengths, quats, fractions: np.ndarray) -> np.ndarray:
        """Warm-started IK at each path fraction (the first row: ``q_start``)."""
        q, samples = q_start, [q_start]
        for fraction in fractions[1:]:
            position = _along(points, lengths, fraction * sum(lengths))
            solution = self.kinematics.solve(position, _slerp(quats[0], quats[1], fraction), q)
            if not solution.success:
                raise MotionError(
                    f"unreachable TCP pose {np.round(position, 3).tolist()} on the path to "
                    f"{np.round(points[-1], 3).tolist()}"
                )
            q = solution.qpos
            samples.append(q)
        return np.array(samples)

    def collides(self, data: mujoco.MjData, path: np.ndarray, held: set[int]) -> bool:
        """Whether the arm, anywhere on ``path``, touches a non-robot body other than ``held``."""
        check = self._check
        check.qpos[:], check.qvel[:] = data.qpos, 0.0
        index = self.kinematics.qpos_index
        body = self.model.geom_bodyid
        for q in path:
            check.qpos[index] = q
            mujoco.mj_fwdPosition(self.model, check)
            for contact in check.contact[: check.ncon]:
                a, b = int(body[contact.geom1]), int(body[contact.geom2])
                robot_a, robot_b = a in self.robot_bodies, b in self.robot_bodies
                if robot_a != robot_b and (b if robot_a else a) not in held:
                    return True
        return False

    def plan(self, data: mujoco.MjData, q_start: np.ndarray, target: Waypoint, held: set[int]) -> np.ndarray:
        """Joint targets (N, 7), one per control step, from ``q_start`` to ``target``'s pose."""
        start, start_quat = self.kinematics.forward(q_start)
        quats = (start_quat, np.asarray(target.quaternion, dtype=float))
        goal = np.asarray(target.position, dtype=float)
        path = self._polyline_path(q_start, [start, goal], quats)
        # the goal pose itself may touch (a grasp, a press): only the way there is checked
        if target.ignore_collisions or not self.collides(data, path[:-1], held):
            return path
        height = max(start[2], goal[2]) + SAFE_HEIGHT
        detour = [start, np.array([*start[:2], height]), np.array([*goal[:2], height]), goal]
        path = self._polyline_path(q_start, detour, quats)
        if self.collides(data, path[:-1], held):
            raise MotionError(f"no collision-free path to {np.round(goal, 3).tolist()}")
        return path


def _along(points: list[np.ndarray], lengths: list[float], distance: float) -> np.ndarray:
    for a, b, length in zip(points[:-1], points[1:], lengths, strict=True):
        if distance <= length or b is points[-1]:
            return a + (b - a) * (min(distance, length) / max(length, 1e-12))
        distance -= length
    return points[-1]


StepCallback = Callable[[dm_env.TimeStep], None]


class MotionController:
    """Executes waypoints on a continuous Panda environment, calling ``on_step`` after every step.

    ``frame`` counts the environment steps since the reset (frame 0 is the reset's observation);
    :meth:`execute` returns the frames that PerAct's heuristic should label as keyframes.
    """

    def __init__(self, env, on_step: StepCallback | None = None) -> None:
        self.env = env
        physics = env.physics
        self.planner = Planner(physics.model.ptr, physics.robot_body_ids)
        self.on_step = on_step
        self.frame = 0
        self.gripper_command = float(physics.gripper_open())
        model = physics.model.ptr
        # s: each arm servo's velocity lag (joint damping / position gain); commanding
        # q + lag * dq/dt cancels it
        self.feedforward = model.dof_damping[physics.arm_dof_index] / model.actuator_gainprm[:7, 0]

    def reset(self) -> None:
        """Start counting frames at a new episode (call right after the environment's reset)."""
        self.frame = 0
        self.gripper_command = float(self.env.physics.gripper_open())

    def _step(self, joint_target: np.ndarray) -> dm_env.TimeStep:
        time_step = self.env.step(np.concatenate([joint_target, [self.gripper_command]]))
        self.frame += 1
        if self.on_step is not None:
            self.on_step(time_step)
        return time_step

    def execute(self, waypoint: Waypoint, last: bool = False) -> list[int]:
        """Move to ``waypoint``, come to rest, change the gripper there; the keyframe frames.

        ``last``: the episode's final waypoint: no dwell after its stop (or its gripper change).
        """
        physics = self.env.physics
        held = physics.grasped_bodies()
        q_start = physics.joint_positions()
        path = self.planner.plan(physics.data.ptr, q_start, waypoint, held)
        velocity = np.gradient(np.vstack([q_start, path]), axis=0)[1:] * CONTROL_HZ
        velocity[-1] = 0.0
        for target, speed in zip(path, velocity, strict=True):
            self._step(target + self.feedforward * speed)
        final = path[-1]
        for _ in range(SETTLE_STEPS):
            if np.abs(physics.joint_velocities()).max() < REST_SPEED:
                break
            self._step(final)
        else:
            raise MotionError(f"the arm did not come to rest within {SETTLE_STEPS} steps of the path")
        keyframes = [self.frame]
        changes_gripper = float(waypoint.gripper_open) != self.gripper_command
        if changes_gripper or not last:
            gripper = float(waypoint.gripper_open) if changes_gripper else None
            keyframes += self._dwell(final, gripper, stop_at_change=last)
        return keyframes

    def _dwell(self, hold: np.ndarray, gripper: float | None, stop_at_change: bool) -> list[int]:
        """Hold ``hold`` after a stop frame; returns the frame where the gripper state changed.

        The gripper is switched from the dwell's second step (so the stop frame's gripper window
        holds). The dwell lasts ``DWELL_STEPS``, or until the gripper state has changed if that takes
        longer, so the next move starts at most one frame after the change. ``stop_at_change``:
        end at the change (the episode's last frame must be its last keyframe).
        """
        physics = self.env.physics
        keyframes: list[int] = []
        before = physics.gripper_open()
        for step in range(MAX_DWELL_STEPS):
            if step == 1 and gripper is not None:
                self.gripper_command = gripper
            self._step(hold)
            if not keyframes and physics.gripper_open() != before:
                keyframes.append(self.frame)
                if stop_at_change:
                    break
            if step + 1 >= DWELL_STEPS and (gripper is None or keyframes):
                break
        if gripper is not None and not keyframes:
            raise MotionError(f"the gripper did not change state within {MAX_DWELL_STEPS} steps")
        return keyframes
