"""``evaluate()``: run a policy for whole episodes, one env at a time or N envs in lockstep.

Episodes never stop early (``terminate_on_success=False``): each runs its full 8 s, so the
environments of a batch step together and a batch ends on one shared step. Episode ``i`` uses
seed ``config.seed + i`` whether it runs alone or beside others, so with a policy that treats
batch rows independently the records do not depend on ``config.envs``, nor on which episodes an
interrupted evaluation had finished (its journal, ``evaluation.journal``).
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
from gymnasium.vector import AsyncVectorEnv, SyncVectorEnv, VectorEnv
from tqdm import tqdm

from aloha_gpa import batch as keys
from aloha_gpa.data.chunk.frames import prepare_frames
from aloha_gpa.envs.gym_env import SuiteGymEnv
from aloha_gpa.evaluation.chunk.config import EvalConfig
from aloha_gpa.evaluation.chunk.results import EpisodeRecord, EvalResult
from aloha_gpa.evaluation.journal import EpisodeJournal
from aloha_gpa.evaluation.video import VideoWriter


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
    """``num_envs`` envs of ``config.env``: in this process for one, spawned workers else.

    The factory is a ``partial`` of the env class, so it pickles without importing torch in the
    workers; "spawn" because GL contexts do not survive a fork.
    """
    factory = partial(SuiteGymEnv, config=config.env, terminate_on_success=False)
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
    """A vector env observation as the policy takes it: images (B, V, 3, h, w) uint8 in
    ``config.env.cameras`` order, resized to ``config.input_size`` with the training data's
    :func:`~aloha_gpa.data.chunk.frames.prepare_frames` (V = 0 without cameras), qpos (B, state)
    float32, env_state float64."""
    batch = len(obs[keys.QPOS])
    cameras = config.env.cameras
    if cameras:
        per_camera = [prepare_frames(obs[keys.IMAGES][camera], config.input_size) for camera in cameras]
        images = torch.stack(per_camera, dim=1)
    else:
        images = torch.zeros((batch, 0, 3, *(config.input_size or config.env.image_size)), dtype=torch.uint8)
    return {
        keys.IMAGES: images.to(device),
        keys.QPOS: torch.from_numpy(np.asarray(obs[keys.QPOS], np.float32)).to(device),
        keys.ENV_STATE: torch.from_numpy(np.asarray(obs[keys.ENV_STATE], np.float64)).to(device),
    }


def _actions(output: torch.Tensor | np.ndarray, batch: int, action_size: int) -> np.ndarray:
    if isinstance(output, torch.Tensor):
        output = output.detach().to("cpu", torch.float64).numpy()
    actions = np.asarray(output, np.float64)
    if actions.shape != (batch, action_size):
        raise ValueError(
            f"select_action: expected actions of shape ({batch}, {action_size}), got {actions.shape}"
        )
    return actions


class _FrameSkipping:
    """Renders a step's cameras only when the policy will look at them.

    A chunked policy executing its queue reads no images between predictions (``needs_frames()``
    says when it will), so with the action queue most steps need no rendering, the bulk of an
    evaluation step's time on a CPU. Rendering has no effect on the physics, so the records are
    the same as with every frame rendered (tested). Videos and step logs keep every frame, and
    a policy without ``needs_frames`` gets every frame.
    """

    def __init__(self, env: VectorEnv, policy: EvalPolicy, *, keep_all: bool) -> None:
        self.env = env
        self.needs_frames = None if keep_all else getattr(policy, "needs_frames", None)
        self._set(True)  # the reset's frames: every policy predicts at the first step

    def _set(self, rendering: bool) -> None:
        self.env.set_attr("render_images", rendering)
        self.rendering = rendering

    def before_step(self) -> None:
        """Switch rendering on or off for the coming step's observation."""
        if self.needs_frames is not None and self.needs_frames() != self.rendering:
            self._set(not self.rendering)


