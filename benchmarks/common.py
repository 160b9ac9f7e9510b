"""Helpers shared by the benchmark scripts: machine description and result files."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time
from collections.abc import Callable, Hashable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from aloha_gpa.files import write_json

RESULTS_DIR = Path(__file__).parent / "results"


class StageError(RuntimeError):
    """A stage of a benchmark driver cannot go on (a failed command, a run short of its budget):
    the drivers print its message as one line instead of a traceback."""


def run_main(main: Callable[[], object]) -> None:
    """A driver's entry point: ``main()``, with a :class:`StageError` ending the process on one line."""
    try:
        main()
    except StageError as error:
        sys.exit(f"error: {error}")


FP32 = ("--no-bf16",)
"""Training flags of the benchmarks' runs (their detectors too): fp32 on every machine, so rows from the
AVX2 EPYC (bf16 emulated), the AVX-512 EPYC and the Xeon (bf16 native) compare; the precision
alone moved a keyframe policy's rate by 3 points."""

SIMD_LEVELS = ("amx_bf16", "avx512_bf16", "avx512f", "avx2")
"""CPU flags, widest first: the first one a machine has names its arithmetic in ``machine()``."""


def machine() -> dict[str, object]:
    """CPU model, its widest SIMD level (two "AMD EPYC" kinds differ: AVX2 only, or AVX-512 with
    native bf16), core count and Python version of this machine."""
    model, flags = platform.processor() or "unknown", set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
            if line.startswith("flags"):
                flags = set(line.split(":", 1)[1].split())
                break
    except OSError:
        pass
    simd = next((level for level in SIMD_LEVELS if level in flags), "unknown")
    return {"cpu": model, "simd": simd, "cores": os.cpu_count(), "python": platform.python_version()}


def write_result(name: str, payload: dict) -> Path:
    """Write ``payload`` to ``benchmarks/results/<name>.json`` atomically."""
    RESULTS_DIR.mkdir(parents=True, exist_ok=True)
    return write_json(RESULTS_DIR / f"{name}.json", payload)


def code_commit() -> str | None:
    """The short hash of the checkout's HEAD (``None`` outside a git checkout): which code a row measured."""
    try:
        out = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=Path(__file__).parent, capture_output=True, text=True
        )
    except OSError:
        return None
    return out.stdout.strip() or None


def today() -> str:
    """The UTC date, stamped on each result row a table builds from its own runs."""
    return time.strftime("%Y-%m-%d", time.gmtime())


def earlier_results(path: Path, identity: dict[str, Any]) -> dict[str, Any] | None:
    """The payload already at ``path`` when it measured the same experiment (every entry of
    ``identity`` equal), else ``None``.

    Long comparisons span sessions whose run folders may not survive (a new machine starts
    empty); the committed results file is what persists, so a table keeps the finished rows it
    cannot rebuild from the runs at hand instead of dropping them.
    """
    if not path.is_file():
        return None
    try:
        payload = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise ValueError(f"{path}: not valid JSON ({error}); remove it or restore it from git") from None
    if any(payload.get(key) != value for key, value in identity.items()):
        return None
    return payload


def merge_rows(
    earlier: list[dict[str, Any]], rebuilt: list[dict[str, Any]], key: Callable[[dict[str, Any]], Hashable]
) -> list[dict[str, Any]]:
    """``rebuilt`` rows, then the ``earlier`` rows whose ``key`` none of them has (earlier order)."""
    fresh = {key(row) for row in rebuilt}
    return [*rebuilt, *(row for row in earlier if key(row) not in fresh)]


def run_command(argv: list[str], threads: int, log: Path) -> None:
    """``python -m aloha_gpa.cli ARGV`` in a subprocess with ``threads`` torch threads, output to ``log``."""
    log.parent.mkdir(parents=True, exist_ok=True)
    environment = {**os.environ, "OMP_NUM_THREADS": str(threads), "TQDM_MININTERVAL": "30"}
    with log.open("a") as output:
        output.write(f"\n$ aloha-gpa {' '.join(argv)}\n")
        output.flush()
        result = subprocess.run(
            [sys.executable, "-m", "aloha_gpa.cli", *argv], env=environment, stdout=output, stderr=output
        )
    if result.returncode != 0:
        raise StageError(f"aloha-gpa {' '.join(argv)} failed (rc {result.returncode}); see {log}")


def trained_step(run: Path) -> int:
    """The step of a run's ``last`` checkpoint (0 when there is none)."""
    trainer = run / "checkpoints" / "last" / "trainer.json"
    return json.loads(trainer.read_text())["step"] if trainer.is_file() else 0


def require_trained(run: Path, steps: int | None = None) -> None:
    """Refuse to go on from a run short of its budget (``steps``, default its config's): a run
    stopped by SIGTERM saves ``last`` and exits normally, and must not be evaluated as finished."""
    target = steps or json.loads((run / "config.json").read_text())["train"]["steps"]
    if trained_step(run) < target:
        raise StageError(
            f"{run}: trained to step {trained_step(run)} of {target} (stopped early); "
            "rerun the command to continue"
        )


def in_parallel(function, items: list, jobs: int) -> None:
    """``function(item, threads)`` for every item, ``jobs`` at a time, the cores shared out among
    the jobs that run at once (one item gets them all, whatever ``jobs`` says)."""
    threads = max(1, (os.cpu_count() or 1) // max(1, min(jobs, len(items))))
    with ThreadPoolExecutor(jobs) as pool:
        for future in [pool.submit(function, item, threads) for item in items]:
            future.result()
