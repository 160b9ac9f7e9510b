"""Policies of both families: the chunk policies (``act``, ``ram``, ``gpa_act``, ``gpa_ram`` via
``build_policy``) and the keyframe policies (``KeyframePolicy``: ``rvt2``, ``c2f_ram``, ``c_ram``,
``gpa_*``), and what they share (Mamba, the RAM encoder, PLoFusion, the ResNet trunk).

Nothing here imports a suite's scene or a simulator: sizes come from the configs.
"""

from aloha_gpa.models.chunk.act import ACTConfig
from aloha_gpa.models.chunk.factory import POLICY_NAMES, PolicyConfig, build_policy
from aloha_gpa.models.chunk.policy import InferenceConfig, Policy
from aloha_gpa.models.keyframe.config import KeyframeConfig
from aloha_gpa.models.keyframe.grasp import KeyframeGraspDetector
from aloha_gpa.models.keyframe.policy import (
    KEYFRAME_POLICY_NAMES,
    KeyframePolicy,
    KeyframePrediction,
    keyframe_config,
)
from aloha_gpa.models.normalizer import Normalizer

__all__ = [
    "KEYFRAME_POLICY_NAMES",
    "POLICY_NAMES",
    "ACTConfig",
    "InferenceConfig",
    "KeyframeConfig",
    "KeyframeGraspDetector",
    "KeyframePolicy",
    "KeyframePrediction",
    "Normalizer",
    "Policy",
    "PolicyConfig",
    "build_policy",
    "keyframe_config",
]
