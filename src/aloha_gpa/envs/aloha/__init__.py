"""The two ALOHA tasks, one file each."""

from aloha_gpa.envs.aloha.base import AlohaTask, EpisodeProgress
from aloha_gpa.envs.aloha.insertion import InsertionTask
from aloha_gpa.envs.aloha.transfer_cube import TransferCubeTask

TASKS: dict[str, type[AlohaTask]] = {
    TransferCubeTask.name: TransferCubeTask,
    InsertionTask.name: InsertionTask,
}

__all__ = ["TASKS", "AlohaTask", "EpisodeProgress", "InsertionTask", "TransferCubeTask"]
