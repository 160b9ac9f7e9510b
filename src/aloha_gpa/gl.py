"""Headless OpenGL selection; imported before mujoco so the choice takes effect."""

from __future__ import annotations

import os


def ensure_headless_gl() -> None:
    """Select EGL for MuJoCo and PyOpenGL when the user has not chosen a backend.

    MuJoCo and dm_control read ``MUJOCO_GL`` when they are first imported, so this runs at the top
    of ``import aloha_gpa``; set ``MUJOCO_GL`` yourself to use another backend.
    """
    os.environ.setdefault("MUJOCO_GL", "egl")
    if os.environ["MUJOCO_GL"] in ("egl", "osmesa"):
        os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
