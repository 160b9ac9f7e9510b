"""The keyframe oracle: each scripted demo's keyframe actions replayed in the keyframe environment.

Episode ``i`` takes its seed as recording does (the first of ``seed + i``, ``seed + i + N``, ...
whose script succeeds) and variation ``i mod count``; the demo's 9-D keyframe actions are then
stepped through ``aloha_gpa/Panda-<Task>-v0`` reset with the same seed and variation. Success
of every replay is the proof that the action interface can solve the task.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from aloha_gpa.data.keyframe.generate import demo_seeds
from aloha_gpa.evaluation.results import EVAL_SEED, write_info
from aloha_gpa.evaluation.stats import success_rate


@dataclass(frozen=True)
class ReplayRecord:
    """One replayed demo: its seed and variation, the outcome, the keyframes stepped, any failure."""

    index: int
    seed: int
    variation: int
    success: bool
    keyframes: int
    failure: str
    seconds: float


@dataclass
class KeyframeOracleResult:
    """All replays of one task."""

    task: str
    first_seed: int
    records: list[ReplayRecord] = field(default_factory=list)
    script_failures: int = 0

    def summary(self) -> dict[str, Any]:
        return success_rate(sum(r.success for r in self.records), len(self.records))

    def write(self, folder: Path) -> Path:
        """``folder/eval_info.json``: the summary and every record."""
        payload = {
            "task": self.task,
            "policy": "keyframe_oracle",
            "first_seed": self.first_seed,
            "script_failures": self.script_failures,
            "summary": self.summary(),
            "episodes": [asdict(r) for r in self.records],
        }
        return write_info(folder, payload)

    def format_table(self) -> str:
        summary = self.summary()
        low, high = summary["ci95"]
        failures = [
            f"  seed {r.seed} (variation {r.variation}): {r.failure}" for r in self.records if r.failure
        ]
        lines = [
            f"keyframe oracle on {self.task}: {summary['successes']}/{summary['episodes']} replays succeed "
            f"({summary['rate']:.0%}, 95% CI {low:.0%}-{high:.0%}); "
            f"{self.script_failures} failed script seeds skipped",
            *failures,
        ]
        return "\n".join(lines)


def keyframe_oracle(
    task: str, episodes: int = 25, seed: int = EVAL_SEED, show_progress: bool = True
) -> KeyframeOracleResult:
    """Replay ``episodes`` scripted demos of ``task`` through the keyframe environment."""
    from aloha_gpa import envs
    from aloha_gpa.envs.panda.keyframe_env import KeyframeEnv
    from aloha_gpa.envs.panda.scripted import run_script

    if episodes < 1:
        raise ValueError(f"episodes: expected >= 1, got {episodes}")
    script_env = envs.load(task, cameras=())
    replay_env = KeyframeEnv(task, cameras=())
    count = envs.suite_of(task).variation_count(task)
    result = KeyframeOracleResult(task, seed)
    for index in tqdm(range(episodes), desc=f"oracle {task}", unit="episode", disable=not show_progress):
        variation = index % count
        for episode_seed in demo_seeds(seed, index, episodes):
            script = run_script(script_env, episode_seed, variation=variation)
            if script.success:
                break
            result.script_failures += 1
        else:
            tried = demo_seeds(seed, index, episodes)
            raise RuntimeError(f"{task} variation {variation}: no successful script in seeds {tried}")
        result.records.append(replay(replay_env, index, episode_seed, variation, script.keyframe_actions))
    replay_env.close()
    return result


def replay(env, index: int, seed: int, variation: int, actions: np.ndarray) -> ReplayRecord:
    """Step the 9-D keyframe ``actions`` through ``env`` (a ``KeyframeEnv``) reset with ``seed`` and
    ``variation``, until they run out or the episode ends."""
    start = time.perf_counter()
    _, info = env.reset(seed=seed, options={"variation": variation})
    for action in actions:
        _, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    success, keyframes, failure = bool(info["is_success"]), info["keyframe"], info["failure"]
    return ReplayRecord(index, seed, variation, success, keyframes, failure, time.perf_counter() - start)
