"""Physics profiles: which MuJoCo behaviour an environment runs on.

ACT's benchmark and its scripted demonstrations were tuned on MuJoCo 2.3.7. Two later MuJoCo
changes break them (DESIGN section 4, "MuJoCo version trap"):

1. Since MuJoCo 3.0 a weld's rotational rows are softened with the body's *rotational* inverse
   weight (about 400x the translational one for ``gripper_link``), so the end-effector mocap weld
   lags its target orientation by degrees and the fingertips by centimetres.
2. Since MuJoCo 3.8 mesh-mesh contacts generate up to four points (multi-CCD), which holds the
   peg straighter and stops it short of the pin on replay.

``act2023`` undoes both (the weld's rotational inverse weight set to the translational one in
the end-effector scenes; multi-CCD disabled in every scene); ``current`` is today's MuJoCo
defaults, which is what gym-aloha runs. The profile is part of an environment's identity: demos,
checkpoints and evaluations must use the same one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from aloha_gpa.envs.aloha.constants import ARMS, gripper_body

if TYPE_CHECKING:
    import mujoco


@dataclass(frozen=True)
class PhysicsProfile:
    """A named set of model adjustments applied right after a scene is loaded.

    Attributes:
        name: the profile's identifier, recorded in episode files and checkpoints.
        description: one line for tables and ``--help``.
        isotropic_mocap_weld: in end-effector scenes, set each gripper body's rotational inverse
            weight to its translational one so the mocap weld is as stiff in rotation as it was
            before MuJoCo 3.0.
        single_point_mesh_contacts: disable multi-CCD (``mjDSBL_MULTICCD``) so mesh contacts make
            one point, as before MuJoCo 3.8.
    """

    name: str
    description: str
    isotropic_mocap_weld: bool
    single_point_mesh_contacts: bool

    def apply(self, model: mujoco.MjModel, *, has_mocap_weld: bool) -> None:
        """Adjust ``model`` in place (a raw ``mujoco.MjModel``)."""
        import mujoco  # here, so that describing the suite imports no simulator

        if self.isotropic_mocap_weld and has_mocap_weld:
            for arm in ARMS:
                body = model.body(gripper_body(arm)).id
                model.body_invweight0[body, 1] = model.body_invweight0[body, 0]
        if self.single_point_mesh_contacts:
            model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_MULTICCD)


PROFILES: dict[str, PhysicsProfile] = {
    "act2023": PhysicsProfile(
        name="act2023",
        description="the original benchmark's physics (MuJoCo 2.3.7 weld and contact behaviour)",
        isotropic_mocap_weld=True,
        single_point_mesh_contacts=True,
    ),
    "current": PhysicsProfile(
        name="current",
        description="today's MuJoCo defaults, as gym-aloha runs",
        isotropic_mocap_weld=False,
        single_point_mesh_contacts=False,
    ),
}
"""Every physics profile by name; the first, ``act2023``, is the default."""