@dataclass
class _Batch:
    """Episodes run side by side, one per env, from their first to their last step."""

    env: VectorEnv
    policy: EvalPolicy
    config: EvalConfig
    indices: list[int]
    device: torch.device
    logger: StepLogger | None
    video_dir: Path | None

    @property
    def seeds(self) -> list[int]:
        return [self.config.seed + index for index in self.indices]

    def run(self) -> list[EpisodeRecord]:
        """Reset with the seeds, step every env to the time limit, return one record each."""
        with contextlib.ExitStack() as videos:
            writers = [
                videos.enter_context(
                    VideoWriter(self.video_dir / f"episode_{index:03d}.mp4", self.config.env.control_hz)
                )
                for index in self.indices
                if self.video_dir is not None
            ]
            return self._run(writers)

    def _run(self, writers: list[VideoWriter]) -> list[EpisodeRecord]:
        start = time.perf_counter()
        self.policy.reset()
        rendering = _FrameSkipping(self.env, self.policy, keep_all=self.logger is not None or bool(writers))
        obs, info = self.env.reset(seed=self.seeds)
        returns, steps = np.zeros(len(self.seeds)), 0
        if self.logger is not None:
            self.logger.begin_episode(
                f"episode_{self.indices[0]:03d}", task=self.config.env.task,
                control_hz=self.config.env.control_hz, seed=self.seeds[0],
            )  # fmt: skip
        truncated = np.zeros(len(self.seeds), bool)
        while not truncated.all():
            actions = self._act(obs, info, steps, writers)
            rendering.before_step()
            obs, rewards, _, truncated, info = self.env.step(actions)
            returns += rewards
            steps += 1
        return self._records(info, returns, steps, time.perf_counter() - start)

    def _act(
        self, obs: dict[str, Any], info: dict[str, Any], step: int, writers: list[VideoWriter]
    ) -> np.ndarray:
        """The policy's actions for this step; the frame to the videos and the step to the logger."""
        previous_chunk = getattr(self.policy, "last_chunk", None)
        output = self.policy.select_action(policy_observation(obs, self.config, self.device))
        actions = _actions(output, len(self.seeds), self.config.env.action_size)
        chunk = getattr(self.policy, "last_chunk", None)  # models.Policy keeps its latest prediction
        for i, writer in enumerate(writers):
            writer.append(obs[keys.IMAGES][self.config.env.cameras[0]][i])
        if self.logger is not None:
            self.logger.log_step(
                step,
                images={camera: frames[0] for camera, frames in obs.get(keys.IMAGES, {}).items()},
                qpos=obs[keys.QPOS][0],
                action=actions[0],
                stage=int(info["stage"][0]),
                success=bool(info["is_success"][0]),
                chunk=chunk[0].cpu().numpy() if chunk is not None and chunk is not previous_chunk else None,
            )
        return actions

    def _records(
        self, info: dict[str, Any], returns: np.ndarray, steps: int, seconds: float
    ) -> list[EpisodeRecord]:
        records = [
            EpisodeRecord(
                index=index,
                seed=seed,
                max_stage=int(info["max_stage"][i]),
                success=bool(info["is_success"][i]),
                strict_success=bool(info["is_strict_success"][i]),
                return_=float(returns[i]),
                steps=steps,
                seconds=seconds,
            )
            for i, (index, seed) in enumerate(zip(self.indices, self.seeds, strict=True))
        ]
        if self.logger is not None:
            first = records[0]
            self.logger.end_episode(
                success=first.success, strict_success=first.strict_success, max_stage=first.max_stage
            )
        return records


def journal_header(config: EvalConfig, source: dict[str, Any]) -> dict[str, Any]:
    """What names an evaluation in its journal: ``source`` (the checkpoint and how it infers) and
    the config without the episode count and the parallelism (neither changes an episode)."""
    settings = {k: v for k, v in config.to_dict().items() if k not in ("episodes", "num_envs")}
    return {"source": source, **settings}


def open_journal(path: str | Path, config: EvalConfig, source: dict[str, Any]) -> EpisodeJournal:
    """The journal of this evaluation at ``path`` (records keyed by episode index)."""
    return EpisodeJournal(path, journal_header(config, source), EpisodeRecord, lambda r: r.index)


