"""Our LeRobot export and gym-aloha layout, checked with lerobot 0.4.4's own code.

Run with the interpreter of ``benchmarks/lerobot_venv.sh`` (lerobot beside this project):

    .venv-lerobot/bin/python -m benchmarks.lerobot_conformance [--data DIR] [--root R]

1. records two scripted demos (``--data`` takes an existing ALOHA recording instead) and exports
   them with ``aloha-gpa export-lerobot``'s function;
2. opens the export with ``LeRobotDataset(repo_id, root=...)``, iterates every frame of two
   episodes and compares them with the HDF5 (state, action, reward, indices and timestamps exact;
   images within a mean absolute error of ``IMAGE_TOLERANCE``), and reads one item with ACT's
   ``delta_timestamps`` (a 100-step action chunk with its padding mask);
3. makes our env in gym-aloha's layout with LeRobot's ``make_env`` and runs one episode through
   LeRobot's ``rollout`` (the loop of ``lerobot-eval``), the policy replaying the first demo's
   actions: the states LeRobot hands the policy must be the demo's and the episode must succeed.

Prints a line per check and writes ``benchmarks/results/lerobot_conformance.json``; exits 1 if a
check fails.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

os.environ.setdefault("HF_HUB_OFFLINE", "1")  # a local folder: nothing is fetched from the hub

import gymnasium
import numpy as np
import torch
from torch import nn

try:
    import lerobot
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.envs.configs import AlohaEnv
    from lerobot.envs.factory import make_env
    from lerobot.processor import PolicyProcessorPipeline
    from lerobot.processor.converters import policy_action_to_transition, transition_to_policy_action
    from lerobot.scripts.lerobot_eval import rollout
except ImportError as error:
    sys.exit(f"error: lerobot is not importable ({error}); run bash benchmarks/lerobot_venv.sh first")

from aloha_gpa.data.chunk.episode import Episode, read_episode, summarize_episode
from aloha_gpa.data.chunk.generate import GenerateConfig, generate
from aloha_gpa.data.chunk.recordings import episode_files
from aloha_gpa.data.lerobot.export import export_lerobot
from aloha_gpa.envs import EnvConfig
from aloha_gpa.envs.registration import GYM_IDS
from benchmarks.common import machine, write_result

IMAGE_TOLERANCE = 12 / 255
"""Mean absolute pixel error (in [0, 1]) allowed between a decoded frame and the recorded one:
the H.264 encoding's loss at LeRobot's CRF 30, the tolerance of our own export tests."""


@dataclass
class Report:
    """The checks' lines and the figures the results file keeps."""

    checks: list[dict[str, Any]] = field(default_factory=list)
    figures: dict[str, Any] = field(default_factory=dict)

    def check(self, name: str, passed: bool, detail: str) -> None:
        self.checks.append({"check": name, "passed": bool(passed), "detail": detail})
        print(f"{'pass' if passed else 'FAIL'}  {name}: {detail}", flush=True)


def record_demos(out: Path) -> Path:
    """Two scripted transfer-cube demos, one camera at 480x640 (the default recording)."""
    env = EnvConfig("transfer_cube", cameras=("top",))
    generate(GenerateConfig(env=env, out=out, episodes=2), show_progress=True)
    return out


def compare_episode(dataset: LeRobotDataset, index: int, episode: Episode, report: Report) -> None:
    """Every frame of episode ``index`` as LeRobot reads it against the HDF5 episode."""
    start = int(dataset.meta.episodes[index]["dataset_from_index"])
    length = int(dataset.meta.episodes[index]["length"])
    items = [dataset[start + frame] for frame in range(length)]
    state = torch.stack([item["observation.state"] for item in items]).numpy()
    action = torch.stack([item["action"] for item in items]).numpy()
    fps = dataset.fps
    exact = (
        length == len(episode)
        and np.array_equal(state, episode.qpos.astype(np.float32))
        and np.array_equal(action, episode.action.astype(np.float32))
        and all(int(item["episode_index"]) == index for item in items)
        and [int(item["frame_index"]) for item in items] == list(range(length))
        and np.allclose([float(item["timestamp"]) for item in items], np.arange(length) / fps, atol=1e-6)
    )
    if episode.reward is not None:
        reward = np.array([float(item["next.reward"]) for item in items])
        exact = exact and np.array_equal(reward, episode.reward.astype(np.float64))
    report.check(
        f"episode {index}: state, action, reward, indices, timestamps",
        exact,
        f"{length} frames as LeRobot returns them vs {len(episode)} in the HDF5",
    )
    for camera, frames in episode.images.items():
        decoded = torch.stack([item[f"observation.images.{camera}"] for item in items]).numpy()
        recorded = frames.transpose(0, 3, 1, 2).astype(np.float32) / 255
        errors = np.abs(decoded - recorded).mean(axis=(1, 2, 3))
        report.figures[f"episode_{index}_{camera}_mean_abs_error"] = float(errors.mean())
        report.check(
            f"episode {index}: {camera} frames",
            decoded.shape == recorded.shape and errors.max() <= IMAGE_TOLERANCE,
            f"shape {tuple(decoded.shape)}, mean abs error {255 * errors.mean():.2f}/255 "
            f"(worst frame {255 * errors.max():.2f}/255, tolerance {255 * IMAGE_TOLERANCE:.0f})",
        )


