"""Recording scripted demonstrations: parallel, resumable, one HDF5 file per episode.

For each seed: the scripted policy runs in the end-effector scene; its joint positions (grippers
replaced by the commanded, normalised finger controls) become the joint-space actions; these are
replayed in the joint scene from the same object pose, and success is judged on the replay.
A first, render-free pass finds which seeds succeed (fast: physics only), so the seed of every
episode is known before any image is drawn; the second pass replays the chosen seeds with the
cameras on and writes ``episode_000.hdf5`` ... atomically. Valid files from an earlier run with
the same arguments are kept, so an interrupted run resumes where it stopped and ends with the
same files as an uninterrupted one.
"""

from __future__ import annotations

import multiprocessing
import os
import resource
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from functools import lru_cache
from importlib import metadata
from pathlib import Path

import numpy as np
from dm_control.rl import control
from dm_env import TimeStep
from tqdm import tqdm

from aloha_gpa import envs
from aloha_gpa.constants import (
    CONTROL_RATES,
    DEFAULT_IMAGE_SIZE,
    EPISODE_DURATION_S,
    MAX_REWARD,
    normalize_gripper_position,
)
from aloha_gpa.data import schema
from aloha_gpa.data.episode import Episode, EpisodeFormatError, EpisodeInfo, summarize_episode, write_episode
from aloha_gpa.data.grasps import grasp_events
from aloha_gpa.data.scripted import POLICIES
from aloha_gpa.envs.rendering import RenderConfig, check_cameras, check_image_size
from aloha_gpa.files import write_json

MAX_TRIES_PER_EPISODE = 10
"""Give up when this many seeds per requested episode have been tried without enough successes."""


@dataclass(frozen=True)
class GenerateConfig:
    """What to record. Every field is checked on construction.

    Attributes:
        task: ``transfer_cube`` or ``insertion``.
        out: folder for ``episode_NNN.hdf5`` and ``manifest.json``.
        episodes: number of episodes to write.
        control_hz: 50 or 100.
        cameras: cameras recorded into every file.
        image_size: (height, width) of every frame.
        workers: processes recording in parallel.
        seed: first seed; episode seeds are the successful seeds from here on, in order.
        keep_failures: write failed episodes too (seeds ``seed .. seed+episodes-1``).
        compression: image compression, ``none``, ``lzf`` or ``gzip``.
        fast_render: render without shadows and multisampling (``RenderConfig.fast()``).
        physics: physics profile of both rollouts (``act2023`` or ``current``).
        noise: half-width (m) of per-step xyz noise in the scripted policy (0 = off).
    """

    task: str
    out: Path
    episodes: int = 50
    control_hz: int = 50
    cameras: tuple[str, ...] = ("top",)
    image_size: tuple[int, int] = DEFAULT_IMAGE_SIZE
    workers: int = 1
    seed: int = 0
    keep_failures: bool = False
    compression: str = "lzf"
    fast_render: bool = False
    physics: str = "act2023"
    noise: float = 0.0

    def __post_init__(self) -> None:
        if self.task not in envs.ALL_TASKS:
            raise ValueError(f"task: unknown task {self.task!r}; allowed: {list(envs.ALL_TASKS)}")
        if self.control_hz not in CONTROL_RATES:
            raise ValueError(f"control_hz: {self.control_hz!r}; allowed: {list(CONTROL_RATES)}")
        if self.episodes < 1 or self.workers < 1:
            raise ValueError(f"episodes and workers: expected >= 1, got {self.episodes} and {self.workers}")
        if self.compression not in schema.COMPRESSIONS:
            raise ValueError(f"compression: {self.compression!r}; allowed: {list(schema.COMPRESSIONS)}")
        if self.physics not in envs.PROFILES:
            raise ValueError(f"physics: unknown profile {self.physics!r}; allowed: {list(envs.PROFILES)}")
        if self.noise < 0:
            raise ValueError(f"noise: expected >= 0, got {self.noise}")
        object.__setattr__(self, "out", Path(self.out))
        object.__setattr__(self, "cameras", check_cameras(self.cameras))
        object.__setattr__(self, "image_size", check_image_size(self.image_size))

    @property
    def steps(self) -> int:
        """Episode length in control steps."""
        return round(EPISODE_DURATION_S * self.control_hz)


