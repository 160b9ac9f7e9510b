"""``KeyframeConfig``: the coarse-to-fine keyframe policy's architecture and training-time noise.

One dataclass describes both networks (``rvt2``, ``c2f_ram``); they share the renderer, the
language encoder, the heads and every setting here except the stage body. It round-trips through
JSON (``dataclasses.asdict`` / ``from_dict``) so a run folder says exactly what was trained.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from aloha_gpa.geometry import SCENE_BOUNDS
from aloha_gpa.models.keyframe.language import LANGUAGE_ENCODERS
from aloha_gpa.models.keyframe.stages import STAGE_NETWORKS, StageConfig

SPLAT_RADIUS_CUBE = 0.012
"""RVT-2's point radius in cube units: 2 px at 224 px (112 px per unit), 1 px at 64 px."""


@dataclass(frozen=True)
class KeyframeConfig:
    """Architecture of a keyframe policy (sizes of a ``paper`` or ``cpu`` preset come from training).

    Attributes:
        network: the stage body, ``rvt2`` (multi-view transformer) or ``c2f_ram`` (RAM).
        cameras: the cameras whose point clouds are fused (the recording's by default).
        resolution, patch_size: rendered view size and patch size (RVT-2: 224 / 14).
        im_channels, d_model, n_heads, depth, dim_feedforward, dropout: stage sizes (RVT-2: 64,
            512, 8, 8, 2048, 0.1); in ``rvt2`` layers the feed-forward is RVT's GEGLU of hidden
            width ``dim_feedforward`` and ``dropout`` acts on the attention probabilities only.
        mixer, d_state, bidirectional: the RAM's Mamba settings (``c2f_ram``).
        language: ``learned`` (a word-hash tokenizer and embeddings trained with the policy) or
            ``clip`` (CLIP's frozen token embeddings, weights from ``clip_weights``).
        language_width, max_tokens: the learned encoder's width and token count (CLIP: 512 / 77).
        max_points: points of the fused cloud per sample (subsampled, padded and masked).
        bounds: the workspace cube (x0, y0, z0, x1, y1, z1) metres.
        zoom_factor: the fine stage's magnification (RVT-2: 4).
        zoom_noise: training noise of the zoom centre, a fraction of the cube size 2 (0.05: +-5 cm).
        rotation_resolution_deg: Euler bin width (5: 72 bins per axis).
        rotation_noise_bins: teacher-forcing noise on the rotation bins (RVT-2: +-2).
        heatmap_sigma: the soft labels' Gaussian width in pixels (RVT: 1.5).
        augment_translation, augment_yaw_deg: SE(3) augmentation (+-12.5 % of the bounds, +-45 deg).
        coarse_only: no zoom and no fine stage (the paper's ``c_ram`` ablation).
        fusion_layers, fusion_heads: PLoFusion's self-attention (GPA policies).
    """

    network: str
    cameras: tuple[str, ...] = ("front", "left_shoulder", "right_shoulder", "wrist")
    resolution: int = 224
    patch_size: int = 14
    im_channels: int = 64
    d_model: int = 512
    n_heads: int = 8
    depth: int = 8
    dim_feedforward: int = 2048
    dropout: float = 0.1
    mixer: str = "mamba"
    d_state: int = 16
    bidirectional: bool = True
    language: str = "learned"
    clip_weights: str | None = None
    language_width: int = 512
    max_tokens: int = 77
    max_points: int = 65536
    bounds: tuple[float, ...] = SCENE_BOUNDS
    zoom_factor: float = 4.0
    zoom_noise: float = 0.05
    rotation_resolution_deg: float = 5.0
    rotation_noise_bins: int = 2
    heatmap_sigma: float = 1.5
    augment_translation: float = 0.125
    augment_yaw_deg: float = 45.0
    coarse_only: bool = False
    fusion_layers: int = 1
    fusion_heads: int = 4

    def __post_init__(self) -> None:
        if self.network not in STAGE_NETWORKS:
            raise ValueError(f"network: unknown {self.network!r}; allowed: {list(STAGE_NETWORKS)}")
        if self.language not in LANGUAGE_ENCODERS:
            raise ValueError(f"language: unknown {self.language!r}; allowed: {list(LANGUAGE_ENCODERS)}")
        if self.language == "clip" and not self.clip_weights:
            raise ValueError("clip_weights: the clip language encoder needs a local weights file")
        if not self.cameras:
            raise ValueError("cameras: expected at least one camera")
        if len(self.bounds) != 6 or any(
            low >= high for low, high in zip(self.bounds[:3], self.bounds[3:], strict=True)
        ):
            raise ValueError(f"bounds: expected (x0, y0, z0, x1, y1, z1) with x0 < x1 ..., got {self.bounds}")
        if self.max_points < 1 or self.zoom_factor < 1 or self.max_tokens < 1:
            raise ValueError(
                f"KeyframeConfig: expected max_points, max_tokens >= 1 and zoom_factor >= 1, got "
                f"{self.max_points}, {self.max_tokens}, {self.zoom_factor}"
            )
        object.__setattr__(self, "cameras", tuple(self.cameras))
        object.__setattr__(self, "bounds", tuple(float(v) for v in self.bounds))
        self.stage()  # validates the stage sizes

    @property
    def splat_radius_px(self) -> int:
        """RVT-2's 0.012-unit splat radius at this resolution, in pixels."""
        return max(1, math.ceil(self.resolution / 2 * SPLAT_RADIUS_CUBE - 1e-9))

    @property
    def n_bins(self) -> int:
        return round(360 / self.rotation_resolution_deg)

    @property
    def text_width(self) -> int:
        """Width of the language tokens the stages receive."""
        return 512 if self.language == "clip" else self.language_width

    def stage(self) -> StageConfig:
        """The configuration of each of the two stages."""
        return StageConfig(
            network=self.network,
            resolution=self.resolution,
            patch_size=self.patch_size,
            im_channels=self.im_channels,
            d_model=self.d_model,
            n_heads=self.n_heads,
            depth=self.depth,
            dim_feedforward=self.dim_feedforward,
            dropout=self.dropout,
            language_width=self.text_width,
            mixer=self.mixer,
            d_state=self.d_state,
            bidirectional=self.bidirectional,
        )

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> KeyframeConfig:
        return cls(**values)
