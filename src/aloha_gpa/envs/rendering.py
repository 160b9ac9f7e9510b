"""Headless camera rendering: only the cameras asked for, with a few quality switches.

MuJoCo's own ``mujoco.Renderer`` does the work; this module picks the GL backend (EGL unless the
user chose another), applies :class:`RenderConfig` and turns a missing GL library into one clear
error instead of a fatal error from deep inside ``mjr_makeContext``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import mujoco
import numpy as np

from aloha_gpa.constants import CAMERAS


@dataclass(frozen=True)
class RenderConfig:
    """How camera images are drawn. The defaults keep the scene's own look.

    Attributes:
        shadows: draw shadow maps (the scene's lights cast them); about 3/4 of a frame's cost here.
        reflections: draw reflections of reflective materials.
        multisampling: keep the scene's 4x anti-aliasing (``visual/quality/offsamples``).
    """

    shadows: bool = True
    reflections: bool = True
    multisampling: bool = True

    @classmethod
    def fast(cls) -> RenderConfig:
        """Shadows and multisampling off: about 7x cheaper frames, slightly flatter images."""
        return cls(shadows=False, reflections=True, multisampling=False)


class GLUnavailableError(RuntimeError):
    """No OpenGL context could be created for offscreen rendering."""


def _gl_help() -> str:
    backend = os.environ.get("MUJOCO_GL", "")
    return (
        f"could not create an OpenGL context for offscreen rendering (MUJOCO_GL={backend!r}); "
        "install Mesa's EGL (Debian/Ubuntu: apt-get install libegl1 libgl1-mesa-dri) and run "
        "with MUJOCO_GL=egl, or pass cameras=() for state-only use"
    )


class CameraRig:
    """Renders a fixed set of cameras at one image size from a MuJoCo model and data.

    The ``mujoco.Renderer`` is created on first use, so a rig that never renders costs nothing.
    Each call returns fresh arrays; nothing is shared between steps.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        cameras: tuple[str, ...],
        image_size: tuple[int, int],
        config: RenderConfig,
    ) -> None:
        self.model = model
        self.cameras = tuple(cameras)
        self.image_size = (int(image_size[0]), int(image_size[1]))
        self.config = config
        self._renderer: mujoco.Renderer | None = None

    def _make_renderer(self) -> mujoco.Renderer:
        height, width = self.image_size
        model = self.model
        model.vis.global_.offheight = max(model.vis.global_.offheight, height)
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
        if not self.config.multisampling:
            model.vis.quality.offsamples = 0
        try:
            renderer = mujoco.Renderer(model, height, width)
        except Exception as error:  # mujoco raises FatalError or an import error from PyOpenGL
            raise GLUnavailableError(_gl_help()) from error
        flags = renderer.scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = int(self.config.shadows)
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = int(self.config.reflections)
        return renderer

    def render(self, data: mujoco.MjData) -> dict[str, np.ndarray]:
        """Images {camera: (H, W, 3) uint8} of the current state, in the rig's camera order."""
        if not self.cameras:
            return {}
        if self._renderer is None:
            self._renderer = self._make_renderer()
        images = {}
        for camera in self.cameras:
            self._renderer.update_scene(data, camera)
            images[camera] = self._renderer.render()
        return images

    def close(self) -> None:
        """Release the GL context (also released when the rig is garbage-collected)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def check_cameras(cameras: tuple[str, ...]) -> tuple[str, ...]:
    """Validate camera names, returning them as a tuple; raises ``ValueError`` on unknown names."""
    if isinstance(cameras, str):
        cameras = (cameras,)
    cameras = tuple(cameras)
    unknown = [camera for camera in cameras if camera not in CAMERAS]
    if unknown:
        raise ValueError(f"cameras: unknown camera(s) {unknown}; allowed: {list(CAMERAS)}")
    if len(set(cameras)) != len(cameras):
        raise ValueError(f"cameras: each camera may appear once, got {list(cameras)}")
    return cameras


def check_image_size(image_size: tuple[int, int]) -> tuple[int, int]:
    """Validate an (height, width) pair of positive integers."""
    try:
        height, width = (int(v) for v in image_size)
    except (TypeError, ValueError):
        raise ValueError(f"image_size: expected (height, width), got {image_size!r}") from None
    if height <= 0 or width <= 0 or (height, width) != tuple(image_size):
        raise ValueError(f"image_size: expected two positive integers, got {image_size!r}")
    return height, width
