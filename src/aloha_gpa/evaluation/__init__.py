"""Evaluating policies in the ALOHA simulation: per-stage success rates with Wilson intervals.

``evaluate(policy, EvalConfig(...))`` runs full 8 s episodes (in parallel with ``envs > 1``)
and returns an :class:`EvalResult` (``summary()``, ``write(folder)``, ``format_table()``);
:class:`ScriptedOracle` replays the scripted demonstrations as a policy to check the set-up.
"""

from aloha_gpa.evaluation.config import EvalConfig
from aloha_gpa.evaluation.oracle import ScriptedOracle
from aloha_gpa.evaluation.results import INFO_FILE, EpisodeRecord, EvalResult
from aloha_gpa.evaluation.rollout import EvalPolicy, StepLogger, evaluate, make_vector_env
from aloha_gpa.evaluation.stages import STAGES, Stage
from aloha_gpa.evaluation.stats import wilson_interval

__all__ = [
    "INFO_FILE",
    "STAGES",
    "EpisodeRecord",
    "EvalConfig",
    "EvalPolicy",
    "EvalResult",
    "ScriptedOracle",
    "Stage",
    "StepLogger",
    "evaluate",
    "make_vector_env",
    "wilson_interval",
]
