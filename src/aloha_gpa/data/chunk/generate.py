"""Recording scripted demonstrations: parallel, resumable, one HDF5 file per episode.

For each seed: the scripted policy runs in the end-effector scene; its joint positions (grippers
replaced by the commanded, normalised finger controls) become the joint-space actions; these are
replayed in the joint scene from the same object pose, and success is judged on the replay.
A first, render-free pass finds which seeds succeed (fast: physics only), so the seed of every
episode is known before any image is drawn; the second pass replays the chosen seeds with the
cameras on and writes ``episode_0.hdf5`` ... atomically. Valid files from an earlier run with
the same arguments are kept, so an interrupted run resumes where it stopped and ends with the
same files as an uninterrupted one.
"""

from __future__ import annotations

import resource
import time
from dataclasses import asdict, dataclass
from functools import lru_cache
from importlib import metadata
from pathlib import Path

import numpy as np
from dm_control.rl import control
from dm_env import TimeStep
from tqdm import tqdm

from aloha_gpa import batch as keys
from aloha_gpa import envs
from aloha_gpa.data import folders
from aloha_gpa.data.chunk.episode import EpisodeInfo, EpisodeWriter, summarize_episode
from aloha_gpa.data.chunk.grasps import grasp_events
from aloha_gpa.data.hdf5 import EpisodeFormatError
from aloha_gpa.data.workers import WorkerPool
from aloha_gpa.envs import EnvConfig
from aloha_gpa.envs.aloha.constants import GRIPPER_COLUMNS, normalize_gripper_position
from aloha_gpa.envs.aloha.scripted import POLICIES
from aloha_gpa.files import write_json

MAX_TRIES_PER_EPISODE = 10
"""Give up when this many seeds per requested episode have been tried without enough successes."""


@dataclass(frozen=True)
class GenerateConfig:
    """What to record. Every field is checked on construction.

    Attributes:
        env: the recording environment (task, rate, cameras, image size, physics, look); its mode
            must be ``joint`` (the scripted ee rollout is replayed and recorded in joint mode) and
            its seed is unused (every episode has its own).
        out: folder for ``episode_N.hdf5`` and ``manifest.json``.
        episodes: number of episodes to write.
        workers: processes recording in parallel.
        seed: first seed; episode seeds are the successful seeds from here on, in order.
        keep_failures: write failed episodes too (seeds ``seed .. seed+episodes-1``).
        compression: image compression, ``none``, ``lzf`` or ``gzip``.
        noise: half-width (m) of per-step xyz noise in the scripted policy (0 = off).
    """

    env: EnvConfig
    out: Path
    episodes: int = 50
    workers: int = 1
    seed: int = 0
    keep_failures: bool = False
    compression: str = "lzf"
    noise: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.env, EnvConfig):
            raise ValueError(f"env: expected an EnvConfig, got {type(self.env).__name__}")
        if self.env.task not in POLICIES:
            raise ValueError(f"env.task: no scripted policy for {self.env.task!r}; allowed: {list(POLICIES)}")
        if self.env.mode != "joint":
            raise ValueError(f"env.mode: episodes are recorded in joint mode, got {self.env.mode!r}")
        if self.episodes < 1 or self.workers < 1:
            raise ValueError(f"episodes and workers: expected >= 1, got {self.episodes} and {self.workers}")
        if self.compression not in folders.COMPRESSIONS:
            raise ValueError(f"compression: {self.compression!r}; allowed: {list(folders.COMPRESSIONS)}")
        if self.noise < 0:
            raise ValueError(f"noise: expected >= 0, got {self.noise}")
        object.__setattr__(self, "env", self.env.replace(seed=None))
        object.__setattr__(self, "out", Path(self.out))


@dataclass
class ScriptedRollout:
    """The scripted policy's joint-space actions for one seed, and how their replay went."""

    seed: int
    actions: np.ndarray
    initial_env_state: np.ndarray
    ee_max_stage: int
    max_stage: int
    success: bool
    strict_success: bool


@dataclass
class RecordedEpisode:
    """One written episode, as listed in the manifest."""

    index: int
    seed: int
    file: str
    success: bool
    strict_success: bool
    max_stage: int
    seconds: float = 0.0
    peak_rss_mb: float = 0.0
    kept_from_earlier_run: bool = False


