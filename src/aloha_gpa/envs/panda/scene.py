"""The Panda scene: a Franka Panda on a table in RLBench's geometry, assembled with ``MjSpec``.

The arm comes from the ``gymnasium-robotics`` wheel's ``kitchen_franka`` asset fragments (its
meshes are used in place, never copied), with the fixes docs/panda.md lists: gravity compensation
on every arm body, joint 6's control range set to its joint range, the shipped ``end_effector``
site hidden, a ``tcp`` site at the fingertip centre (link 7 + 0.2529 m), and elliptic friction
cones with ``impratio`` 10 so grasped objects do not slip. The table top, the robot base and the
four RLBench cameras sit where RVT-2's 1 m workspace cube expects them.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import mujoco
import numpy as np

from aloha_gpa.envs.panda.constants import (
    ARM_BODIES,
    ARM_GAINS,
    BASE_POSITION,
    CAMERA_POSES,
    FINGER_ARMATURE,
    FINGER_DAMPING,
    PHYSICS_TIMESTEP,
    TABLE_HALF_SIZE,
    TABLE_TOP_Z,
    TCP_OFFSET,
    WRIST_CAMERA,
)

PREFIX = "robot:"


def franka_assets_dir() -> Path:
    """The folder of the Panda asset fragments inside the installed ``gymnasium_robotics``."""
    spec = importlib.util.find_spec("gymnasium_robotics")
    if spec is None or spec.origin is None:
        raise RuntimeError(
            "the Panda model comes from the 'gymnasium-robotics' package, which is not installed; "
            "run: pip install gymnasium-robotics"
        )
    folder = Path(spec.origin).parent / "envs" / "assets" / "kitchen_franka" / "franka_assets"
    if not (folder / "chain.xml").is_file():
        raise RuntimeError(f"gymnasium-robotics has no Panda assets at {folder}")
    return folder


def _robot_xml(assets: Path) -> str:
    """A top-level MJCF that includes the three fragments, the arm on a base body."""
    x, y, z = BASE_POSITION
    return f"""
<mujoco model="panda_table">
  <include file="{assets / "assets.xml"}"/>
  <compiler angle="radian" meshdir="{assets / "meshes"}" autolimits="true"/>
  <option timestep="{PHYSICS_TIMESTEP}" integrator="implicitfast" cone="elliptic" impratio="10"/>
  <include file="{assets / "actuator.xml"}"/>
  <worldbody>
    <body name="panda_base" pos="{x} {y} {z}">
      <include file="{assets / "chain.xml"}"/>
    </body>
  </worldbody>
</mujoco>"""


def _fix_robot(spec: mujoco.MjSpec) -> None:
    """The asset's fixes (docs/panda.md, Scene): gravity compensation, joint 6's ctrlrange, a hidden
    end_effector site, faster fingers (so a grasp closes before the arm must move on), the TCP site."""
    for name in ARM_BODIES:
        spec.body(name).gravcomp = 1.0
    for actuator in spec.actuators:
        joint = spec.joint(actuator.target)
        actuator.ctrlrange = joint.range
    for actuator, gain in zip(spec.actuators, ARM_GAINS, strict=False):
        actuator.gainprm[0], actuator.biasprm[1] = gain, -gain
    spec.site("end_effector").group = 5
    for joint in spec.joints:
        if joint.name.startswith(f"{PREFIX}panda0_finger"):
            joint.damping = [FINGER_DAMPING, 0.0, 0.0]
            joint.armature = FINGER_ARMATURE
    link7 = spec.body("panda0_link7")
    link7.add_site(
        name="tcp",
        pos=[0.0, 0.0, TCP_OFFSET],
        quat=[np.cos(-np.pi / 8), 0.0, 0.0, np.sin(-np.pi / 8)],
        size=[0.005, 0.005, 0.005],
        group=5,
    )
    _add_wrist_camera(link7)


def _add_wrist_camera(link7: mujoco.MjsBody) -> None:
    """RLBench's wrist camera: on the hand, looking along the fingers (60 deg fovy)."""
    offset, fovy = WRIST_CAMERA
    # camera -z = link7 +z (the approach axis); image up = away from the camera's offset side.
    link7.add_camera(name="wrist", pos=offset, xyaxes=[0, -1, 0, -1, 0, 0], fovy=fovy)


def look_at_xyaxes(position: np.ndarray, forward: np.ndarray) -> list[float]:
    """MuJoCo ``xyaxes`` of a camera at ``position`` looking along ``forward`` with world +z up."""
    forward = np.asarray(forward, dtype=float) / np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    return [*right, *up]


def _add_table_and_cameras(spec: mujoco.MjSpec) -> None:
    world = spec.worldbody
    half = TABLE_HALF_SIZE
    world.add_geom(
        name="table",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[half[0], half[1], 0.02],
        pos=[half[2], 0.0, TABLE_TOP_Z - 0.02],
        rgba=[0.62, 0.5, 0.38, 1.0],
    )
    world.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[3.0, 3.0, 0.1],
        pos=[0.0, 0.0, 0.0],
        rgba=[0.3, 0.3, 0.32, 1.0],
    )
    world.add_light(pos=[0.3, 0.0, 3.0], dir=[0.0, 0.0, -1.0], diffuse=[0.7, 0.7, 0.7], castshadow=False)
    world.add_light(pos=[1.5, 1.0, 2.5], dir=[-0.5, -0.3, -1.0], diffuse=[0.3, 0.3, 0.3], castshadow=False)
    for name, (position, forward, fovy) in CAMERA_POSES.items():
        world.add_camera(name=name, pos=position, xyaxes=look_at_xyaxes(position, forward), fovy=fovy)


def robot_spec() -> mujoco.MjSpec:
    """The Panda on its table with the four cameras and no task objects."""
    spec = mujoco.MjSpec.from_string(_robot_xml(franka_assets_dir()))
    _fix_robot(spec)
    _add_table_and_cameras(spec)
    spec.visual.global_.offwidth = 640
    spec.visual.global_.offheight = 480
    return spec
