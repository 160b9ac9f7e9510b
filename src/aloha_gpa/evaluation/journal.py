"""A journal of finished evaluation episodes, one JSON line each, so an interrupted run resumes.

An evaluation of hundreds of episodes takes most of an hour on a laptop CPU. Every finished
episode is appended to ``episodes.jsonl`` beside ``eval_info.json``; a rerun of the same evaluation
takes the journal's episodes as they are and runs only the missing ones. Episodes are
deterministic in their seeds, so the result is the one an uninterrupted run gives.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Hashable
from dataclasses import asdict
from pathlib import Path
from typing import Any, Generic, TypeVar

JOURNAL_FILE = "episodes.jsonl"
"""The journal's file name, in the evaluation's output folder."""

Record = TypeVar("Record")


class EpisodeJournal(Generic[Record]):
    """The finished episodes of one evaluation, keyed by ``key(record)``.

    The first line is ``header``, what names the evaluation (checkpoint, seeds, settings); a journal
    of another evaluation is refused rather than mixed in, and one without a readable header is
    started afresh. A line cut short by a kill is ignored. ``record_type`` is a dataclass whose
    fields the lines hold (``asdict`` written, ``record_type(**fields)`` read).
    """

    def __init__(
        self,
        path: str | Path,
        header: dict[str, Any],
        record_type: Callable[..., Record],
        key: Callable[[Record], Hashable],
    ) -> None:
        self.path = Path(path)
        self.key = key
        self.done: dict[Hashable, Record] = {}
        header = json.loads(json.dumps(header))  # as it reads back (tuples become lists)
        lines = self.path.read_text().splitlines() if self.path.is_file() else []
        found = self._parse(lines[0]) if lines else None
        if found is not None and found != header:
            raise ValueError(
                f"{self.path}: journal of another evaluation ({found}), not {header}; "
                "remove it or choose another --out"
            )
        if found == header:
            for line in lines[1:]:
                fields = self._parse(line)
                if fields is not None:
                    record = record_type(**fields)
                    self.done[key(record)] = record
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._rewrite(header)

    @staticmethod
    def _parse(line: str) -> dict[str, Any] | None:
        try:
            fields = json.loads(line)
        except json.JSONDecodeError:
            return None
        return fields if isinstance(fields, dict) else None

    def _rewrite(self, header: dict[str, Any]) -> None:
        """The header and the complete records only (drops a cut-off last line)."""
        lines = [json.dumps(header)] + [json.dumps(asdict(record)) for record in self.done.values()]
        temporary = self.path.with_name(f"{self.path.name}.tmp-{os.getpid()}")
        temporary.write_text("\n".join(lines) + "\n")
        os.replace(temporary, self.path)  # a kill here leaves the old journal, never half of one

    def append(self, record: Record) -> None:
        """Add a finished episode (written at once)."""
        with self.path.open("a") as journal:
            journal.write(json.dumps(asdict(record)) + "\n")
        self.done[self.key(record)] = record
