"""What each ``aloha-gpa`` command does for the keyframe family (Panda tasks, ``rvt2`` ... ``gpa_*``)."""

from __future__ import annotations

import argparse
from pathlib import Path

from aloha_gpa.cli.scope import KEYFRAME
from aloha_gpa.data import folders
from aloha_gpa.envs import SUITES, EnvConfig
from aloha_gpa.models.keyframe.policy import KEYFRAME_POLICY_NAMES
from aloha_gpa.training.config import TrainConfig

PANDA = SUITES["panda"]


def _tasks(args: argparse.Namespace) -> list[str] | None:
    """``--tasks`` as the library takes it: ``None`` for all."""
    return None if args.tasks in (None, ["all"]) else args.tasks


def _number(value: float | None, unit: str) -> str:
    return "-" if value is None else f"{value:.1f} {unit}"


def _print_detector(meta: dict, out: Path) -> None:
    errors = meta["validation"]
    print(
        f"keyframe grasp detector: {meta['train_items']} train / {meta['val_items']} val items; validation "
        f"position error {_number(errors['position_error_mm'], 'mm')}, rotation error "
        f"{_number(errors['rotation_error_deg'], 'deg')} ({errors['pending_samples']} with a grasp pending), "
        f"pending accuracy {errors['pending_accuracy']:.1%}"
    )
    for task, values in errors["tasks"].items():
        print(
            f"  {task:<30} position {_number(values['position_error_mm'], 'mm'):>10}  rotation "
            f"{_number(values['rotation_error_deg'], 'deg'):>9}  pending {values['pending_accuracy']:.0%}"
        )
    print(f"detector: {out}")


