"""Keyframes of a demonstration: PerAct's keypoint-discovery heuristic on plain arrays.

Keyframe-based policies (PerAct, RVT, RVT-2) are trained on the few frames of a demo where something
happens, found by ``keypoint_discovery(demo, method='heuristic')`` of PerAct's
``helpers/demo_loading_utils.py``: a frame where the gripper opens or closes, where the arm comes to rest
(every joint velocity within ``stopping_delta``, at most once per ``stop_buffer + 1`` frames), and the last
frame. This module reproduces that rule exactly, quirks included, on joint-velocity and gripper arrays
instead of RLBench ``Demo`` objects. The scripted demos are built to suit it: they move at full speed
between waypoints and dwell at each one, so the heuristic labels exactly the script's waypoints.
"""

from __future__ import annotations

import numpy as np


def _validated(
    joint_velocities: np.ndarray, gripper_open: np.ndarray, stopping_delta: float, stop_buffer: int
) -> tuple[np.ndarray, np.ndarray]:
    """The two arrays as numpy arrays, after checking shapes and parameters (one-line ValueErrors)."""
    velocities, gripper = np.asarray(joint_velocities), np.asarray(gripper_open)
    if velocities.ndim != 2:
        raise ValueError(f"joint_velocities must be 2-D (T, J), got shape {velocities.shape}")
    if velocities.size == 0:
        raise ValueError(f"joint_velocities must be non-empty (T >= 1, J >= 1), got shape {velocities.shape}")
    if gripper.shape != velocities.shape[:1]:
        raise ValueError(f"gripper_open must have shape (T,) = {velocities.shape[:1]}, got {gripper.shape}")
    if not stopping_delta >= 0:
        raise ValueError(f"stopping_delta must be >= 0, got {stopping_delta}")
    if int(stop_buffer) != stop_buffer or stop_buffer < 0:
        raise ValueError(f"stop_buffer must be a non-negative integer, got {stop_buffer}")
    return velocities, gripper


def _stop_candidates(velocities: np.ndarray, gripper: np.ndarray, stopping_delta: float) -> np.ndarray:
    """Per frame, PerAct's ``_is_stopped`` without its buffer test: (T,) bool.

    Frame ``i`` qualifies when every joint velocity is within ``stopping_delta`` and the gripper state is
    the same at ``i - 2 .. i + 1``, with ``i < T - 2`` (which implies PerAct's separate ``next_is_not_final``
    test, ``i != T - 2``). As in PerAct, ``i - 1`` and ``i - 2`` wrap to the end of the demo at ``i = 0, 1``
    (Python's negative indices), so if the demo ends with another gripper state than it starts with, frames
    0 and 1 never qualify.
    """
    length = len(gripper)
    previous, before_previous, following = (np.roll(gripper, shift) for shift in (1, 2, -1))
    no_change = (gripper == following) & (gripper == previous) & (before_previous == previous)
    small = np.all(np.abs(velocities) <= stopping_delta, axis=1)  # np.allclose(v, 0, atol=stopping_delta)
    return small & no_change & (np.arange(length) < length - 2)


def discover_keyframes(
    joint_velocities: np.ndarray, gripper_open: np.ndarray, stopping_delta: float = 0.1, stop_buffer: int = 4
) -> list[int]:
    """Keyframe indices of a demo (T frames of J joint velocities and a gripper state), as PerAct finds them.

    Frame ``i > 0`` is a keyframe when the gripper state differs from frame ``i - 1``, when it is the last
    frame, or when the arm is stopped (see :func:`_stop_candidates`) and no stop was found in the previous
    ``stop_buffer`` frames. A stop at frame 0 is never a keyframe but still starts the buffer. If the last two
    keyframes are adjacent, the penultimate one is dropped. Gripper states are compared exactly.
    """
    velocities, gripper = _validated(joint_velocities, gripper_open, stopping_delta, stop_buffer)
    candidates = _stop_candidates(velocities, gripper, stopping_delta)
    changed = np.concatenate([[False], gripper[1:] != gripper[:-1]])
    keyframes, stopped_buffer, last = [], 0, len(gripper) - 1
    for i in range(len(gripper)):
        stopped = stopped_buffer <= 0 and bool(candidates[i])
        stopped_buffer = stop_buffer if stopped else stopped_buffer - 1
        if i != 0 and (changed[i] or i == last or stopped):
            keyframes.append(i)
    if len(keyframes) > 1 and keyframes[-1] - 1 == keyframes[-2]:
        keyframes.pop(-2)
    return keyframes
