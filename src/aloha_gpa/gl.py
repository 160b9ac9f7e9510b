"""Headless OpenGL selection; imported before mujoco so the choice takes effect."""

from __future__ import annotations

import contextlib
import importlib
import importlib.util
import os


def ensure_headless_gl() -> None:
    """Select EGL for MuJoCo and PyOpenGL when the user has not chosen a backend.

    MuJoCo and dm_control read ``MUJOCO_GL`` when they are first imported, so this runs at the top
    of ``import aloha_gpa``; set ``MUJOCO_GL`` yourself to use another backend.

    It also loads ``triton`` first when it is installed (CUDA builds of torch ship it): triton
    bundles its own LLVM, and loading it after Mesa's software EGL driver (which links the system
    LLVM) crashes the process with a segmentation fault, e.g. on ``import torchvision.ops``.
    """
    os.environ.setdefault("MUJOCO_GL", "egl")
    if os.environ["MUJOCO_GL"] in ("egl", "osmesa"):
        os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
        if importlib.util.find_spec("triton") is not None:
            with contextlib.suppress(Exception):  # a broken triton must not break rendering
                importlib.import_module("triton")
