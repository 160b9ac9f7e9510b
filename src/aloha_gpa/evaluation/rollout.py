"""``evaluate()``: run a policy for whole episodes, one env at a time or N envs in lockstep.

Episodes never stop early (``terminate_on_success=False``): each runs its full 8 s, so the
environments of a batch step together and a batch ends on one shared step. Episode ``i`` uses
seed ``config.seed + i`` whether it runs alone or beside others, so with a policy that treats
batch rows independently the records do not depend on ``config.envs``.
"""

from __future__ import annotations

import contextlib
import time
from functools import partial
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
from gymnasium.vector import AsyncVectorEnv, SyncVectorEnv, VectorEnv
from tqdm import tqdm

from aloha_gpa.envs.gym_env import AlohaGymEnv
from aloha_gpa.envs.rendering import RenderConfig
from aloha_gpa.evaluation.config import EvalConfig
from aloha_gpa.evaluation.results import EpisodeRecord, EvalResult
from aloha_gpa.evaluation.video import VideoWriter

ACTION_SIZE = 14


class EvalPolicy(Protocol):
    """What ``evaluate`` needs of a policy (``models.Policy``, ``ScriptedOracle``, ...)."""

    def reset(self) -> None: ...

    def select_action(self, obs: dict[str, torch.Tensor]) -> torch.Tensor | np.ndarray: ...


class StepLogger(Protocol):
    """What ``evaluate`` needs of a recorder such as ``aloha_gpa.viz.RolloutLogger``."""

    def begin_episode(self, name: str, *, task: str, control_hz: int, seed: int) -> None: ...

    def log_step(
        self,
        step: int,
        *,
        images: dict[str, np.ndarray],
        qpos: np.ndarray,
        action: np.ndarray,
        stage: int,
        success: bool,
        chunk: np.ndarray | None = None,
    ) -> None: ...

    def end_episode(self, *, success: bool, strict_success: bool, max_stage: int) -> None: ...


def make_vector_env(config: EvalConfig, num_envs: int) -> VectorEnv:
    """``num_envs`` joint-mode envs of ``config``: in this process for one, spawned workers else.

    The factory is a ``partial`` of the env class, so it pickles without importing torch in the
    workers; "spawn" because GL contexts do not survive a fork.
    """
    factory = partial(
        AlohaGymEnv,
        config.task,
        mode="joint",
        control_hz=config.control_hz,
        cameras=config.cameras,
        image_size=config.image_size,
        physics=config.physics,
        render=RenderConfig.fast() if config.fast_render else None,
        terminate_on_success=False,
    )
    if num_envs == 1:
        return SyncVectorEnv([factory])
    return AsyncVectorEnv([factory] * num_envs, context="spawn")


def _policy_device(policy: EvalPolicy) -> torch.device:
    if isinstance(policy, torch.nn.Module):
        parameter = next(policy.parameters(), None)
        if parameter is not None:
            return parameter.device
    return torch.device("cpu")


def policy_observation(
    obs: dict[str, Any], config: EvalConfig, device: torch.device
) -> dict[str, torch.Tensor]:
    """A vector env observation as the policy takes it: images (B, V, 3, H, W) uint8 in
    ``config.cameras`` order (V = 0 without cameras), qpos (B, 14) float32, env_state float64."""
    batch = len(obs["qpos"])
    if config.cameras:
        images = np.stack([obs["images"][camera] for camera in config.cameras], axis=1)
        images = np.ascontiguousarray(images.transpose(0, 1, 4, 2, 3))
    else:
        images = np.zeros((batch, 0, 3, *config.image_size), np.uint8)
    return {
        "images": torch.from_numpy(images).to(device),
        "qpos": torch.from_numpy(np.asarray(obs["qpos"], np.float32)).to(device),
        "env_state": torch.from_numpy(np.asarray(obs["env_state"], np.float64)).to(device),
    }


def _actions(output: torch.Tensor | np.ndarray, batch: int) -> np.ndarray:
    if isinstance(output, torch.Tensor):
        output = output.detach().to("cpu", torch.float64).numpy()
    actions = np.asarray(output, np.float64)
    if actions.shape != (batch, ACTION_SIZE):
        raise ValueError(
            f"select_action: expected actions of shape ({batch}, {ACTION_SIZE}), got {actions.shape}"
        )
    return actions


