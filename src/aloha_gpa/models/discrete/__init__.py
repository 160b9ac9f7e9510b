"""Coarse-to-fine keyframe policy pieces (RVT-2 style): virtual-view rendering and translation heatmaps.

Pure torch and scene-free: scene bounds are arguments (``SCENE_BOUNDS`` is RVT's default).
"""

from aloha_gpa.models.discrete.heatmap import (
    decode,
    decode_brute_force,
    gaussian_heatmaps,
    grid_scores,
    heatmap_loss,
)
from aloha_gpa.models.discrete.render import (
    RESOLUTION,
    SCENE_BOUNDS,
    VIEWS,
    View,
    place_in_cube,
    points_to_world,
    project_to_pixels,
    render_views,
    unzoom,
    zoom,
)

__all__ = [
    "RESOLUTION",
    "SCENE_BOUNDS",
    "VIEWS",
    "View",
    "decode",
    "decode_brute_force",
    "gaussian_heatmaps",
    "grid_scores",
    "heatmap_loss",
    "place_in_cube",
    "points_to_world",
    "project_to_pixels",
    "render_views",
    "unzoom",
    "zoom",
]
