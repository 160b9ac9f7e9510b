"""The HDF5 episode layout, in one place.

One file per episode, ACT's layout plus our additions. ``T`` is the episode length, ``H`` and
``W`` the image size; every dataset has the same ``T``. Observation ``t`` is what the robot saw
before action ``t``; ``/reward[t]`` is the stage after action ``t`` was applied.

=============================== ======= ========== ===== ==========================================
key                             kind    dtype      shape  meaning
=============================== ======= ========== ===== ==========================================
``sim``                         attr    bool              simulated episode (ACT)
``/observations/qpos``          dataset float32    T,14   arm joints + normalised gripper (ACT)
``/observations/qvel``          dataset float32    T,14   joint velocities (ACT)
``/observations/images/<cam>``  dataset uint8   T,H,W,3   one camera, one frame per chunk (ACT)
``/action``                     dataset float32    T,14   joint targets + normalised gripper (ACT)
``/reward``                     dataset uint8      T      reward stage after each action
``schema_version``              attr    int               :data:`SCHEMA_VERSION`
``task``                        attr    str               ``transfer_cube`` or ``insertion``
``control_hz``                  attr    int               50 or 100
``seed``                        attr    int               seed of the object poses (and noise)
``physics``                     attr    str               physics profile (``act2023``/``current``)
``initial_env_state``           attr    float64    7|14   object qpos at reset
``success``                     attr    bool              max reward reached 4 (ACT's rule)
``strict_success``              attr    bool              the task's strict success
``max_reward``                  attr    int               highest stage over the episode (*)
``grasp_steps_left``            attr    int64      n      steps where the left gripper closes
``grasp_steps_right``           attr    int64      n      steps where the right gripper closes
=============================== ======= ========== ===== ==========================================

Files written by ACT's own recorder carry only the keys marked ACT; they read as well (our
metadata is then ``None``). qpos/qvel/action may be float32 or float64 on read.

(*) The library calls this value ``max_stage`` (``EpisodeInfo.max_stage``, evaluation records);
the attribute keeps the name ``max_reward`` so that files recorded earlier stay readable.

File names are ACT's: ``episode_0.hdf5``, ``episode_1.hdf5``, ... (ACT's ``load_data`` opens
``episode_{i}.hdf5`` for i in 0..n-1). Folders written before this naming
(``episode_000.hdf5``) read too: :func:`episode_index` parses both.
"""

from __future__ import annotations

from dataclasses import dataclass

from aloha_gpa.envs.aloha.constants import STATE_SIZE

SCHEMA_VERSION = 1
"""Bumped whenever a key, dtype or meaning changes."""

QPOS = "/observations/qpos"
QVEL = "/observations/qvel"
IMAGES = "/observations/images"
ACTION = "/action"
REWARD = "/reward"


@dataclass(frozen=True)
class DatasetSpec:
    """What one dataset must look like: a dtype class and a shape whose first entry is ``T``.

    ``dtype`` is ``"float"`` (float32 written; float32 or float64 read), ``"uint8"`` or
    ``"integer"``; ``None`` in ``shape`` means any size.
    """

    key: str
    dtype: str
    shape: tuple[int | None, ...]
    required: bool = True


ACTION_SPEC = DatasetSpec(ACTION, "float", (None, STATE_SIZE))
"""Checked first: its length is the episode length every other dataset must match."""
STEP_SPECS = (
    DatasetSpec(QPOS, "float", (None, STATE_SIZE)),
    DatasetSpec(QVEL, "float", (None, STATE_SIZE)),
    DatasetSpec(REWARD, "integer", (None,), required=False),
)
IMAGE_SPEC = DatasetSpec(IMAGES + "/<camera>", "uint8", (None, None, None, 3))
"""Every camera under ``/observations/images`` follows this spec."""

ATTR_SIM = "sim"
ATTR_SCHEMA_VERSION = "schema_version"
ATTR_TASK = "task"
ATTR_CONTROL_HZ = "control_hz"
ATTR_SEED = "seed"
ATTR_PHYSICS = "physics"
ATTR_INITIAL_ENV_STATE = "initial_env_state"
ATTR_SUCCESS = "success"
ATTR_STRICT_SUCCESS = "strict_success"
ATTR_MAX_STAGE = "max_reward"  # the attribute's historical name, see the note above
ATTR_GRASP_STEPS = {"left": "grasp_steps_left", "right": "grasp_steps_right"}

OUR_ATTRS = (
    ATTR_SCHEMA_VERSION,
    ATTR_TASK,
    ATTR_CONTROL_HZ,
    ATTR_SEED,
    ATTR_PHYSICS,
    ATTR_INITIAL_ENV_STATE,
    ATTR_SUCCESS,
    ATTR_STRICT_SUCCESS,
    ATTR_MAX_STAGE,
    *ATTR_GRASP_STEPS.values(),
)
"""Attributes every file we write carries; a file with none of them is an ACT file."""