@dataclass
class ScriptedRollout:
    """The scripted policy's joint-space actions for one seed, and how their replay went."""

    seed: int
    actions: np.ndarray
    initial_env_state: np.ndarray
    ee_max_reward: int
    max_reward: int
    success: bool
    strict_success: bool


@dataclass
class EpisodeRecord:
    """One written episode, as listed in the manifest."""

    index: int
    seed: int
    file: str
    success: bool
    strict_success: bool
    max_reward: int
    seconds: float = 0.0
    peak_rss_mb: float = 0.0
    kept_from_earlier_run: bool = False


@lru_cache(maxsize=4)
def _environment(
    task: str, mode: str, control_hz: int, cameras: tuple, size: tuple, physics: str, fast: bool
) -> control.Environment:
    """One environment per configuration and process, reseeded for every episode."""
    render = RenderConfig.fast() if fast else None
    return envs.load(
        task,
        mode=mode,
        control_hz=control_hz,
        cameras=cameras,
        image_size=size,
        physics=physics,
        render=render,
    )


def _reset(env: control.Environment, seed: int) -> TimeStep:
    """Start an episode whose object poses (and nothing else) come from ``seed``."""
    env.task.random.seed(seed)
    return env.reset()


def rollout_scripted(
    task: str, control_hz: int, seed: int, physics: str, noise: float = 0.0
) -> ScriptedRollout:
    """Run the scripted policy in the ee scene and replay its joints (no rendering)."""
    ee_env = _environment(task, "ee", control_hz, (), (1, 1), physics, False)
    observation = _reset(ee_env, seed).observation
    policy = POLICIES[task](control_hz, noise=noise, seed=seed)
    policy.reset(observation)
    steps = round(EPISODE_DURATION_S * control_hz)
    actions = np.empty((steps, schema.STATE_SIZE))
    for t in range(steps):
        actions[t] = joint_action(observation)
        observation = ee_env.step(policy()).observation
    ee_max_reward = ee_env.task.progress.max_stage
    initial = np.asarray(ee_env.task.initial_env_state)

    joint_env = _environment(task, "joint", control_hz, (), (1, 1), physics, False)
    replay_initial = _reset(joint_env, seed).observation["env_state"]
    if not np.array_equal(replay_initial, initial):
        raise RuntimeError(f"seed {seed}: the replay drew another object pose than the ee rollout")
    for action in actions:
        joint_env.step(action)
    progress = joint_env.task.progress
    return ScriptedRollout(
        seed, actions, initial, ee_max_reward, progress.max_stage, progress.success, progress.strict_success
    )


def joint_action(ee_observation: dict[str, np.ndarray]) -> np.ndarray:
    """ACT's joint-space action from an ee observation: qpos with the grippers replaced by the
    normalised commanded finger controls (left finger ctrl of each arm)."""
    action = ee_observation["qpos"].copy()
    controls = ee_observation["gripper_ctrl"]
    action[6] = normalize_gripper_position(controls[0])
    action[13] = normalize_gripper_position(controls[2])
    return action


def record_episode(config: GenerateConfig, rollout: ScriptedRollout) -> Episode:
    """Replay ``rollout`` in the joint scene with the cameras on and collect the episode."""
    env = _environment(
        config.task,
        "joint",
        config.control_hz,
        config.cameras,
        config.image_size,
        config.physics,
        config.fast_render,
    )
    time_step = _reset(env, rollout.seed)
    steps = len(rollout.actions)
    qpos, qvel = np.empty((steps, 14)), np.empty((steps, 14))
    height, width = config.image_size
    images = {camera: np.empty((steps, height, width, 3), np.uint8) for camera in config.cameras}
    reward = np.empty(steps, np.uint8)
    for t, action in enumerate(rollout.actions):
        observation = time_step.observation
        qpos[t], qvel[t] = observation["qpos"], observation["qvel"]
        for camera in config.cameras:
            images[camera][t] = observation["images"][camera]
        time_step = env.step(action)
        reward[t] = int(time_step.reward)
    progress = env.task.progress
    if progress.max_stage != rollout.max_reward:
        raise RuntimeError(f"seed {rollout.seed}: the rendered replay differs from the state-only replay")
    info = EpisodeInfo(
        task=config.task,
        control_hz=config.control_hz,
        seed=rollout.seed,
        physics=config.physics,
        initial_env_state=rollout.initial_env_state,
        success=progress.success,
        strict_success=progress.strict_success,
        max_reward=progress.max_stage,
        grasp_steps=grasp_events(rollout.actions),
    )
    return Episode(qpos=qpos, qvel=qvel, action=rollout.actions, images=images, reward=reward, info=info)