def _run_batch(
    env: VectorEnv,
    policy: EvalPolicy,
    config: EvalConfig,
    first: int,
    seeds: list[int],
    device: torch.device,
    logger: StepLogger | None,
    video_dir: Path | None,
) -> list[EpisodeRecord]:
    """Episodes ``first ..`` with ``seeds``, one per env, run to the time limit together."""
    start = time.perf_counter()
    policy.reset()
    obs, info = env.reset(seed=seeds)
    returns = np.zeros(len(seeds))
    steps = 0
    if logger is not None:
        logger.begin_episode(
            f"episode_{first:03d}", task=config.task, control_hz=config.control_hz, seed=seeds[0]
        )
    with contextlib.ExitStack() as videos:
        writers = [
            videos.enter_context(VideoWriter(video_dir / f"episode_{first + i:03d}.mp4", config.control_hz))
            for i in range(len(seeds) if video_dir is not None else 0)
        ]
        truncated = np.zeros(len(seeds), bool)
        while not truncated.all():
            previous_chunk = getattr(policy, "last_chunk", None)
            actions = _actions(policy.select_action(policy_observation(obs, config, device)), len(seeds))
            chunk = getattr(policy, "last_chunk", None)  # models.Policy keeps its latest prediction
            for i, writer in enumerate(writers):
                writer.append(obs["images"][config.cameras[0]][i])
            if logger is not None:
                logger.log_step(
                    steps,
                    images={camera: frames[0] for camera, frames in obs.get("images", {}).items()},
                    qpos=obs["qpos"][0],
                    action=actions[0],
                    stage=int(info["stage"][0]),
                    success=bool(info["is_success"][0]),
                    chunk=chunk[0].cpu().numpy()
                    if chunk is not None and chunk is not previous_chunk
                    else None,
                )
            obs, rewards, _, truncated, info = env.step(actions)
            returns += rewards
            steps += 1
    seconds = time.perf_counter() - start
    records = [
        EpisodeRecord(
            index=first + i,
            seed=seed,
            max_stage=int(info["max_stage"][i]),
            success=bool(info["is_success"][i]),
            strict_success=bool(info["is_strict_success"][i]),
            return_=float(returns[i]),
            steps=steps,
            seconds=seconds,
        )
        for i, seed in enumerate(seeds)
    ]
    if logger is not None:
        record = records[0]
        logger.end_episode(
            success=record.success, strict_success=record.strict_success, max_stage=record.max_stage
        )
    return records


def evaluate(
    policy: EvalPolicy,
    config: EvalConfig,
    *,
    logger: StepLogger | None = None,
    video_dir: Path | None = None,
) -> EvalResult:
    """Run ``config.episodes`` full episodes of ``policy`` and record how far each got.

    Episodes run ``config.envs`` at a time (the policy sees a batch of that size); when
    ``episodes`` is not a multiple of ``envs`` the last batch gets a vector env of the remainder's
    size. A torch policy is switched to eval mode and gets its observations on its own device.

    Args:
        policy: anything with ``reset()`` and ``select_action(obs) -> (B, 14)`` (tensor or array).
        config: what to run.
        logger: records every step of every episode (``episode_000`` ...), with each newly
            predicted chunk of a policy that keeps it as ``last_chunk``; needs ``envs=1``.
        video_dir: folder for one mp4 per episode of the first camera, at ``control_hz`` fps.

    Returns:
        The configuration and one :class:`EpisodeRecord` per episode, in seed order.
    """
    if logger is not None and config.envs > 1:
        raise ValueError(f"logger: records one episode at a time; use envs=1, not {config.envs}")
    if video_dir is not None:
        if not config.cameras:
            raise ValueError("video_dir: videos need a camera, but cameras is empty")
        video_dir = Path(video_dir)
        video_dir.mkdir(parents=True, exist_ok=True)
    if isinstance(policy, torch.nn.Module):
        policy.eval()
    device = _policy_device(policy)
    seeds = config.seeds
    records: list[EpisodeRecord] = []
    bar = tqdm(
        total=config.episodes, desc=f"eval {config.task}", unit="episode", disable=not config.show_progress
    )
    env: VectorEnv | None = None
    try:
        with bar, torch.no_grad():
            for first in range(0, config.episodes, config.envs):
                batch = seeds[first : first + config.envs]
                if env is None or env.num_envs != len(batch):
                    if env is not None:
                        env.close()
                    env = make_vector_env(config, len(batch))
                records += _run_batch(env, policy, config, first, batch, device, logger, video_dir)
                successes = sum(r.success for r in records)
                bar.set_postfix(
                    success=f"{successes}/{len(records)} ({successes / len(records):.0%})", refresh=False
                )
                bar.update(len(batch))
    finally:
        if env is not None:
            env.close()
    return EvalResult(config, records)