@lru_cache(maxsize=4)
def _environment(config: EnvConfig) -> control.Environment:
    """One environment per configuration and process, reseeded for every episode."""
    return envs.make(config)


def _reset(env: control.Environment, seed: int) -> TimeStep:
    """Start an episode whose object poses (and nothing else) come from ``seed``."""
    env.task.random.seed(seed)
    return env.reset()


def rollout_scripted(env: EnvConfig, seed: int, noise: float = 0.0) -> ScriptedRollout:
    """Run the scripted policy in the ee scene of ``env`` and replay its joints (no rendering)."""
    state_only = env.replace(cameras=(), seed=None)
    ee_env = _environment(state_only.replace(mode="ee"))
    observation = _reset(ee_env, seed).observation
    policy = POLICIES[env.task](env.control_hz, noise=noise, seed=seed)
    policy.reset(observation)
    actions = np.empty((env.steps, env.action_size))
    for t in range(env.steps):
        actions[t] = joint_action(observation)
        observation = ee_env.step(policy()).observation
    ee_max_stage = ee_env.task.progress.max_stage
    initial = np.asarray(ee_env.task.initial_env_state)

    joint_env = _environment(state_only.replace(mode="joint"))
    replay_initial = _reset(joint_env, seed).observation[keys.ENV_STATE]
    if not np.array_equal(replay_initial, initial):
        raise RuntimeError(f"seed {seed}: the replay drew another object pose than the ee rollout")
    for action in actions:
        joint_env.step(action)
    progress = joint_env.task.progress
    return ScriptedRollout(
        seed, actions, initial, ee_max_stage, progress.max_stage, progress.success, progress.strict_success
    )


def joint_action(ee_observation: dict[str, np.ndarray]) -> np.ndarray:
    """ACT's joint-space action from an ee observation: qpos with the grippers replaced by the
    normalised commanded finger controls (the left finger ctrl of each arm)."""
    action = ee_observation[keys.QPOS].copy()
    controls = ee_observation["gripper_ctrl"]
    for arm_index, column in enumerate(GRIPPER_COLUMNS.values()):
        action[column] = normalize_gripper_position(controls[2 * arm_index])
    return action


def record_episode(config: GenerateConfig, rollout: ScriptedRollout, path: Path) -> EpisodeInfo:
    """Replay ``rollout`` in the joint scene with the cameras on, streaming the frames into the
    episode file ``path`` (``EpisodeWriter``: atomic, memory independent of length and cameras)."""
    env = _environment(config.env)
    time_step = _reset(env, rollout.seed)
    steps, state_size = len(rollout.actions), config.env.state_size
    qpos, qvel = np.empty((steps, state_size)), np.empty((steps, state_size))
    reward = np.empty(steps, np.uint8)
    with EpisodeWriter(
        path,
        steps=steps,
        state_size=state_size,
        action_size=rollout.actions.shape[1],
        cameras=config.env.cameras,
        image_size=config.env.image_size,
        compression=config.compression,
    ) as writer:
        for t, action in enumerate(rollout.actions):
            observation = time_step.observation
            qpos[t], qvel[t] = observation[keys.QPOS], observation[keys.QVEL]
            writer.write_frames(t, observation[keys.IMAGES])
            time_step = env.step(action)
            reward[t] = int(time_step.reward)
        progress = env.task.progress
        if progress.max_stage != rollout.max_stage:
            raise RuntimeError(f"seed {rollout.seed}: the rendered replay differs from the state-only replay")
        info = EpisodeInfo(
            task=config.env.task,
            control_hz=config.env.control_hz,
            seed=rollout.seed,
            physics=config.env.physics,
            initial_env_state=rollout.initial_env_state,
            success=progress.success,
            strict_success=progress.strict_success,
            max_stage=progress.max_stage,
            grasp_steps=grasp_events(rollout.actions),
        )
        writer.finish(qpos=qpos, qvel=qvel, action=rollout.actions, reward=reward, info=info)
    return info


def _record_job(job: tuple[GenerateConfig, int, ScriptedRollout]) -> RecordedEpisode:
    config, index, rollout = job
    start = time.perf_counter()
    path = config.out / folders.episode_filename(index)
    info = record_episode(config, rollout, path)
    return RecordedEpisode(
        index=index,
        seed=rollout.seed,
        file=path.name,
        success=info.success,
        strict_success=info.strict_success,
        max_stage=info.max_stage,
        seconds=time.perf_counter() - start,
        peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    )


