"""Small helpers the task files share: adding bodies to a spec and placing them at reset."""

from __future__ import annotations

import mujoco
import numpy as np

from aloha_gpa.envs.panda.constants import TABLE_TOP_Z
from aloha_gpa.envs.panda.physics import PandaPhysics

BOX = mujoco.mjtGeom.mjGEOM_BOX
CYLINDER = mujoco.mjtGeom.mjGEOM_CYLINDER
CAPSULE = mujoco.mjtGeom.mjGEOM_CAPSULE


def yaw_quaternion(yaw: float) -> np.ndarray:
    """The rotation by ``yaw`` about world z (wxyz)."""
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def rotate_z(vector: np.ndarray, yaw: float) -> np.ndarray:
    """``vector`` (3,) turned by ``yaw`` about z."""
    c, s = np.cos(yaw), np.sin(yaw)
    x, y, z = vector
    return np.array([c * x - s * y, s * x + c * y, z])


def add_free_box(
    spec: mujoco.MjSpec,
    name: str,
    half_size: tuple[float, float, float],
    mass: float,
    rgba=(0.5, 0.5, 0.5, 1),
) -> mujoco.MjsBody:
    """A free-floating box body ``name`` with one geom ``name``; placed at reset."""
    body = spec.worldbody.add_body(name=name, pos=[0.0, 0.0, TABLE_TOP_Z + half_size[2]])
    body.add_freejoint(name=f"{name}_joint")
    body.add_geom(name=name, type=BOX, size=list(half_size), mass=mass, rgba=list(rgba))
    return body


def place_free_body(physics: PandaPhysics, name: str, position: np.ndarray, yaw: float = 0.0) -> None:
    """Put the free body ``name`` at ``position`` turned by ``yaw``, at rest."""
    joint = physics.model.ptr.joint(f"{name}_joint")
    address, dof = joint.qposadr[0], joint.dofadr[0]
    physics.data.qpos[address : address + 3] = position
    physics.data.qpos[address + 3 : address + 7] = yaw_quaternion(yaw)
    physics.data.qvel[dof : dof + 6] = 0.0


def place_body(physics: PandaPhysics, name: str, position: np.ndarray, yaw: float = 0.0) -> None:
    """Move the fixed (jointless or hinged/slid) body ``name`` to ``position`` turned by ``yaw``."""
    body = physics.model.ptr.body(name)
    body.pos[:] = position
    body.quat[:] = yaw_quaternion(yaw)


def set_color(
    physics: PandaPhysics, geoms: list[str] | tuple[str, ...], rgb: tuple[float, float, float]
) -> None:
    """Colour the named geoms (opaque)."""
    for geom in geoms:
        physics.model.ptr.geom(geom).rgba[:] = [*rgb, 1.0]
