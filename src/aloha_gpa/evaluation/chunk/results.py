"""Per-episode records of an evaluation, their summary, ``eval_info.json`` and a printable table."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from aloha_gpa.evaluation.chunk.config import EvalConfig
from aloha_gpa.evaluation.results import rate_line, write_info
from aloha_gpa.evaluation.stats import success_rate


@dataclass(frozen=True)
class EpisodeRecord:
    """How one episode went.

    Attributes:
        index: position in the run (episode ``index`` used seed ``config.seed + index``).
        seed: the seed its object poses were drawn with.
        max_stage: highest reward stage reached (0 .. the task's last stage).
        success: reached the last stage (ACT's rule, the env's ``is_success``).
        strict_success: the env's ``is_strict_success`` at the end of the episode.
        return_: sum of the per-step rewards (the stage after each step).
        steps: control steps run (always the full 8 s).
        seconds: wall time of the episode; episodes run in parallel share their batch's time.
    """

    index: int
    seed: int
    max_stage: int
    success: bool
    strict_success: bool
    return_: float
    steps: int
    seconds: float

    def to_dict(self, last_stage: int) -> dict[str, Any]:
        """JSON-ready fields (``return_`` is written as ``return``) and ``reached``: whether each
        stage ``"1"`` .. ``str(last_stage)`` was reached."""
        fields = asdict(self)
        fields["return"] = fields.pop("return_")
        fields["reached"] = {str(stage): self.max_stage >= stage for stage in range(1, last_stage + 1)}
        return fields


@dataclass
class EvalResult:
    """The configuration of an evaluation and one record per episode, in seed order."""

    config: EvalConfig
    episodes: list[EpisodeRecord]

    def summary(self) -> dict[str, Any]:
        """Rates of every stage, of success and strict success (95% Wilson intervals), mean return."""
        n, env = len(self.episodes), self.config.env
        if n == 0:
            raise ValueError("episodes: an evaluation result needs at least one episode")
        stages = {
            stage.name: {
                "stage": stage.number,
                "description": stage.description,
                **success_rate(sum(e.max_stage >= stage.number for e in self.episodes), n),
            }
            for stage in env.suite.stages[env.task]
        }
        return {
            "task": env.task,
            "control_hz": env.control_hz,
            "physics": env.physics,
            "episodes": n,
            "stages": stages,
            "success": success_rate(sum(e.success for e in self.episodes), n),
            "strict_success": success_rate(sum(e.strict_success for e in self.episodes), n),
            "mean_return": float(np.mean([e.return_ for e in self.episodes])),
        }

    def write(self, folder: Path) -> Path:
        """Write ``eval_info.json`` (config, summary, episodes) atomically; returns its path."""
        env = self.config.env
        last_stage = env.suite.max_stage(env.task)
        payload = {
            "config": self.config.to_dict(),
            "summary": self.summary(),
            "episodes": [e.to_dict(last_stage) for e in self.episodes],
        }
        return write_info(folder, payload)

    def format_table(self) -> str:
        """The per-stage, success and strict-success rates with their intervals, as text."""
        summary = self.summary()
        n = summary["episodes"]
        seeds = (
            f"seed {self.episodes[0].seed}"
            if n == 1
            else f"seeds {self.episodes[0].seed}..{self.episodes[-1].seed}"
        )
        lines = [
            f"{summary['task']}, {summary['control_hz']} Hz, physics {summary['physics']}: "
            f"{n} episodes ({seeds})",
            f"{'stage':<16} {'reached':>9} {'rate':>7}  95% interval",
        ]
        rows = [(f"{s['stage']} {name}", s) for name, s in summary["stages"].items()]
        rows.append(("strict success", summary["strict_success"]))
        lines += [rate_line(label, rate, 16) for label, rate in rows]
        lines.append(
            f"mean return {summary['mean_return']:.1f} (sum of stages over {self.episodes[0].steps} steps)"
        )
        return "\n".join(lines)
