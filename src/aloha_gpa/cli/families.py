"""Which family a command's input belongs to, and that family's side of the command.

Every command finds the family once (from ``--policy``, the checkpoint, the data, the task or the
episode file), rejects the flags of the other family (:class:`~aloha_gpa.cli.scope.FlagScope`)
and hands over to the family's :class:`CommandFamily`; the command modules do not branch on it.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import Protocol

from aloha_gpa.cli.chunk import ChunkCommands
from aloha_gpa.cli.keyframe import KeyframeCommands
from aloha_gpa.cli.scope import FlagScope
from aloha_gpa.envs import EnvConfig, suite_of
from aloha_gpa.training.config import TrainConfig


class CommandFamily(Protocol):
    """A family's side of the ``aloha-gpa`` commands."""

    name: str
    policies: tuple[str, ...]
    owners: frozenset[str]

    def train_config(self, args: argparse.Namespace) -> TrainConfig: ...
    def pretrain_grasp(self, args: argparse.Namespace) -> None: ...
    def evaluate(self, args: argparse.Namespace) -> None: ...
    def oracle(self, args: argparse.Namespace) -> None: ...
    def fps(self, args: argparse.Namespace, policies: list[str], device: str) -> None: ...
    def generate(self, args: argparse.Namespace, env: EnvConfig, episodes: int, out: Path) -> None: ...
    def inspect(self, files: list[Path]) -> None: ...
    def view(self, episode: Path, save: Path | None) -> None: ...


FAMILIES: dict[str, CommandFamily] = {"chunk": ChunkCommands(), "keyframe": KeyframeCommands()}
FAMILY_OF_SUITE = {"aloha": "chunk", "panda": "keyframe"}
"""The suite each family's policies are trained and evaluated in."""


def of_policy(name: str, flag: str = "--policy") -> CommandFamily:
    """The family of a policy name (``act`` -> chunk, ``rvt2`` -> keyframe); ``flag`` names it in errors."""
    for family in FAMILIES.values():
        if name in family.policies:
            return family
    allowed = [policy for family in FAMILIES.values() for policy in family.policies]
    raise ValueError(f"{flag}: unknown policy {name!r}; allowed: {allowed}")


def of_task(task: str) -> CommandFamily:
    """The family whose suite holds ``task``."""
    return FAMILIES[FAMILY_OF_SUITE[suite_of(task).name]]


def of_checkpoint(path: str | os.PathLike) -> CommandFamily:
    """The family of the policy a run or checkpoint folder holds (read from its config, not loaded)."""
    from aloha_gpa.training.loading import checkpoint_policy

    return of_policy(checkpoint_policy(path))


def of_episode_file(path: Path) -> CommandFamily:
    """The family an episode file's layout belongs to."""
    from aloha_gpa.data.keyframe.episode import is_keyframe_file

    return FAMILIES["keyframe" if is_keyframe_file(path) else "chunk"]


def of_data(paths: list[Path]) -> CommandFamily:
    """The family of a data argument: keyframe task folders (or their parent), else an ALOHA folder."""
    from aloha_gpa.data.keyframe.dataset import keyframe_files

    try:
        return FAMILIES["keyframe" if keyframe_files(paths) else "chunk"]
    except ValueError:
        return FAMILIES["chunk"]


def reject_other_family(
    scope: FlagScope, args: argparse.Namespace, family: CommandFamily, subject: str
) -> None:
    """A one-line error for a flag of the other family: ``subject`` names what decided the family."""
    scope.reject_others(args, family.owners, f"{subject} is for {family.name} policies")
