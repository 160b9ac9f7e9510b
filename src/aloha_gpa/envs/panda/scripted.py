"""Running a task's waypoint script through the motion layer (the scripted demonstrations).

``run_script`` resets the continuous environment with a seed (and variation), executes the
task's waypoints, and returns what a recording needs: the waypoints, the frames at which PerAct's
heuristic should find keyframes, each keyframe's action, and whether the episode succeeded.
"""

from __future__ import annotations

from dataclasses import dataclass

import dm_env
import numpy as np

from aloha_gpa.envs.panda.motion import MotionController, MotionError, StepCallback, Waypoint


@dataclass
class ScriptResult:
    """One scripted episode.

    Attributes:
        waypoints: the script's waypoints, in order.
        keyframe_steps: frames where the arm came to rest at a waypoint or the gripper changed.
        keyframe_actions: (K, 9) RVT actions: the waypoint's pose and gripper state, and the
            ``ignore_collisions`` flag of the path *into* that keyframe (not the input frame's).
        success: the task's success test at the last frame.
        failure: why the script stopped early (an unreachable pose, a failed move), else ``""``.
        frames: number of frames (steps + 1).
    """

    waypoints: list[Waypoint]
    keyframe_steps: list[int]
    keyframe_actions: np.ndarray
    success: bool
    failure: str
    frames: int


def run_script(
    env,
    seed: int,
    variation: int | None = None,
    on_step: StepCallback | None = None,
    on_reset: StepCallback | None = None,
) -> ScriptResult:
    """Reset ``env`` (a continuous Panda environment) with ``seed`` and run its task's script.

    ``on_reset(time_step)`` sees the first frame, ``on_step(time_step)`` every later one.
    """
    task = env.task
    task.begin_episode(seed, variation)
    time_step: dm_env.TimeStep = env.reset()
    if on_reset is not None:
        on_reset(time_step)
    controller = MotionController(env, on_step=on_step)
    controller.reset()
    waypoints = task.definition.waypoints(env.physics)
    steps: list[int] = []
    actions: list[np.ndarray] = []
    failure = ""
    for index, waypoint in enumerate(waypoints):
        gripper_before = controller.gripper_command
        try:
            frames = controller.execute(waypoint, last=index == len(waypoints) - 1)
        except MotionError as error:
            failure = f"waypoint {index}: {error}"
            break
        steps.append(frames[0])
        actions.append(np.concatenate([waypoint.action()[:7], [gripper_before, waypoint.ignore_collisions]]))
        if len(frames) > 1:  # the gripper changed there: a second keyframe, same pose, moved in place
            steps.append(frames[1])
            actions.append(np.concatenate([waypoint.action()[:8], [1.0]]))
        task.keyframe_index = len(steps)
    success = not failure and task.definition.success(env.physics)
    actions_array = np.array(actions).reshape(-1, 9)
    return ScriptResult(waypoints, steps, actions_array, bool(success), failure, controller.frame + 1)
