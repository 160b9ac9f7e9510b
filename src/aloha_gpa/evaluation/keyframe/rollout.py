"""Evaluating a keyframe policy in the Panda keyframe environments: success per task and on average.

Episode ``i`` of a task uses seed ``seed + i`` and variation ``i mod count`` (RLBench cycles the
variations too); each episode runs until success, a failed move, or ``MAX_KEYFRAMES`` keyframes.
RLBench repeats an evaluation because its planner is random; ours is deterministic per seed, so an
interval narrows with more seeds, not repeats. Rates carry 95% Wilson intervals; the average is
the mean of the per-task rates (RVT's number), with the pooled count's interval beside it.

Each finished episode goes to a journal (``evaluation.journal``): a rerun of the same checkpoint
and seed runs only the missing episodes and gives the result an uninterrupted run gives.
"""

from __future__ import annotations

import time
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
from tqdm import tqdm

from aloha_gpa.data.keyframe.dataset import fuse_point_cloud
from aloha_gpa.evaluation.journal import EpisodeJournal
from aloha_gpa.evaluation.results import EVAL_SEED, rate_line, write_info
from aloha_gpa.evaluation.stats import success_rate
from aloha_gpa.models.keyframe.policy import KeyframePolicy, KeyframePrediction


@dataclass(frozen=True)
class KeyframeEpisodeRecord:
    """One evaluation episode: where it ran, how it ended, the keyframes it took."""

    task: str
    index: int
    seed: int
    variation: int
    success: bool
    keyframes: int
    failure: str
    seconds: float


class KeyframeStepLogger(Protocol):
    """What ``evaluate_keyframes`` tells a recorder (``viz.KeyframeRolloutLogger``)."""

    def begin_episode(self, name: str, *, task: str, seed: int, variation: int, description: str) -> None: ...
    def log_step(self, step: int, batch: dict, prediction: KeyframePrediction, info: dict) -> None: ...


@dataclass
class KeyframeEvalResult:
    """Every episode of a keyframe evaluation, and what was evaluated."""

    policy: str
    checkpoint: str
    first_seed: int
    records: list[KeyframeEpisodeRecord] = field(default_factory=list)

    @property
    def tasks(self) -> list[str]:
        return list(dict.fromkeys(record.task for record in self.records))

    def summary(self) -> dict[str, Any]:
        """Per-task rates, their mean, and the pooled rate, each with a 95% Wilson interval."""
        if not self.records:
            raise ValueError("records: an evaluation result needs at least one episode")
        per_task = {}
        for task in self.tasks:
            records = [r for r in self.records if r.task == task]
            per_task[task] = success_rate(sum(r.success for r in records), len(records))
        pooled = success_rate(sum(r.success for r in self.records), len(self.records))
        average = float(np.mean([rate["rate"] for rate in per_task.values()]))
        return {"tasks": per_task, "average_rate": average, "pooled": pooled}

    def write(self, folder: str | Path) -> Path:
        """``folder/eval_info.json``: what was evaluated, the summary and every episode."""
        payload = {
            "policy": self.policy,
            "checkpoint": self.checkpoint,
            "first_seed": self.first_seed,
            "summary": self.summary(),
            "episodes": [asdict(record) for record in self.records],
        }
        return write_info(folder, payload)

    def format_table(self) -> str:
        summary = self.summary()
        lines = [f"{self.policy} ({self.checkpoint}), first seed {self.first_seed}"]
        lines.append(f"{'task':<30} {'success':>9} {'rate':>7}  95% interval")
        lines += [rate_line(task, rate, 30) for task, rate in summary["tasks"].items()]
        pooled = summary["pooled"]
        low, high = pooled["ci95"]
        lines.append(
            f"{'average (mean of tasks)':<30} {'':>9} {summary['average_rate']:>7.1%}  "
            f"(pooled {pooled['successes']}/{pooled['episodes']}, [{low:6.1%}, {high:6.1%}])"
        )
        return "\n".join(lines)


def observation_batch(
    observation: dict, description: str, policy: KeyframePolicy, rng: np.random.Generator
) -> dict[str, Any]:
    """A batch-1 policy input from a keyframe-env observation, fused exactly as in training."""
    config = policy.config
    cloud = fuse_point_cloud(observation, config.cameras, config.bounds, config.max_points, rng)
    device = next(policy.parameters()).device
    batch: dict[str, Any] = {key: torch.from_numpy(value)[None].to(device) for key, value in cloud.items()}
    proprio = np.asarray(observation["low_dim_state"], dtype=np.float32)
    batch["proprio"] = torch.from_numpy(proprio)[None].to(device)
    batch["description"] = [description]
    return batch