def evaluate(
    policy: EvalPolicy,
    config: EvalConfig,
    *,
    logger: StepLogger | None = None,
    video_dir: Path | None = None,
    journal: str | Path | None = None,
    source: dict[str, Any] | None = None,
) -> EvalResult:
    """Run ``config.episodes`` full episodes of ``policy`` and record how far each got.

    Episodes run ``config.num_envs`` at a time (the policy sees a batch of that size); when
    ``episodes`` is not a multiple of ``num_envs`` the last batch gets a vector env of the
    remainder's size. A torch policy is switched to eval mode and gets its observations on its
    own device.

    Args:
        policy: anything with ``reset()`` and ``select_action(obs) -> (B, action_size)`` (tensor
            or array).
        config: what to run.
        logger: records every step of every episode (``episode_000`` ...), with each newly
            predicted chunk of a policy that keeps it as ``last_chunk``; needs ``num_envs=1``.
        video_dir: folder for one mp4 per episode of the first camera, at ``control_hz`` fps.
        journal: a path (``evaluation.journal``): episodes of the same evaluation found there are
            taken as they are, every new one is appended, so an interrupted run continues where
            it stopped. Not with ``logger`` or ``video_dir``, which need every episode run.
        source: what the journal's header names besides ``config`` (needed with ``journal``):
            the checkpoint and its inference settings, so episodes of another policy are refused.

    Returns:
        The configuration and one :class:`EpisodeRecord` per episode, in seed order.
    """
    _check_outputs(config, logger, video_dir, journal, source)
    if video_dir is not None:
        video_dir = Path(video_dir)
        video_dir.mkdir(parents=True, exist_ok=True)
    if isinstance(policy, torch.nn.Module):
        policy.eval()
    done = None if journal is None else open_journal(journal, config, source)
    finished = {} if done is None else done.done
    records = [finished[i] for i in range(config.episodes) if i in finished]
    pending = [i for i in range(config.episodes) if i not in finished]
    settings = {"device": _policy_device(policy), "logger": logger, "video_dir": video_dir}
    bar = tqdm(
        total=config.episodes,
        initial=len(records),
        desc=f"eval {config.env.task}",
        unit="episode",
        disable=not config.show_progress,
    )
    with bar, torch.no_grad():
        for batch in _batches(policy, config, pending, **settings):
            if done is not None:
                for record in batch:
                    done.append(record)
            records += batch
            successes = sum(r.success for r in records)
            bar.set_postfix(success=f"{successes}/{len(records)} ({successes / len(records):.0%})")
            bar.update(len(batch))
    return EvalResult(config, sorted(records, key=lambda r: r.index))


def _batches(
    policy: EvalPolicy, config: EvalConfig, pending: list[int], **settings: Any
) -> Iterator[list[EpisodeRecord]]:
    """The records of the ``pending`` episodes, ``config.num_envs`` at a time (a vector env of
    each batch's size, rebuilt only when the size changes)."""
    env: VectorEnv | None = None
    try:
        for start in range(0, len(pending), config.num_envs):
            indices = pending[start : start + config.num_envs]
            if env is None or env.num_envs != len(indices):
                if env is not None:
                    env.close()
                env = make_vector_env(config, len(indices))
            yield _Batch(env, policy, config, indices, **settings).run()
    finally:
        if env is not None:
            env.close()


def _check_outputs(
    config: EvalConfig,
    logger: StepLogger | None,
    video_dir: Path | None,
    journal: str | Path | None,
    source: dict[str, Any] | None,
) -> None:
    """One-line errors for what ``evaluate`` cannot combine."""
    if logger is not None and config.num_envs > 1:
        raise ValueError(f"logger: records one episode at a time; use num_envs=1, not {config.num_envs}")
    if journal is not None and (logger is not None or video_dir is not None):
        raise ValueError("journal: a recording or videos need every episode run; pass no journal with them")
    if journal is not None and source is None:
        raise ValueError("source: a journal needs what names the evaluated policy (e.g. its checkpoint)")
    if video_dir is not None and not config.env.cameras:
        raise ValueError("video_dir: videos need a camera, but cameras is empty")
