"""Keys of the dicts that flow from the environments and the datasets into the policies.

An environment observation holds ``QPOS``, ``QVEL``, ``ENV_STATE`` (privileged object state) and
``IMAGES`` {camera: (H, W, 3) uint8}. A policy observation (``evaluation``) and a training batch
(``data.DemoDataset``) share ``IMAGES`` (B, V, 3, H, W) uint8 and ``QPOS`` (B, state); the
observation adds ``ENV_STATE`` (for oracles), the batch ``ACTION`` (B, k, action) and ``IS_PAD``
(B, k). A grasp batch (``data.GraspDataset``) holds ``IMAGES``, ``POSE`` (B, arms, 9), ``VALID``.
"""

IMAGES = "images"
QPOS = "qpos"
QVEL = "qvel"
ACTION = "action"
IS_PAD = "is_pad"
ENV_STATE = "env_state"
EPISODE = "episode"
STEP = "t"
POSE = "pose"
VALID = "valid"
