"""Policies: image tokens, ACT, the RAM encoder, GPA, Mamba, and ``build_policy``.

Nothing here imports a suite's scene or a simulator: sizes come from the configs.
"""

from aloha_gpa.models.act import ACTConfig
from aloha_gpa.models.factory import POLICY_NAMES, PolicyConfig, build_policy
from aloha_gpa.models.normalizer import Normalizer
from aloha_gpa.models.policy import InferenceConfig, Policy

__all__ = [
    "POLICY_NAMES",
    "ACTConfig",
    "InferenceConfig",
    "Normalizer",
    "Policy",
    "PolicyConfig",
    "build_policy",
]
