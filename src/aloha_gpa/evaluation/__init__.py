"""Evaluating policies of both families in simulation, with Wilson intervals, and their speed.

Chunk policies: ``evaluate(policy, EvalConfig(...))`` runs full ALOHA episodes (in parallel with
``num_envs > 1``) and returns an :class:`EvalResult` with per-stage rates (the stages come from the
task's suite); :class:`ScriptedOracle` replays the scripted demonstrations as a policy. Keyframe
policies: ``evaluate_keyframes`` runs them per Panda task in the keyframe environment;
``keyframe_oracle`` replays the demos' keyframes. ``evaluation.chunk.speed`` and
``evaluation.keyframe.speed`` time them (``aloha-gpa fps``).
"""

from aloha_gpa.evaluation.chunk.config import EvalConfig
from aloha_gpa.evaluation.chunk.oracle import ScriptedOracle
from aloha_gpa.evaluation.chunk.results import EpisodeRecord, EvalResult
from aloha_gpa.evaluation.chunk.rollout import EvalPolicy, StepLogger, evaluate, make_vector_env
from aloha_gpa.evaluation.keyframe.oracle import KeyframeOracleResult, keyframe_oracle
from aloha_gpa.evaluation.keyframe.rollout import KeyframeEvalResult, evaluate_keyframes
from aloha_gpa.evaluation.results import EVAL_SEED, INFO_FILE
from aloha_gpa.evaluation.stats import difference_interval, ordering, wilson_interval

__all__ = [
    "EVAL_SEED",
    "INFO_FILE",
    "EpisodeRecord",
    "EvalConfig",
    "EvalPolicy",
    "EvalResult",
    "KeyframeEvalResult",
    "KeyframeOracleResult",
    "ScriptedOracle",
    "StepLogger",
    "difference_interval",
    "evaluate",
    "evaluate_keyframes",
    "keyframe_oracle",
    "make_vector_env",
    "ordering",
    "wilson_interval",
]