def _rollout_job(job: tuple[GenerateConfig, int]) -> ScriptedRollout:
    config, seed = job
    return rollout_scripted(config.env, seed, config.noise)


def _plan(
    config: GenerateConfig, runner: WorkerPool, show: bool
) -> tuple[list[ScriptedRollout], dict[int, bool]]:
    """Roll out seeds in order until enough succeed; returns (chosen rollouts, {seed tried: success})."""
    if config.keep_failures:
        seeds = range(config.seed, config.seed + config.episodes)
        rollouts = list(runner.map(_rollout_job, [(config, s) for s in seeds]))
        return rollouts, {r.seed: r.success for r in rollouts}
    chosen: list[ScriptedRollout] = []
    tried: dict[int, bool] = {}
    limit = config.seed + MAX_TRIES_PER_EPISODE * config.episodes
    with tqdm(total=config.episodes, desc="scripted rollouts", unit="demo", disable=not show) as bar:
        while len(chosen) < config.episodes:
            first = config.seed + len(tried)
            if first >= limit:
                env = config.env
                raise RuntimeError(
                    f"only {len(chosen)} of {config.episodes} scripted episodes succeeded in {len(tried)} "
                    f"seeds ({env.task}, {env.control_hz} Hz, physics={env.physics})"
                )
            batch = range(first, min(limit, first + max(config.workers, config.episodes - len(chosen))))
            for rollout in runner.map(_rollout_job, [(config, s) for s in batch]):
                tried[rollout.seed] = rollout.success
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
    info, env = summary.info, config.env
    return (
        info is not None
        and (summary.length, summary.cameras, summary.image_size) == (env.steps, env.cameras, env.image_size)
        and (info.task, info.control_hz, info.physics) == (env.task, env.control_hz, env.physics)
        and info.seed == seed
    )


def generate(config: GenerateConfig, *, show_progress: bool = True) -> dict:
    """Record ``config.episodes`` demonstrations into ``config.out``; returns the manifest."""
    config.out.mkdir(parents=True, exist_ok=True)
    for stale in config.out.glob(f"{folders.EPISODE_GLOB}.tmp-*"):  # left by a killed worker
        stale.unlink()
    start = time.perf_counter()
    with WorkerPool(config.workers) as runner:
        chosen, tried = _plan(config, runner, show_progress)
        planned_s = time.perf_counter() - start
        records: dict[int, RecordedEpisode] = {}
        jobs = []
        for index, rollout in enumerate(chosen):
            path = config.out / folders.episode_filename(index)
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
    write_json(config.out / folders.MANIFEST, manifest)
    return manifest


def _kept_record(index: int, path: Path, rollout: ScriptedRollout) -> RecordedEpisode:
    return RecordedEpisode(
        index=index,
        seed=rollout.seed,
        file=path.name,
        success=rollout.success,
        strict_success=rollout.strict_success,
        max_stage=rollout.max_stage,
        kept_from_earlier_run=True,
    )


def _manifest(
    config: GenerateConfig,
    chosen: list[ScriptedRollout],
    tried: dict[int, bool],
    records: list[RecordedEpisode],
    planned_s: float,
    total_s: float,
) -> dict:
    """Everything a later reader needs to know about a recording, as JSON-ready data."""
    ee_max_stage = {r.seed: r.ee_max_stage for r in chosen}
    failed = [seed for seed, success in tried.items() if not success]
    recorded = [r for r in records if not r.kept_from_earlier_run]
    stages = range(1, config.env.suite.max_stage(config.env.task) + 1)
    return {
        "env": config.env.to_dict(),
        "compression": config.compression,
        "noise": config.noise,
        "first_seed": config.seed,
        "keep_failures": config.keep_failures,
        "seeds_tried": list(tried),
        "failed_seeds": failed,
        "scripted_success_rate": 1 - len(failed) / len(tried),
        "stage_rates": {f">={s}": sum(r.max_stage >= s for r in records) / len(records) for s in stages},
        "episodes": [{**asdict(r), "ee_max_stage": ee_max_stage[r.seed]} for r in records],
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
