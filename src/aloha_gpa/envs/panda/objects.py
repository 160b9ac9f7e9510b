"""Small helpers the task files share: adding bodies to a spec, drawing and placing them at reset."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import mujoco
import numpy as np

from aloha_gpa.envs.panda.constants import BASE_POSITION, TABLE_TOP_Z
from aloha_gpa.envs.panda.physics import PandaPhysics

BOX = mujoco.mjtGeom.mjGEOM_BOX
CYLINDER = mujoco.mjtGeom.mjGEOM_CYLINDER
CAPSULE = mujoco.mjtGeom.mjGEOM_CAPSULE
POINT_TRIES = 100
"""Candidates :func:`spawn_points` draws for one point before it starts the whole set again."""


def yaw_quaternion(yaw: float) -> np.ndarray:
    """The rotation by ``yaw`` about world z (wxyz)."""
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def rotate_z(vector: np.ndarray, yaw: float) -> np.ndarray:
    """``vector`` (3,) turned by ``yaw`` about z."""
    c, s = np.cos(yaw), np.sin(yaw)
    x, y, z = vector
    return np.array([c * x - s * y, s * x + c * y, z])


def bearing_from_base(point: np.ndarray) -> float:
    """The bearing (rad, about world z) of ``point`` (x, y, ...) from the robot base's axis."""
    return float(np.arctan2(point[1] - BASE_POSITION[1], point[0] - BASE_POSITION[0]))


def half_turn_nearest(yaw: float, reference: float) -> float:
    """The yaw equal to ``yaw`` modulo pi nearest ``reference``: a symmetric two-finger grasp's
    choice of the two, e.g. the one that keeps joint 7 near its middle."""
    return float(reference + (yaw - reference + np.pi / 2) % np.pi - np.pi / 2)


def add_free_box(
    spec: mujoco.MjSpec,
    name: str,
    half_size: tuple[float, float, float],
    mass: float,
    rgba=(0.5, 0.5, 0.5, 1),
    **geom_attributes,
) -> mujoco.MjsBody:
    """A free-floating box body ``name`` with one geom ``name`` (``geom_attributes``, e.g.
    ``friction`` and ``priority``, passed on to it); placed at reset."""
    body = spec.worldbody.add_body(name=name, pos=[0.0, 0.0, TABLE_TOP_Z + half_size[2]])
    body.add_freejoint(name=f"{name}_joint")
    body.add_geom(name=name, type=BOX, size=list(half_size), mass=mass, rgba=list(rgba), **geom_attributes)
    return body


def add_table_mark(
    spec: mujoco.MjSpec, body: str, geom: str, half_size: tuple[float, float], rgba
) -> mujoco.MjsBody:
    """A fixed body ``body`` holding a flat, collision-free rectangle ``geom`` lying on the table
    (a target square, a region marker); placed at reset."""
    mark = spec.worldbody.add_body(name=body, pos=[0.2, 0.0, TABLE_TOP_Z])
    mark.add_geom(
        name=geom,
        type=BOX,
        size=[*half_size, 0.0005],
        pos=[0, 0, 0.0005],
        rgba=list(rgba),
        contype=0,
        conaffinity=0,
    )
    return mark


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


def spawn_points(
    random: np.random.RandomState,
    count: int,
    x_range: tuple[float, float],
    y_range: tuple[float, float],
    min_distance: float | Sequence[float] = 0.0,
    accept: Callable[[np.ndarray], bool] | None = None,
    max_tries: int = 10_000,
) -> np.ndarray:
    """``count`` table (x, y) points, (count, 2), drawn uniformly in ``x_range`` x ``y_range``.

    Rejection sampling, one candidate at a time: point ``i`` is at least ``min_distance`` (one
    float, or one per point) from every point drawn before it, and passes ``accept`` (e.g. clear
    of a fixed object) where given. A point still unplaced after ``POINT_TRIES`` candidates starts
    the set again (the earlier points may leave it no room); RuntimeError once ``max_tries``
    candidates are spent.
    """
    if count == 0:
        return np.empty((0, 2))
    distances = np.broadcast_to(np.asarray(min_distance, dtype=float), (count,))
    low, high = (x_range[0], y_range[0]), (x_range[1], y_range[1])
    points: list[np.ndarray] = []
    misses = 0
    for _ in range(max_tries):
        candidate = random.uniform(low, high)
        spacing = distances[len(points)]
        if all(np.linalg.norm(candidate - other) >= spacing for other in points) and (
            accept is None or accept(candidate)
        ):
            points.append(candidate)
            misses = 0
            if len(points) == count:
                return np.array(points)
        elif (misses := misses + 1) == POINT_TRIES:
            points, misses = [], 0
    passing = "" if accept is None else " that pass accept"
    raise RuntimeError(
        f"spawn_points: could not place {count} points {min_distance} m apart{passing} in x {x_range}, "
        f"y {y_range} in {max_tries} candidates"
    )
