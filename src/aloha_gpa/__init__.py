"""aloha-gpa: learning precise bimanual manipulation from demonstrations on MuJoCo.

Importing the package selects headless EGL rendering (unless ``MUJOCO_GL`` is set) and registers
the gymnasium environments ``aloha_gpa/TransferCube-v0`` and ``aloha_gpa/Insertion-v0``.
"""

from aloha_gpa.gl import ensure_headless_gl

ensure_headless_gl()

from aloha_gpa import envs  # noqa: E402  (after the GL backend is chosen)

__version__ = "0.1.0"
__all__ = ["__version__", "envs"]
