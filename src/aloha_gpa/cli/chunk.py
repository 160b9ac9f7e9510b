"""What each ``aloha-gpa`` command does for the chunk family (ALOHA tasks, ``act`` ... ``gpa_ram``)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from aloha_gpa.cli.argtypes import size_text
from aloha_gpa.cli.scope import ALOHA_TASKS, CHUNK
from aloha_gpa.data import folders
from aloha_gpa.envs import SUITES, EnvConfig, RenderConfig
from aloha_gpa.models import POLICY_NAMES
from aloha_gpa.training.config import TrainConfig

ALOHA = SUITES["aloha"]
DEFAULT_CAMERAS = ALOHA.default_cameras
PAPER_INPUT_SIZE = (480, 640)
"""ACT's (and the paper's) camera images: ``fps``'s default for the chunk policies."""


def _print_detector(meta: dict, out: Path) -> None:
    errors = meta["validation"]
    print(
        f"grasp detector: {meta['train_frames']} train / {meta['val_frames']} val frames; validation "
        f"position error {100 * errors['position_error_m']:.1f} cm, rotation (6-D L1 per entry) "
        f"{errors['rotation_error']:.3f}, validity accuracy {errors['validity_accuracy']:.1%}"
    )
    print(f"detector: {out}")


class ChunkCommands:
    """The chunk family's side of ``train``, ``pretrain-grasp``, ``eval``, ``fps``, ``generate``,
    ``inspect`` and ``view``."""

    name = "chunk"
    policies = POLICY_NAMES
    owners = frozenset({CHUNK, ALOHA_TASKS})
    """The scoped flags this family takes (:mod:`aloha_gpa.cli.scope`)."""

    def train_config(self, args: argparse.Namespace) -> TrainConfig:
        """The run's configuration from ``train``'s arguments; pretrains the detector if asked."""
        from aloha_gpa.training import make_train_config

        if len(args.data) != 1:
            raise ValueError(f"--data: {args.policy} trains on one folder, got {len(args.data)}")
        data = args.data[0]
        model = {"chunk_size": args.chunk_size, "ram_mixer": args.ram_mixer}
        model["backbone_weights"] = args.backbone_weights
        config = make_train_config(
            args.policy,
            data,
            args.out or Path("runs") / f"{args.policy}_{data.name}",
            preset=args.preset,
            cameras=tuple(args.cameras or DEFAULT_CAMERAS),
            model_overrides={k: v for k, v in model.items() if v is not None},
            steps=args.steps,
            batch_size=args.batch_size,
            lr=args.lr,
            lr_backbone=args.lr_backbone,
            input_size=args.input_size,
            seed=args.seed,
            loader_workers=args.loader_workers,
            bf16=args.bf16,
            grasp_checkpoint=str(args.grasp_checkpoint) if args.grasp_checkpoint else None,
        )
        if args.pretrain_grasp and config.policy.startswith("gpa_") and config.grasp_checkpoint is None:
            config.grasp_checkpoint = str(self._pretrain(config, args.bf16))
        return config

    def _pretrain(self, config: TrainConfig, bf16: bool | None) -> Path:
        """The detector of ``config``'s run, pretrained into ``RUN/grasp`` with the run's settings."""
        from aloha_gpa.training import make_grasp_config, pretrain_grasp

        out = Path(config.out) / "grasp"
        grasp = make_grasp_config(
            config.data, out, preset=config.preset, input_size=config.input_size, seed=config.seed, bf16=bf16
        )
        _print_detector(pretrain_grasp(grasp, cameras=config.model.act.cameras), out)
        return out

    def pretrain_grasp(self, args: argparse.Namespace) -> None:
        """``pretrain-grasp`` on one ALOHA data folder."""
        from aloha_gpa.training import make_grasp_config, pretrain_grasp

        if len(args.data) != 1:
            raise ValueError(f"--data: an ALOHA detector trains on one folder, got {len(args.data)}")
        data = args.data[0]
        out = args.out or Path("runs") / f"grasp_{data.name}"
        config = make_grasp_config(
            data,
            out,
            preset=args.preset,
            steps=args.steps,
            batch_size=args.batch_size,
            input_size=args.input_size,
            seed=args.seed,
            bf16=args.bf16,
        )
        _print_detector(pretrain_grasp(config, cameras=tuple(args.cameras or DEFAULT_CAMERAS)), out)

    def evaluate(self, args: argparse.Namespace) -> None:
        """``eval --checkpoint``: per-stage success rates of a trained chunk policy."""
        import torch

        from aloha_gpa.evaluation import EvalConfig
        from aloha_gpa.training.loading import load_policy

        policy, info = load_policy(
            args.checkpoint, temporal_ensemble=args.temporal_ensemble, compile=args.compile
        )
        env: EnvConfig = info["env"]
        if args.task is not None and args.task != env.task:
            raise ValueError(f"--task: the checkpoint was trained on {env.task}, not {args.task}")
        if args.hz is not None and args.hz != env.control_hz:
            print(f"note: evaluating at {args.hz} Hz a policy trained on {env.control_hz} Hz data")
            env = env.replace(control_hz=args.hz)
        if args.fast_render and not env.render.is_fast:
            print("note: --fast-render: the training images had shadows and multisampling")
            env = env.replace(render=RenderConfig.fast())
        env = env.replace(cameras=info["cameras"])
        config = EvalConfig.from_training_info(info, env=env, **self._settings(args))
        policy.to("cuda" if torch.cuda.is_available() else "cpu")
        source = {key: info[key] for key in ("policy", "checkpoint", "step")}
        source["checkpoint"] = str(Path(source["checkpoint"]).resolve())
        name = f"{args.checkpoint.resolve().name}_{config.env.control_hz}hz"
        _run_evaluation(args, policy, config, name, {**source, "compile": args.compile})

    def oracle(self, args: argparse.Namespace) -> None:
        """``eval --oracle --task <ALOHA task>``: the scripted demos replayed as a policy."""
        from aloha_gpa.evaluation import EvalConfig, ScriptedOracle

        env = EnvConfig(
            args.task,
            control_hz=args.hz,
            cameras=DEFAULT_CAMERAS if args.video or args.rerun else (),  # render only what is written
            render=RenderConfig.fast() if args.fast_render else RenderConfig(),
        )
        config = EvalConfig(env, **self._settings(args))
        oracle = ScriptedOracle(env, config.seeds)
        _run_evaluation(args, oracle, config, f"oracle_{env.task}_{env.control_hz}hz", {"oracle": env.task})

    @staticmethod
    def _settings(args: argparse.Namespace) -> dict[str, Any]:
        settings = {"episodes": args.episodes, "seed": args.seed, "num_envs": args.num_envs or 1}
        return settings | {"temporal_ensemble": args.temporal_ensemble}

    def fps(self, args: argparse.Namespace, policies: list[str], device: str) -> None:
        """``fps`` rows of the chunk policies: a fresh chunk per call, eager (and compiled)."""
        from aloha_gpa.envs.aloha.constants import ACTION_SIZES, STATE_SIZE
        from aloha_gpa.evaluation.chunk.speed import SpeedSetting, compiled_rows, fps_rows
        from aloha_gpa.training.config import preset_model

        size = args.input_size or PAPER_INPUT_SIZE
        print(f"chunk policies: {size_text(size)} images, a fresh chunk per call")
        act = preset_model(args.preset, ("top",), STATE_SIZE, ACTION_SIZES["joint"])
        setting = SpeedSetting(args.n_cameras or [1], size, act, args.ram_mixer, args.iterations, device)
        fps_rows(policies, setting, args.precision)
        if args.compile:
            print("eager against compiled (the first compiled call compiles), timed in turns")
            compiled_rows(policies, setting, args.precision)

    def generate(self, args: argparse.Namespace, env: EnvConfig, episodes: int, out: Path) -> None:
        """``generate --task <ALOHA task>``: scripted episodes in ACT's layout."""
        from aloha_gpa.data.chunk.generate import GenerateConfig, generate

        config = GenerateConfig(
            env=env,
            out=out,
            episodes=episodes,
            workers=args.workers,
            seed=args.seed,
            keep_failures=args.keep_failures,
            compression=args.compression,
            **({} if args.noise is None else {"noise": args.noise}),
        )
        manifest = generate(config)
        seeds = [e["seed"] for e in manifest["episodes"]]
        successes = sum(e["success"] for e in manifest["episodes"])
        size_mb = sum(p.stat().st_size for p in config.out.glob(folders.EPISODE_GLOB)) / 1e6
        print(f"wrote {len(seeds)} episodes to {config.out} ({successes} successful, {size_mb:.0f} MB)")
        print(
            f"seeds used: {seeds[0]}..{seeds[-1]}; failed seeds skipped: {manifest['failed_seeds'] or 'none'}"
        )
        tried = len(manifest["seeds_tried"])
        print(f"scripted success: {manifest['scripted_success_rate']:.0%} of {tried} tried")
        print(f"manifest: {config.out / 'manifest.json'}")

    def inspect(self, files: list[Path]) -> None:
        """``inspect``: one line per ALOHA episode file (ACT's files: their keys only)."""
        from aloha_gpa.data import summarize_episode

        header = f"{'file':<24} {'task':<14} {'Hz':>4} {'steps':>6} {'cameras':<16} {'image':>9} "
        print(header + f"{'seed':>5} {'physics':<8} {'success':<8} {'stage':>5}  grasp steps (left; right)")
        successes, total_bytes = 0, 0
        for path in files:
            summary = summarize_episode(path)
            total_bytes += path.stat().st_size
            info = summary.info
            image = size_text(summary.image_size) if summary.image_size else "-"
            cameras = ",".join(summary.cameras) or "-"
            if info is None:  # an ACT file: only ACT's keys
                act_file = f"{path.name:<24} {'(ACT file)':<14} {'-':>4} {summary.length:>6}"
                print(f"{act_file} {cameras:<16} {image:>9}")
                continue
            successes += info.success
            grasps = "; ".join(",".join(map(str, info.grasp_steps[arm])) or "-" for arm in ("left", "right"))
            print(
                f"{path.name:<24} {info.task:<14} {info.control_hz:>4} {summary.length:>6} {cameras:<16} "
                f"{image:>9} {info.seed:>5} {info.physics:<8} {info.success!s:<8} {info.max_stage:>5}  "
                f"{grasps}"
            )
        print(f"{len(files)} episodes, {successes} successful, {total_bytes / 1e6:.1f} MB")

    def view(self, episode: Path, save: Path | None) -> None:
        """``view``: an ALOHA episode in the rerun viewer, or written to ``save``."""
        from aloha_gpa.viz import save_episode_recording, view_episode

        if save is None:
            view_episode(episode)
        else:
            print(f"wrote {save_episode_recording(episode, save)}")


def _run_evaluation(args: argparse.Namespace, policy: Any, config: Any, name: str, source: dict) -> None:
    """Evaluate, resuming from the journal unless a recording or videos hold every episode."""
    from aloha_gpa.evaluation import evaluate
    from aloha_gpa.evaluation.journal import JOURNAL_FILE

    out = args.out or Path("outputs") / "eval" / name
    if args.rerun is None and args.video is None:
        result = evaluate(policy, config, journal=out / JOURNAL_FILE, source=source)
    elif args.rerun is None:  # videos (and a recording) hold every episode: they start afresh
        result = evaluate(policy, config, video_dir=args.video)
    else:
        from aloha_gpa.viz import RolloutLogger

        with RolloutLogger(args.rerun) as logger:
            result = evaluate(policy, config, logger=logger, video_dir=args.video)
    path = result.write(out)
    print(result.format_table())
    print(f"eval_info.json: {path}")
    if args.rerun is not None:
        print(f"recording: {args.rerun}")
    if args.video is not None:
        print(f"videos: {args.video} (episode_000.mp4 ...)")
