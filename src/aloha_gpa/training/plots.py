"""Loss curves from ``metrics.jsonl`` files, as a PNG (matplotlib, headless)."""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path


def read_metrics(path: str | os.PathLike) -> list[dict]:
    """The records of a ``metrics.jsonl`` file."""
    return [json.loads(line) for line in Path(path).read_text().splitlines() if line.strip()]


def plot_loss_curves(
    runs: Mapping[str, str | os.PathLike], out: str | os.PathLike, ylabel: str = "loss (L1 + KL)"
) -> Path:
    """Training (solid) and validation (dashed, markers) loss of each named run, log scale."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    figure, axis = plt.subplots(figsize=(7, 4))
    for index, (name, path) in enumerate(runs.items()):
        records = read_metrics(path)
        colour = f"C{index}"
        train = [(r["step"], r["loss"]) for r in records if "loss" in r]
        val = [(r["step"], r["val_loss"]) for r in records if "val_loss" in r]
        if train:
            axis.plot(*zip(*train, strict=True), color=colour, label=f"{name} train")
        if val:
            axis.plot(*zip(*val, strict=True), "o--", color=colour, label=f"{name} val")
    axis.set(xlabel="step", ylabel=ylabel, yscale="log")
    axis.grid(alpha=0.3)
    axis.legend(fontsize=8)
    figure.tight_layout()
    out = Path(out)
    temporary = out.with_name(f".{out.stem}.tmp{out.suffix}")
    figure.savefig(temporary, dpi=100)
    plt.close(figure)
    os.replace(temporary, out)
    return out