def _record_job(job: tuple[GenerateConfig, int, ScriptedRollout]) -> EpisodeRecord:
    config, index, rollout = job
    start = time.perf_counter()
    episode = record_episode(config, rollout)
    path = write_episode(config.out / schema.episode_filename(index), episode, compression=config.compression)
    return EpisodeRecord(
        index=index,
        seed=rollout.seed,
        file=path.name,
        success=episode.info.success,
        strict_success=episode.info.strict_success,
        max_reward=episode.info.max_reward,
        seconds=time.perf_counter() - start,
        peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    )


def _rollout_job(job: tuple[GenerateConfig, int]) -> ScriptedRollout:
    config, seed = job
    return rollout_scripted(config.task, config.control_hz, seed, config.physics, config.noise)


def _init_worker(gl_threads: int) -> None:
    """Give each worker's software renderer its share of the cores (llvmpipe reads it at start)."""
    os.environ.setdefault("LP_NUM_THREADS", str(gl_threads))


@dataclass
class _Runner:
    """Maps jobs over worker processes (or in this process when there is one worker)."""

    workers: int
    pool: multiprocessing.pool.Pool | None = field(default=None, init=False)

    def __enter__(self) -> _Runner:
        if self.workers > 1:
            threads = max(1, (os.cpu_count() or 1) // self.workers)
            context = multiprocessing.get_context("spawn")  # GL contexts do not survive fork
            self.pool = context.Pool(self.workers, initializer=_init_worker, initargs=(threads,))
        return self

    def __exit__(self, *exc) -> None:
        if self.pool is not None:
            self.pool.terminate() if exc[0] else self.pool.close()
            self.pool.join()

    def map(self, function: Callable, jobs: list, ordered: bool = True) -> Iterator:
        if self.pool is None:
            return map(function, jobs)
        return (self.pool.imap if ordered else self.pool.imap_unordered)(function, jobs)


def _plan(config: GenerateConfig, runner: _Runner, show: bool) -> tuple[list[ScriptedRollout], list[int]]:
    """Roll out seeds in order until enough succeed; returns (chosen rollouts, all seeds tried)."""
    if config.keep_failures:
        seeds = list(range(config.seed, config.seed + config.episodes))
        return list(runner.map(_rollout_job, [(config, s) for s in seeds])), seeds
    chosen, tried = [], []
    limit = config.seed + MAX_TRIES_PER_EPISODE * config.episodes
    with tqdm(total=config.episodes, desc="scripted rollouts", unit="demo", disable=not show) as bar:
        while len(chosen) < config.episodes:
            first = config.seed + len(tried)
            if first >= limit:
                raise RuntimeError(
                    f"only {len(chosen)} of {config.episodes} scripted episodes succeeded in "
                    f"{len(tried)} seeds ({config.task}, {config.control_hz} Hz, physics={config.physics})"
                )
            batch = range(first, min(limit, first + max(config.workers, config.episodes - len(chosen))))
            for rollout in runner.map(_rollout_job, [(config, s) for s in batch]):
                tried.append(rollout.seed)
                if rollout.success and len(chosen) < config.episodes:
                    chosen.append(rollout)
                    bar.update(1)
                bar.set_postfix(success=f"{len(chosen)}/{len(tried)}")
    return chosen, tried


def _is_complete(path: Path, config: GenerateConfig, seed: int) -> bool:
    """Whether ``path`` is a valid episode recorded with this configuration and seed."""
    try:
        summary = summarize_episode(path)
    except EpisodeFormatError:
        return False
    info = summary.info
    return (
        info is not None
        and (summary.length, summary.cameras, summary.image_size)
        == (config.steps, config.cameras, config.image_size)
        and (info.task, info.control_hz, info.physics) == (config.task, config.control_hz, config.physics)
        and info.seed == seed
    )


def generate(config: GenerateConfig, *, show_progress: bool = True) -> dict:
    """Record ``config.episodes`` demonstrations into ``config.out``; returns the manifest."""
    config.out.mkdir(parents=True, exist_ok=True)
    for stale in config.out.glob("episode_*.hdf5.tmp-*"):  # left by a killed worker
        stale.unlink()
    start = time.perf_counter()
    with _Runner(config.workers) as runner:
        chosen, tried = _plan(config, runner, show_progress)
        planned_s = time.perf_counter() - start
        records: dict[int, EpisodeRecord] = {}
        jobs = []
        for index, rollout in enumerate(chosen):
            path = config.out / schema.episode_filename(index)
            if _is_complete(path, config, rollout.seed):
                records[index] = _kept_record(index, path, rollout)
            else:
                jobs.append((config, index, rollout))
        bar = tqdm(
            total=len(chosen),
            initial=len(records),
            desc="recording",
            unit="episode",
            disable=not show_progress,
        )
        with bar:
            for record in runner.map(_record_job, jobs, ordered=False):
                records[record.index] = record
                bar.update(1)
                bar.set_postfix(success=f"{sum(r.success for r in records.values())}/{len(records)}")
    ordered = [records[i] for i in sorted(records)]
    manifest = _manifest(config, chosen, tried, ordered, planned_s, time.perf_counter() - start)
    write_json(config.out / "manifest.json", manifest)
    return manifest


def _kept_record(index: int, path: Path, rollout: ScriptedRollout) -> EpisodeRecord:
    return EpisodeRecord(
        index=index,
        seed=rollout.seed,
        file=path.name,
        success=rollout.success,
        strict_success=rollout.strict_success,
        max_reward=rollout.max_reward,
        kept_from_earlier_run=True,
    )


def _manifest(
    config: GenerateConfig,
    chosen: list[ScriptedRollout],
    tried: list[int],
    records: list[EpisodeRecord],
    planned_s: float,
    total_s: float,
) -> dict:
    """Everything a later reader needs to know about a recording, as JSON-ready data."""
    ee_max_reward = {r.seed: r.ee_max_reward for r in chosen}
    failed = (
        [r.seed for r in records if not r.success]
        if config.keep_failures
        else sorted(set(tried) - set(ee_max_reward))
    )
    recorded = [r for r in records if not r.kept_from_earlier_run]
    stages = range(1, MAX_REWARD + 1)
    return {
        "task": config.task,
        "control_hz": config.control_hz,
        "cameras": list(config.cameras),
        "image_size": list(config.image_size),
        "physics": config.physics,
        "compression": config.compression,
        "fast_render": config.fast_render,
        "noise": config.noise,
        "first_seed": config.seed,
        "keep_failures": config.keep_failures,
        "seeds_tried": tried,
        "failed_seeds": failed,
        "scripted_success_rate": 1 - len(failed) / len(tried),
        "stage_rates": {f">={s}": sum(r.max_reward >= s for r in records) / len(records) for s in stages},
        "episodes": [{**asdict(r), "ee_max_reward": ee_max_reward[r.seed]} for r in records],
        "timings": {
            "total_s": total_s,
            "scripted_rollouts_s": planned_s,
            "mean_record_s": float(np.mean([r.seconds for r in recorded])) if recorded else None,
            "peak_rss_mb_per_worker": max((r.peak_rss_mb for r in recorded), default=None),
            "workers": config.workers,
        },
        "versions": {
            name: metadata.version(name) for name in ("aloha-gpa", "mujoco", "dm-control", "numpy", "h5py")
        },
    }
