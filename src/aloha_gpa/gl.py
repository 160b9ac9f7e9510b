"""Headless OpenGL selection; imported before mujoco so the choice takes effect."""

from __future__ import annotations

import contextlib
import importlib
import importlib.util
import os
import sys

# Shared objects that mean an LLVM-linked Mesa driver (or the system LLVM itself) is mapped.
_LLVM_GL_LIBS = ("libLLVM", "libgallium", "_dri.so", "libOSMesa")


def _llvm_gl_loaded() -> bool:
    """Whether an LLVM-linked GL driver is already mapped into this process."""
    try:
        with open("/proc/self/maps", encoding="utf-8", errors="replace") as maps:
            return any(lib in line for line in maps for lib in _LLVM_GL_LIBS)
    except OSError:  # no /proc: assume the worst only if something may already have rendered
        return "mujoco" in sys.modules or "OpenGL" in sys.modules


def ensure_headless_gl() -> None:
    """Select EGL for MuJoCo and PyOpenGL when the user has not chosen a backend.

    MuJoCo and dm_control read ``MUJOCO_GL`` when they are first imported, so this runs at the top
    of ``import aloha_gpa``; set ``MUJOCO_GL`` yourself to use another backend.

    It also guards against a segmentation fault: ``triton`` (shipped with CUDA builds of torch)
    bundles its own LLVM, and loading it after Mesa's software driver has mapped the system LLVM
    crashes in triton's static initialisers (also when torch imports it lazily, e.g. from
    ``torchvision.ops``). Loading it before Mesa is safe, so triton is imported now; if Mesa is
    already loaded (something rendered first), triton is blocked for this process instead
    (``import triton`` raises ImportError, which torch treats as "no triton").
    """
    os.environ.setdefault("MUJOCO_GL", "egl")
    if "triton" not in sys.modules and _llvm_gl_loaded():
        sys.modules["triton"] = None  # type: ignore[assignment]
    if os.environ["MUJOCO_GL"] in ("egl", "osmesa"):
        os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
        if importlib.util.find_spec("triton") is not None:  # None when blocked above
            with contextlib.suppress(Exception):  # a broken triton must not break rendering
                importlib.import_module("triton")