class KeyframeCommands:
    """The keyframe family's side of ``train``, ``pretrain-grasp``, ``eval``, ``fps``, ``generate``,
    ``inspect`` and ``view``."""

    name = "keyframe"
    policies = KEYFRAME_POLICY_NAMES
    owners = frozenset({KEYFRAME})
    """The scoped flags this family takes (:mod:`aloha_gpa.cli.scope`)."""

    def train_config(self, args: argparse.Namespace) -> TrainConfig:
        """The run's configuration from ``train``'s arguments; pretrains the detector if asked."""
        from aloha_gpa.training import make_keyframe_train_config

        out = args.out or Path("runs") / f"{args.policy}_{args.data[0].name}"
        model = {"mixer": args.ram_mixer, "language": args.language, "clip_weights": args.clip_weights}
        model["resolution"] = args.view_resolution
        grasp = str(args.grasp_checkpoint) if args.grasp_checkpoint else None
        if args.pretrain_grasp and args.policy.startswith("gpa_") and grasp is None:
            grasp = str(self._pretrain(args, Path(out) / "grasp"))  # the preset's schedule
        return make_keyframe_train_config(
            args.policy,
            args.data,
            out,
            tasks=_tasks(args),
            preset=args.preset,
            model_overrides={k: v for k, v in model.items() if v is not None},
            steps=args.steps,
            batch_size=args.batch_size,
            lr=args.lr,
            seed=args.seed,
            loader_workers=args.loader_workers,
            bf16=args.bf16,
            grasp_checkpoint=grasp,
        )

    def _pretrain(self, args: argparse.Namespace, out: Path, **schedule: int | None) -> Path:
        """A keyframe detector on ``args.data`` / ``args.tasks`` with ``args.preset``."""
        from aloha_gpa.training.keyframe.grasp import make_keyframe_grasp_config, pretrain_keyframe_grasp

        config = make_keyframe_grasp_config(
            args.data, out, tasks=_tasks(args), preset=args.preset, seed=args.seed, bf16=args.bf16, **schedule
        )
        _print_detector(pretrain_keyframe_grasp(config), out)
        return out

    def pretrain_grasp(self, args: argparse.Namespace) -> None:
        """``pretrain-grasp`` on Panda task folders (or their parent)."""
        out = args.out or Path("runs") / f"grasp_{args.data[0].name}"
        self._pretrain(args, out, steps=args.steps, batch_size=args.batch_size)

    def evaluate(self, args: argparse.Namespace) -> None:
        """``eval --checkpoint``: per-task success of a trained keyframe policy."""
        import torch

        from aloha_gpa.evaluation.journal import JOURNAL_FILE
        from aloha_gpa.evaluation.keyframe.rollout import evaluate_keyframes
        from aloha_gpa.training.loading import load_policy

        if args.task is not None:
            raise ValueError(f"--task: a keyframe policy is evaluated on --tasks ({args.checkpoint})")
        policy, info = load_policy(args.checkpoint)
        tasks = self._evaluated_tasks(args, info["tasks"])
        policy.to("cuda" if torch.cuda.is_available() else "cpu")
        settings = {"tasks": tasks, "episodes": args.episodes, "seed": args.seed}
        out = args.out or Path("outputs") / "eval" / args.checkpoint.resolve().name
        if args.rerun is None:
            result = evaluate_keyframes(policy, info, journal=out / JOURNAL_FILE, **settings)
        else:
            from aloha_gpa.viz import KeyframeRolloutLogger

            # A recording holds every episode, so an evaluation with --rerun starts afresh.
            with KeyframeRolloutLogger(args.rerun, policy) as logger:
                result = evaluate_keyframes(policy, info, logger=logger, **settings)
        path = result.write(out)
        print(result.format_table())
        print(f"eval_info.json: {path}")
        if args.rerun is not None:
            print(f"recording: {args.rerun}")

    @staticmethod
    def _evaluated_tasks(args: argparse.Namespace, trained: tuple[str, ...]) -> list[str]:
        tasks = _tasks(args)
        if tasks is None:
            return list(trained)
        unknown = [task for task in tasks if task not in PANDA.tasks]
        if unknown:
            raise ValueError(f"--tasks: unknown Panda task(s) {unknown}; allowed: {list(PANDA.tasks)} or all")
        untrained = [task for task in tasks if task not in trained]
        if untrained:
            raise ValueError(f"--tasks: {untrained} not trained on; the checkpoint knows {list(trained)}")
        return tasks

    def oracle(self, args: argparse.Namespace) -> None:
        """``eval --oracle --task <Panda task>``: the demos' keyframes replayed in the keyframe env."""
        from aloha_gpa.evaluation.keyframe.oracle import keyframe_oracle

        if args.rerun is not None:
            raise ValueError("--rerun: records policies and ALOHA oracles; the Panda oracle has none")
        result = keyframe_oracle(args.task, episodes=args.episodes, seed=args.seed)
        path = result.write(args.out or Path("outputs") / "eval" / f"oracle_{args.task}")
        print(result.format_table())
        print(f"eval_info.json: {path}")

    def fps(self, args: argparse.Namespace, policies: list[str], device: str) -> None:
        """``fps`` rows of the keyframe policies: one prediction (both renders, stages and decodes)."""
        from aloha_gpa.evaluation.keyframe.speed import keyframe_fps_rows

        print("keyframe policies: one prediction (both renders, stages and decodes), the preset's points")
        keyframe_fps_rows(
            policies,
            presets=[args.preset],
            precisions=args.precision,
            iterations=args.iterations,
            device=device,
        )

    def generate(self, args: argparse.Namespace, env: EnvConfig, episodes: int, out: Path) -> None:
        """``generate --task <Panda task>``: scripted keyframe episodes, cycling the variations."""
        from aloha_gpa.data.keyframe.generate import KeyframeGenerateConfig, generate_keyframes

        try:
            variations = (
                None if args.variations in (None, ["all"]) else tuple(int(v) for v in args.variations)
            )
        except ValueError:
            raise ValueError(f"--variations: expected 'all' or integers, got {args.variations}") from None
        config = KeyframeGenerateConfig(
            env=env,
            out=out,
            episodes=episodes,
            variations=variations,
            workers=args.workers,
            seed=args.seed,
            all_frames=args.all_frames,
            **({} if args.image_every is None else {"image_every": args.image_every}),
            compression=args.compression,
        )
        manifest = generate_keyframes(config)
        size_mb = sum(p.stat().st_size for p in out.glob(folders.EPISODE_GLOB)) / 1e6
        keyframes = [e["keyframes"] for e in manifest["episodes"]]
        variations = list(config.variations)
        print(f"wrote {len(keyframes)} episodes to {out} ({size_mb:.0f} MB), variations {variations}")
        print(f"keyframes per episode: {min(keyframes)}..{max(keyframes)}")
        tried = manifest["seeds_tried"]
        print(f"scripted success: {manifest['scripted_success_rate']:.0%} of {tried} seeds tried")
        print(f"took {manifest['timings']['total_s']:.0f} s; manifest: {out / 'manifest.json'}")

    def inspect(self, files: list[Path]) -> None:
        """``inspect``: two lines per keyframe episode file (its keyframes, its instruction)."""
        from aloha_gpa.data.keyframe.episode import read_keyframe_episode

        print(
            f"{'file':<20} {'task':<28} {'var':>4} {'seed':>6} {'frames':>6} {'images':>6} "
            f"{'success':<8} keyframes"
        )
        total = 0
        for path in files:
            episode = read_keyframe_episode(path)
            total += path.stat().st_size
            print(
                f"{path.name:<20} {episode.task:<28} {episode.variation:>4} {episode.seed:>6} "
                f"{len(episode):>6} {len(episode.image_steps):>6} {episode.success!s:<8} "
                f"{episode.keyframe_steps.tolist()}"
            )
            print(f"{'':<20} {episode.descriptions[0]!r}")
        print(f"{len(files)} keyframe episodes, {total / 1e6:.1f} MB")

    def view(self, episode: Path, save: Path | None) -> None:
        """``view``: a keyframe episode in the rerun viewer, or written to ``save``."""
        from aloha_gpa.viz import save_keyframe_recording, view_keyframe_episode

        if save is None:
            view_keyframe_episode(episode)
        else:
            print(f"wrote {save_keyframe_recording(episode, save)}")
