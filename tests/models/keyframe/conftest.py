"""Shared sizes of the keyframe-policy tests."""

TINY = {  # a keyframe policy small enough to train in seconds
    "cameras": ("front", "wrist"),
    "resolution": 16,
    "patch_size": 4,
    "im_channels": 8,
    "d_model": 32,
    "n_heads": 2,
    "depth": 2,
    "dim_feedforward": 64,
    "language_width": 16,
    "max_tokens": 8,
    "max_points": 2048,
}
