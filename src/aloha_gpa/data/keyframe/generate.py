"""Recording the Panda suite's scripted keyframe demonstrations: parallel, resumable, one file each.

Episode ``i`` demonstrates variation ``variations[i % len(variations)]`` with the first seed of
``seed + i``, ``seed + i + N``, ``seed + i + 2N``, ... (N = episodes) whose script succeeds, so every
episode is independent of the others: workers record them in any order, and an interrupted run
resumes by skipping the files already written with the same settings. The script runs once,
physics only, keeping each frame's state; the frames that get images (every keyframe, the first
and every ``image_every``-th, or all) are then rendered from those states.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from functools import lru_cache
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
from dm_control.rl import control
from tqdm import tqdm

from aloha_gpa import envs
from aloha_gpa.data import folders
from aloha_gpa.data.hdf5 import EpisodeFormatError
from aloha_gpa.data.keyframe.episode import LOW_DIM, read_keyframe_episode, write_keyframe_episode
from aloha_gpa.data.workers import WorkerPool
from aloha_gpa.envs import EnvConfig
from aloha_gpa.files import write_json

MAX_TRIES = 10
"""Seeds tried per episode before giving up on it."""


def demo_seeds(seed: int, index: int, episodes: int) -> list[int]:
    """The seeds episode ``index`` of ``episodes`` tries, in order (the module docstring's schedule)."""
    return [seed + index + k * episodes for k in range(MAX_TRIES)]


@dataclass(frozen=True)
class KeyframeGenerateConfig:
    """What to record; checked on construction.

    Attributes:
        env: a Panda task's environment settings (cameras, image size, look); its seed and
            variation are unused (every episode has its own).
        out: folder for ``episode_N.hdf5`` and ``manifest.json``.
        episodes: episodes to write.
        variations: the variations to cycle through; ``None``: all of the task's.
        workers: processes recording in parallel.
        seed: base seed (see the module docstring).
        image_every: frames with images besides the keyframes and the first: every this many.
        all_frames: images at every frame.
        compression: image compression, ``none``, ``lzf`` or ``gzip``.
    """

    env: EnvConfig
    out: Path
    episodes: int = 100
    variations: tuple[int, ...] | None = None
    workers: int = 1
    seed: int = 0
    image_every: int = 10
    all_frames: bool = False
    compression: str = "lzf"

    def __post_init__(self) -> None:
        if not isinstance(self.env, EnvConfig) or self.env.suite.name != "panda":
            raise ValueError(f"env: expected an EnvConfig of a Panda task, got {self.env!r}")
        count = self.env.suite.variation_count(self.env.task)
        variations = tuple(range(count)) if self.variations is None else tuple(self.variations)
        bad = [v for v in variations if not isinstance(v, int) or isinstance(v, bool) or not 0 <= v < count]
        if not variations or bad:
            raise ValueError(
                f"variations: expected values in [0, {count}) for {self.env.task}, got {bad or '[]'}"
            )
        if self.episodes < 1 or self.workers < 1 or self.image_every < 1:
            raise ValueError("episodes, workers and image_every: expected >= 1")
        if self.compression not in folders.COMPRESSIONS:
            raise ValueError(f"compression: {self.compression!r}; allowed: {list(folders.COMPRESSIONS)}")
        object.__setattr__(self, "variations", variations)
        object.__setattr__(self, "env", self.env.replace(seed=None, variation=None))
        object.__setattr__(self, "out", Path(self.out))

    def variation_of(self, index: int) -> int:
        return self.variations[index % len(self.variations)]

    def seeds_of(self, index: int) -> list[int]:
        return demo_seeds(self.seed, index, self.episodes)


@dataclass
class RecordedKeyframeEpisode:
    """One episode as the manifest lists it."""

    index: int
    seed: int
    variation: int
    file: str
    success: bool
    keyframes: int
    frames: int
    failed_seeds: list[int]
    seconds: float = 0.0
    kept_from_earlier_run: bool = False


@lru_cache(maxsize=2)
def _environment(config: EnvConfig) -> control.Environment:
    env = envs.make(config)
    env.task.render_images = False
    return env


def image_steps(frames: int, keyframes: list[int], every: int = 10) -> np.ndarray:
    """The frames a recording renders: the first, every ``every``-th and every keyframe."""
    return np.array(sorted({0, *range(0, frames, every), *keyframes}))


def _image_steps(config: KeyframeGenerateConfig, frames: int, keyframes: list[int]) -> np.ndarray:
    if config.all_frames:
        return np.arange(frames)
    return image_steps(frames, keyframes, config.image_every)


def _render(env, states: list[np.ndarray], steps: np.ndarray, cameras: tuple[str, ...]) -> dict:
    """Images, depths and camera poses at ``steps``, re-rendered from the saved states."""
    from aloha_gpa.envs.panda.cameras import far_plane

    physics, task = env.physics, env.task
    frames = {"steps": steps, "far": far_plane(physics.model.ptr)}
    collected: dict[str, dict[str, list]] = {
        kind: {c: [] for c in cameras} for kind in ("rgb", "depth", "extrinsics")
    }
    intrinsics = {}
    for step in steps:
        physics.data.qpos[:] = states[step]
        physics.forward()
        observation = task.camera_frames(physics)
        for kind in collected:
            for camera in cameras:
                collected[kind][camera].append(observation[kind][camera])
        intrinsics = observation["intrinsics"]
    for kind, by_camera in collected.items():
        frames[kind] = {camera: np.stack(values) for camera, values in by_camera.items()}
    frames["intrinsics"] = intrinsics
    return frames


@dataclass
class _Run:
    """A successful scripted run: its seed, result, per-frame arrays and states, the failed seeds."""

    seed: int
    result: Any
    low_dim: dict[str, np.ndarray]
    states: list[np.ndarray]
    failed: list[int]


def _first_success(config: KeyframeGenerateConfig, env, index: int) -> _Run:
    """Run the script on episode ``index``'s seeds until one succeeds, keeping every frame."""
    from aloha_gpa.envs.panda.scripted import run_script
    from aloha_gpa.envs.panda.task import time_channel

    variation, failed = config.variation_of(index), []
    for seed in config.seeds_of(index):
        low_dim: dict[str, list] = {key: [] for key in LOW_DIM}
        states: list[np.ndarray] = []

        def keep(time_step, low_dim=low_dim, states=states) -> None:
            for key in LOW_DIM:
                value = time_step.observation[key]
                low_dim[key].append(value[0] if key == "gripper_open" else value)
            states.append(env.physics.data.qpos.copy())

        result = run_script(env, seed, variation=variation, on_step=keep, on_reset=keep)
        if result.success:
            arrays = {key: np.array(values) for key, values in low_dim.items()}
            # t of a frame = the keyframes reached by then (PerAct's input convention), not the
            # script's count at the time, which lags at each keyframe until its dwell ends
            reached = np.searchsorted(result.keyframe_steps, np.arange(len(states)), side="right")
            arrays["low_dim_state"][:, 3] = time_channel(reached)
            return _Run(seed, result, arrays, states, failed)
        failed.append(seed)
    raise RuntimeError(
        f"{config.env.task} variation {variation}: no successful script in seeds {config.seeds_of(index)}"
    )


def record_episode(config: KeyframeGenerateConfig, index: int) -> RecordedKeyframeEpisode:
    """Find a successful seed for episode ``index``, render its frames and write its file."""
    start = time.perf_counter()
    env = _environment(config.env)
    variation = config.variation_of(index)
    run = _first_success(config, env, index)
    steps = _image_steps(config, len(run.states), run.result.keyframe_steps)
    frames = _render(env, run.states, steps, config.env.cameras)
    attrs = {
        "task": config.env.task,
        "variation": variation,
        "seed": run.seed,
        "success": True,
        "descriptions": list(env.task.definition.descriptions(variation)),
        "control_hz": config.env.control_hz,
        "env": config.env.to_dict(),  # seed and variation None: the episode's are the attributes
    }
    path = config.out / folders.episode_filename(index)
    compression = None if config.compression == "none" else config.compression
    keyframes = np.array(run.result.keyframe_steps)
    write_keyframe_episode(
        path, attrs, run.low_dim, keyframes, run.result.keyframe_actions, frames, compression
    )
    return RecordedKeyframeEpisode(
        index,
        run.seed,
        variation,
        path.name,
        True,
        len(keyframes),
        len(run.states),
        run.failed,
        time.perf_counter() - start,
    )


def _kept(config: KeyframeGenerateConfig, index: int) -> RecordedKeyframeEpisode | None:
    """The record of an episode file already written with these settings, else ``None``."""
    path = config.out / folders.episode_filename(index)
    if not path.exists():
        return None
    try:
        episode = read_keyframe_episode(path)
    except EpisodeFormatError:
        return None
    recorded = episode.env | {"seed": None, "variation": None}  # (older files hold the episode's)
    if recorded != config.env.to_dict() or episode.variation != config.variation_of(index):
        return None
    expected_images = _image_steps(config, len(episode), episode.keyframe_steps.tolist())
    if episode.seed not in config.seeds_of(index) or not np.array_equal(episode.image_steps, expected_images):
        return None
    failed = config.seeds_of(index)[: config.seeds_of(index).index(episode.seed)]
    return RecordedKeyframeEpisode(
        index,
        episode.seed,
        episode.variation,
        path.name,
        episode.success,
        len(episode.keyframe_steps),
        len(episode),
        failed,
        kept_from_earlier_run=True,
    )


def _record_job(job: tuple[KeyframeGenerateConfig, int]) -> RecordedKeyframeEpisode:
    return record_episode(*job)


def generate_keyframes(config: KeyframeGenerateConfig, *, show_progress: bool = True) -> dict:
    """Record ``config.episodes`` keyframe demonstrations into ``config.out``; returns the manifest."""
    config.out.mkdir(parents=True, exist_ok=True)
    for stale in config.out.glob(f"{folders.EPISODE_GLOB}.tmp-*"):
        stale.unlink()
    start = time.perf_counter()
    records = {i: r for i in range(config.episodes) if (r := _kept(config, i)) is not None}
    jobs = [(config, i) for i in range(config.episodes) if i not in records]
    bar = tqdm(
        total=config.episodes, initial=len(records), desc="recording", unit="demo", disable=not show_progress
    )
    with WorkerPool(config.workers) as pool, bar:
        for record in pool.map(_record_job, jobs, ordered=False):
            records[record.index] = record
            bar.update(1)
    ordered = [records[i] for i in sorted(records)]
    tried = sum(len(r.failed_seeds) + 1 for r in ordered)
    recorded = [r for r in ordered if not r.kept_from_earlier_run]
    manifest = {
        "env": config.env.to_dict(),
        "suite": "panda",
        "variations": list(config.variations),
        "first_seed": config.seed,
        "image_every": config.image_every,
        "all_frames": config.all_frames,
        "compression": config.compression,
        "scripted_success_rate": len(ordered) / tried,
        "seeds_tried": tried,
        "episodes": [asdict(r) for r in ordered],
        "timings": {
            "total_s": time.perf_counter() - start,
            "mean_record_s": float(np.mean([r.seconds for r in recorded])) if recorded else None,
            "workers": config.workers,
        },
        "versions": {
            name: metadata.version(name) for name in ("aloha-gpa", "mujoco", "dm-control", "numpy", "h5py")
        },
    }
    write_json(config.out / folders.MANIFEST, manifest)
    return manifest
