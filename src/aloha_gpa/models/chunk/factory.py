"""``build_policy``: the four policies of the paper from one configuration."""

from __future__ import annotations

from dataclasses import dataclass, field

from aloha_gpa.models.chunk.act import ACT, ACTConfig
from aloha_gpa.models.chunk.gpa import FrozenGraspTrunk, GraspAugmentation, GraspPoseDetector
from aloha_gpa.models.chunk.policy import InferenceConfig, Policy
from aloha_gpa.models.fusion import PLoFusion
from aloha_gpa.models.normalizer import Normalizer
from aloha_gpa.models.ram import RAMEncoder

POLICY_NAMES = ("act", "ram", "gpa_act", "gpa_ram")
"""``act`` (baseline), ``ram`` (RAM encoder), ``gpa_act`` / ``gpa_ram`` (with grasp features)."""


@dataclass
class PolicyConfig:
    """Everything ``build_policy`` needs besides the normaliser and the grasp detector.

    Attributes:
        act: the ACT network's hyper-parameters (shared by all four policies).
        inference: action queue / temporal ensembling / bf16.
        ram_layers: RAM layers replacing ACT's encoder (``ram``, ``gpa_ram``).
        ram_bidirectional: scan image tokens both ways in the RAM's Mamba.
        ram_d_state: Mamba state size in the RAM (either mixer; Mamba-2 usually takes 64).
        ram_mixer: the RAM's sequence mixer, ``"mamba"`` (Mamba-1) or ``"mamba2"`` (Mamba-2, SSD).
        fusion_layers: self-attention layers of PLoFusion (``gpa_*``).
    """

    act: ACTConfig
    inference: InferenceConfig = field(default_factory=InferenceConfig)
    ram_layers: int = 4
    ram_bidirectional: bool = True
    ram_d_state: int = 16
    ram_mixer: str = "mamba"
    fusion_layers: int = 1


def build_policy(
    name: str,
    config: PolicyConfig,
    normalizer: Normalizer,
    grasp_detector: GraspPoseDetector | None = None,
) -> Policy:
    """Build ``name`` (one of :data:`POLICY_NAMES`); ``gpa_*`` need a pretrained detector."""
    if name not in POLICY_NAMES:
        raise ValueError(f"policy: unknown name {name!r}; allowed: {list(POLICY_NAMES)}")
    act = config.act
    encoder = None
    if name in ("ram", "gpa_ram"):
        encoder = RAMEncoder(
            act.d_model,
            n_views=len(act.cameras),
            n_layers=config.ram_layers,
            n_heads=act.n_heads,
            dim_feedforward=act.dim_feedforward,
            dropout=act.dropout,
            d_state=config.ram_d_state,
            bidirectional=config.ram_bidirectional,
            mixer=config.ram_mixer,
        )
    fusion = None
    if name.startswith("gpa_"):
        if grasp_detector is None:
            raise ValueError(
                f"policy {name!r} needs a pretrained grasp detector (aloha-gpa pretrain-grasp); got none"
            )
        if grasp_detector.n_cameras != len(act.cameras):
            raise ValueError(
                f"grasp detector: trained on {grasp_detector.n_cameras} cameras, the policy uses "
                f"{len(act.cameras)} {act.cameras}"
            )
        plofusion = PLoFusion(
            act.d_model,
            n_layers=config.fusion_layers,
            n_heads=act.n_heads,
            dim_feedforward=act.dim_feedforward,
            dropout=act.dropout,
        )
        fusion = GraspAugmentation(FrozenGraspTrunk(grasp_detector), plofusion)
    return Policy(name, ACT(act, encoder=encoder, fusion=fusion), normalizer, config.inference)
