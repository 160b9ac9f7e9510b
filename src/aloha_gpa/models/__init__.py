"""Policies: image tokens, ACT, the RAM encoder, GPA, Mamba, and ``build_policy``.

Nothing here imports a suite's scene or a simulator: sizes come from the configs.
"""

from aloha_gpa.models.chunk.act import ACTConfig
from aloha_gpa.models.chunk.factory import POLICY_NAMES, PolicyConfig, build_policy
from aloha_gpa.models.chunk.policy import InferenceConfig, Policy
from aloha_gpa.models.normalizer import Normalizer

__all__ = [
    "POLICY_NAMES",
    "ACTConfig",
    "InferenceConfig",
    "Normalizer",
    "Policy",
    "PolicyConfig",
    "build_policy",
]
