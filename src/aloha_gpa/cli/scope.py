"""Flags that apply to one family of policies (or one suite's tasks) only.

Each such flag says so at the start of its help (``chunk policies only: ...``) and is rejected
with a one-line error when it is given for the other family, instead of being dropped unread.
A flag "is given" when its value differs from its default, so scoped flags default to ``None``
(or ``False`` for a switch) and the family fills in its own default.
"""

from __future__ import annotations

import argparse
from collections.abc import Collection
from dataclasses import dataclass, field
from typing import Any

CHUNK = "chunk policies"
KEYFRAME = "keyframe policies"
ALOHA_TASKS = "ALOHA tasks"
PANDA_TASKS = "Panda tasks"
OWNER_OF_SUITE = {"aloha": ALOHA_TASKS, "panda": PANDA_TASKS}


@dataclass
class FlagScope:
    """The scoped flags of one command: ``dest -> (flag, owner, default)``."""

    flags: dict[str, tuple[str, str, Any]] = field(default_factory=dict)

    def add(self, parser: argparse.ArgumentParser, *names: str, owner: str, **kwargs: Any) -> argparse.Action:
        """``parser.add_argument`` for a flag of ``owner`` only (its help starts with the owner)."""
        kwargs["help"] = f"{owner} only: {kwargs.get('help', '')}"
        action = parser.add_argument(*names, **kwargs)
        self.flags[action.dest] = (action.option_strings[0], owner, action.default)
        return action

    def reject_others(self, args: argparse.Namespace, allowed: Collection[str], subject: str) -> None:
        """A one-line error for the first flag ``args`` sets whose owner is not ``allowed``.

        ``subject`` completes the message, e.g. ``"act is for chunk policies"``.
        """
        for dest, (flag, owner, default) in self.flags.items():
            if owner not in allowed and getattr(args, dest) != default:
                raise ValueError(f"{flag}: applies to {owner} only; {subject}")
