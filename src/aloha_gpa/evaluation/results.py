"""What every evaluation shares, whichever the family: its first seed, its summary file, its rows."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from aloha_gpa.files import write_json

INFO_FILE = "eval_info.json"
"""The file an evaluation folder's result is written to (``write_info``)."""

EVAL_SEED = 1000
"""Seed of the first evaluation episode (episode ``i`` uses ``EVAL_SEED + i``), ACT's and the
benchmarks' convention; demonstrations are recorded from seed 0 upwards."""


def write_info(folder: str | Path, payload: dict[str, Any]) -> Path:
    """``folder/eval_info.json`` (the folder made if missing), written atomically; returns its path."""
    Path(folder).mkdir(parents=True, exist_ok=True)
    return write_json(Path(folder) / INFO_FILE, payload)


def rate_line(label: str, rate: dict[str, Any], width: int) -> str:
    """One table row of a ``success_rate`` record: ``label  k/n  rate  [low, high]``."""
    low, high = rate["ci95"]
    count = f"{rate['successes']}/{rate['episodes']}"
    return f"{label:<{width}} {count:>9} {rate['rate']:>7.1%}  [{low:6.1%}, {high:6.1%}]"
