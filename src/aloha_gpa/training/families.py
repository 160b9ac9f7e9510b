"""Policy families: what the one trainer needs to know about chunk and keyframe policies.

The trainer (optimiser, schedule, batch order, validation, checkpoints, resume, DDP) is shared;
a family supplies the data description saved with a run, the train / validation datasets, and
how the policy is built for training and rebuilt from a checkpoint:

- ``chunk``: ``act``, ``ram``, ``gpa_act``, ``gpa_ram`` on one ALOHA data folder (a
  :class:`~aloha_gpa.data.Recording`, ``DemoDataset``, the train set's normaliser);
- ``keyframe``: ``rvt2``, ``c2f_ram``, ``c_ram``, ``gpa_rvt2``, ``gpa_c2f_ram`` on Panda task
  folders (a :class:`~aloha_gpa.data.keyframe.recording.KeyframeRecording`, ``KeyframeDataset``,
  sampled task-uniformly, split per task; the ``gpa_*`` with a pretrained keyframe detector).
"""

from __future__ import annotations

from typing import Any, Protocol

from torch import nn

from aloha_gpa.training.chunk.family import ChunkFamily
from aloha_gpa.training.config import TrainConfig
from aloha_gpa.training.data import TrainingData
from aloha_gpa.training.keyframe.family import KeyframeFamily


class Family(Protocol):
    """What a policy family supplies to the trainer and to ``load_policy``."""

    name: str
    loss_label: str

    def read_recording(self, config: TrainConfig) -> Any: ...
    def recording_from_dict(self, values: dict[str, Any]) -> Any: ...
    def datasets(self, config: TrainConfig, recording: Any) -> TrainingData: ...
    def build(self, config: TrainConfig, data: TrainingData) -> nn.Module: ...
    def rebuild(self, config: TrainConfig) -> nn.Module: ...
    def info(self, config: TrainConfig, recording: Any) -> dict[str, Any]: ...


CHUNK, KEYFRAME = ChunkFamily(), KeyframeFamily()


def family_of(config: TrainConfig) -> Family:
    """The family a training configuration's policy belongs to."""
    return KEYFRAME if config.is_keyframe else CHUNK
