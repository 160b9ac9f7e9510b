"""Coarse-to-fine keyframe policy pieces (RVT-2 style): virtual-view rendering, translation heatmaps,
language encoders, the per-stage networks (RVT-2 / C2F-RAM) and their action heads.

Pure torch and scene-free: scene bounds are arguments (``SCENE_BOUNDS`` is RVT's default).
"""

from aloha_gpa.geometry import SCENE_BOUNDS
from aloha_gpa.models.keyframe.heads import ActionHeads, ConvexUpsample, noisy_bins, sample_features
from aloha_gpa.models.keyframe.heatmap import (
    decode,
    decode_brute_force,
    gaussian_heatmaps,
    grid_scores,
    heatmap_loss,
)
from aloha_gpa.models.keyframe.language import (
    LANGUAGE_ENCODERS,
    CLIPLanguageEncoder,
    LearnedLanguageEncoder,
    build_language_encoder,
    tokenize,
)
from aloha_gpa.models.keyframe.render import (
    RESOLUTION,
    VIEWS,
    View,
    place_in_cube,
    points_to_world,
    project_to_pixels,
    render_views,
    unzoom,
    zoom,
)
from aloha_gpa.models.keyframe.stages import (
    STAGE_NETWORKS,
    C2fRAMBody,
    PreNormLayer,
    RVT2Body,
    StageConfig,
    StageNetwork,
    StageOutput,
)

__all__ = [
    "LANGUAGE_ENCODERS",
    "RESOLUTION",
    "SCENE_BOUNDS",
    "STAGE_NETWORKS",
    "VIEWS",
    "ActionHeads",
    "C2fRAMBody",
    "CLIPLanguageEncoder",
    "ConvexUpsample",
    "LearnedLanguageEncoder",
    "PreNormLayer",
    "RVT2Body",
    "StageConfig",
    "StageNetwork",
    "StageOutput",
    "View",
    "build_language_encoder",
    "decode",
    "decode_brute_force",
    "gaussian_heatmaps",
    "grid_scores",
    "heatmap_loss",
    "noisy_bins",
    "place_in_cube",
    "points_to_world",
    "project_to_pixels",
    "render_views",
    "sample_features",
    "tokenize",
    "unzoom",
    "zoom",
]