def check_dataset(export: Path, files: list[Path], episodes: list[Episode], report: Report) -> None:
    """``LeRobotDataset`` on the export: metadata, two episodes frame by frame, an ACT chunk."""
    dataset = LeRobotDataset("aloha_gpa/conformance", root=export)
    frames = sum(summarize_episode(path).length for path in files)
    report.check(
        "LeRobotDataset opens the export",
        dataset.num_episodes == len(files) and dataset.num_frames == frames,
        f"{dataset.num_episodes} episodes, {dataset.num_frames} frames, {dataset.fps} fps, "
        f"cameras {dataset.meta.camera_keys}, codebase {dataset.meta.info['codebase_version']}",
    )
    for index, episode in enumerate(episodes):
        compare_episode(dataset, index, episode, report)
    chunk = 100
    delta = {"action": [step / dataset.fps for step in range(chunk)]}
    chunked = LeRobotDataset("aloha_gpa/conformance", root=export, delta_timestamps=delta)
    last = len(episodes[0]) - 10  # ten frames before the end: 90 padded steps
    item = chunked[last]
    pad = item["action_is_pad"].numpy()
    expected = episodes[0].action[last:].astype(np.float32)
    report.check(
        "ACT's delta_timestamps (a 100-step action chunk)",
        item["action"].shape == (chunk, 14)
        and int(pad.sum()) == chunk - len(expected)
        and np.array_equal(item["action"].numpy()[: len(expected)], expected),
        f"action {tuple(item['action'].shape)}, {int(pad.sum())} padded steps at frame {last}",
    )


class ReplayPolicy(nn.Module):
    """Plays back one demo's actions and keeps the states LeRobot's loop handed it."""

    def __init__(self, actions: np.ndarray) -> None:
        super().__init__()
        self.actions = torch.from_numpy(actions.astype(np.float32))
        self.states: list[np.ndarray] = []
        self.image_shapes: set[tuple[int, ...]] = set()

    def reset(self) -> None:
        self.states.clear()

    def select_action(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        self.states.append(batch["observation.state"][0].numpy().copy())
        self.image_shapes.add(tuple(batch["observation.images.top"].shape))
        step = min(len(self.states) - 1, len(self.actions) - 1)
        return self.actions[step][None]


@AlohaEnv.register_subclass("aloha_gpa")
@dataclass
class AlohaGpaEnv(AlohaEnv):
    """LeRobot's ALOHA env config pointed at our gymnasium id (``gym_aloha`` is not installed)."""

    settings: dict[str, Any] = field(default_factory=dict)

    @property
    def gym_id(self) -> str:
        return self.task

    @property
    def gym_kwargs(self) -> dict:
        return {**super().gym_kwargs, **self.settings}


def direct_states(config: AlohaGpaEnv, actions: np.ndarray, seed: int) -> np.ndarray:
    """The states of our env stepped by hand with ``actions`` (no LeRobot code in between)."""
    env = gymnasium.make(config.gym_id, **config.gym_kwargs)
    observation, _ = env.reset(seed=seed)
    states = []
    for action in actions:
        states.append(observation["agent_pos"].astype(np.float32))
        observation, *_ = env.step(action)
    env.close()
    return np.stack(states)


def check_rollout(episode: Episode, report: Report) -> None:
    """One episode of LeRobot's ``rollout`` on our env, replaying ``episode``."""
    info = episode.info
    camera = next(iter(episode.images))
    height, width = episode.images[camera].shape[1:3]
    config = AlohaGpaEnv(
        task=GYM_IDS[info.task],
        fps=info.control_hz,
        episode_length=len(episode),
        observation_height=height,
        observation_width=width,
        settings={"control_hz": info.control_hz, "physics": info.physics, "image_size": (height, width)},
    )
    vector_env = make_env(config, n_envs=1)[config.type][0]
    policy = ReplayPolicy(episode.action)
    identity = PolicyProcessorPipeline(steps=[])
    action_identity = PolicyProcessorPipeline(
        steps=[], to_transition=policy_action_to_transition, to_output=transition_to_policy_action
    )
    result = rollout(vector_env, policy, identity, identity, identity, action_identity, seeds=[info.seed])
    vector_env.close()
    states = np.stack(policy.states)
    direct = direct_states(config, policy.actions.numpy()[: len(states)], info.seed)
    drift = float(np.abs(states - episode.qpos[: len(states)]).max())
    report.figures["rollout_max_state_drift_from_demo"] = drift
    report.check(
        "make_env + rollout: LeRobot's observations",
        policy.image_shapes == {(1, 3, height, width)} and np.array_equal(states, direct),
        f"{len(states)} steps, images {sorted(policy.image_shapes)}, states equal to gymnasium.make's "
        f"env stepped by hand; largest drift from the recorded demo {drift:.1e} (float32 actions)",
    )
    success = bool(result["success"].any())
    report.check(
        "make_env + rollout: the replayed demo succeeds",
        success,
        f"success {success} after {result['action'].shape[1]} steps, "
        f"max reward {float(result['reward'].max()):.0f}",
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, help="an ALOHA recording (default: record two demos)")
    parser.add_argument("--root", type=Path, help="working folder (default: a temporary one)")
    args = parser.parse_args(argv)
    gymnasium.logger.min_level = 40  # LeRobot's loop warns that our env has no task_description
    with tempfile.TemporaryDirectory() as scratch:
        root = args.root or Path(scratch)
        data = args.data or record_demos(root / "hdf5")
        export = root / "lerobot"
        export_lerobot(data, export)
        files = episode_files(data)
        episodes = [read_episode(path) for path in files[:2]]
        report = Report()
        print(f"lerobot {lerobot.__version__}, torch {torch.__version__}; {len(files)} episodes in {data}")
        check_dataset(export, files, episodes, report)
        check_rollout(episodes[0], report)
    write_result(
        "lerobot_conformance",
        {
            "machine": machine(),
            "lerobot": lerobot.__version__,
            "torch": torch.__version__,
            "checks": report.checks,
            "figures": report.figures,
        },
    )
    return 0 if all(check["passed"] for check in report.checks) else 1


if __name__ == "__main__":
    sys.exit(main())
