"""Evaluating policies in simulation: per-stage success rates with Wilson intervals, and speed.

``evaluate(policy, EvalConfig(...))`` runs full episodes (in parallel with ``num_envs > 1``) and
returns an :class:`EvalResult` (``summary()``, ``write(folder)``, ``format_table()``); the stages
come from the task's suite (``envs.SUITES[...].stages``). :class:`ScriptedOracle` replays the
scripted demonstrations as a policy to check the set-up; ``evaluation.speed`` measures the
policies' inference latency (``aloha-gpa fps``).
"""

from aloha_gpa.evaluation.chunk.config import EvalConfig
from aloha_gpa.evaluation.chunk.oracle import ScriptedOracle
from aloha_gpa.evaluation.chunk.results import EpisodeRecord, EvalResult
from aloha_gpa.evaluation.chunk.rollout import EvalPolicy, StepLogger, evaluate, make_vector_env
from aloha_gpa.evaluation.results import INFO_FILE
from aloha_gpa.evaluation.stats import difference_interval, ordering, wilson_interval

__all__ = [
    "INFO_FILE",
    "EpisodeRecord",
    "EvalConfig",
    "EvalPolicy",
    "EvalResult",
    "ScriptedOracle",
    "StepLogger",
    "difference_interval",
    "evaluate",
    "make_vector_env",
    "ordering",
    "wilson_interval",
]