def run_episode(
    policy: KeyframePolicy,
    env: Any,
    *,
    task: str,
    index: int,
    seed: int,
    variation: int,
    logger: KeyframeStepLogger | None = None,
) -> KeyframeEpisodeRecord:
    """One episode of ``env`` (a ``KeyframeEnv``) driven by ``policy``."""
    start = time.perf_counter()
    policy.reset()
    observation, info = env.reset(seed=seed, options={"variation": variation})
    if logger is not None:
        name = f"{task}_{index:03d}"
        logger.begin_episode(name, task=task, seed=seed, variation=variation, description=info["description"])
    rng = np.random.default_rng((seed, variation))
    done, step = False, 0
    while not done:
        batch = observation_batch(observation, info["description"], policy, rng)
        prediction = policy.predict(batch)
        observation, _, terminated, truncated, info = env.step(prediction.actions()[0])
        if logger is not None:
            logger.log_step(step, batch, prediction, info)
        done, step = terminated or truncated, step + 1
    return KeyframeEpisodeRecord(
        task,
        index,
        seed,
        variation,
        bool(info["is_success"]),
        int(info["keyframe"]),
        info["failure"],
        time.perf_counter() - start,
    )


def _task_records(
    policy: KeyframePolicy,
    task: str,
    recorded: Any,
    *,
    episodes: int,
    seed: int,
    logger: KeyframeStepLogger | None,
    journal: EpisodeJournal | None,
) -> Iterator[KeyframeEpisodeRecord]:
    """Each episode of ``task`` in order: from the journal when it holds it, else run (and
    journaled); the environment is only built when an episode has to run."""
    from aloha_gpa import envs
    from aloha_gpa.envs.panda.keyframe_env import KeyframeEnv

    env = None
    count = envs.suite_of(task).variation_count(task)
    try:
        for index in range(episodes):
            record = journal.done.get((task, index)) if journal is not None else None
            if record is None:
                if env is None:
                    cameras = policy.config.cameras
                    env = KeyframeEnv(
                        task, cameras=cameras, image_size=recorded.image_size, render=recorded.render
                    )
                variation = index % count
                record = run_episode(
                    policy, env, task=task, index=index, seed=seed + index, variation=variation, logger=logger
                )
                if journal is not None:
                    journal.append(record)
            yield record
    finally:
        if env is not None:
            env.close()


def evaluate_keyframes(
    policy: KeyframePolicy,
    info: dict[str, Any],
    *,
    tasks: Sequence[str],
    episodes: int = 25,
    seed: int = EVAL_SEED,
    logger: KeyframeStepLogger | None = None,
    show_progress: bool = True,
    journal: str | Path | None = None,
) -> KeyframeEvalResult:
    """Evaluate ``policy`` (from ``load_policy``, with its ``info``) on ``tasks``, ``episodes`` each.

    With ``journal`` (a path), finished episodes found there are taken as they are and every new
    one is appended, so an interrupted evaluation continues where it stopped.
    """
    if episodes < 1:
        raise ValueError(f"episodes: expected >= 1, got {episodes}")
    unknown = [task for task in tasks if task not in info["tasks"]]
    if unknown:
        raise ValueError(f"tasks: {unknown} not trained on; the checkpoint knows {list(info['tasks'])}")
    result = KeyframeEvalResult(info["policy"], info["checkpoint"], seed)
    checkpoint = str(Path(info["checkpoint"]).resolve())
    header = {"policy": info["policy"], "checkpoint": checkpoint, "step": info["step"], "first_seed": seed}
    done = None
    if journal is not None:
        done = EpisodeJournal(journal, header, KeyframeEpisodeRecord, lambda r: (r.task, r.index))
    progress = tqdm(total=len(tasks) * episodes, desc="eval", unit="episode", disable=not show_progress)
    for task in tasks:
        settings = {"episodes": episodes, "seed": seed, "logger": logger, "journal": done}
        for record in _task_records(policy, task, info["env"], **settings):
            result.records.append(record)
            progress.update(1)
            successes = sum(r.success for r in result.records)
            progress.set_postfix(task=task, success=f"{successes}/{len(result.records)}")
    progress.close()
    return result
