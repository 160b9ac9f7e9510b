"""Headless camera rendering of any MuJoCo scene: only the cameras asked for, in a given look.

MuJoCo's own ``mujoco.Renderer`` does the work; this module applies a :class:`RenderConfig` and
turns a missing GL library into one clear error instead of a fatal error from deep inside
``mjr_makeContext``. (The GL backend is chosen at ``import aloha_gpa``, see ``aloha_gpa.gl``.)
"""

from __future__ import annotations

import os

import mujoco
import numpy as np

from aloha_gpa.envs.config import RenderConfig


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
        if self.config.shadow_size is not None:  # read when the GL context allocates the map
            model.vis.quality.shadowsize = self.config.shadow_size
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

    def render_depth(self, data: mujoco.MjData) -> dict[str, np.ndarray]:
        """Metric z-depth images {camera: (H, W) float32} of the current state."""
        if not self.cameras:
            return {}
        if self._renderer is None:
            self._renderer = self._make_renderer()
        self._renderer.enable_depth_rendering()
        try:
            depths = {}
            for camera in self.cameras:
                self._renderer.update_scene(data, camera)
                depths[camera] = self._renderer.render().astype(np.float32)
        finally:
            self._renderer.disable_depth_rendering()
        return depths

    def close(self) -> None:
        """Release the GL context (also released when the rig is garbage-collected)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
