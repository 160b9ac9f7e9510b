"""Policies: image tokens, ACT, the RAM encoder, GPA, Mamba, and ``build_policy``."""

from aloha_gpa.models.factory import POLICY_NAMES, PolicyConfig, build_policy
from aloha_gpa.models.policy import InferenceConfig, Policy

__all__ = ["POLICY_NAMES", "InferenceConfig", "Policy", "PolicyConfig", "build_policy"]
