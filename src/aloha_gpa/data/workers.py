"""A pool of recording processes, each with its share of the cores for the software renderer."""

from __future__ import annotations

import multiprocessing
import multiprocessing.pool
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field


def _renderer_threads(cores_per_worker: int) -> int:
    """llvmpipe's ``LP_NUM_THREADS`` for a worker with this many cores: with one core, 0 (raster
    in the worker's own thread, 5% faster than handing every frame to one helper thread)."""
    return cores_per_worker if cores_per_worker > 1 else 0


def _init_worker(gl_threads: int) -> None:
    """Give each worker's software renderer its share of the cores (llvmpipe reads it at start)."""
    os.environ.setdefault("LP_NUM_THREADS", str(gl_threads))


@dataclass
class WorkerPool:
    """Maps jobs over worker processes (or in this process when there is one worker)."""

    workers: int
    pool: multiprocessing.pool.Pool | None = field(default=None, init=False)

    def __enter__(self) -> WorkerPool:
        if self.workers > 1:
            threads = _renderer_threads((os.cpu_count() or 1) // self.workers)
            context = multiprocessing.get_context("spawn")  # GL contexts do not survive fork
            self.pool = context.Pool(self.workers, initializer=_init_worker, initargs=(threads,))
        return self

    def __exit__(self, *exc) -> None:
        if self.pool is not None:
            self.pool.terminate() if exc[0] else self.pool.close()
            self.pool.join()

    def map(self, function: Callable, jobs: list, ordered: bool = True) -> Iterator:
        if self.pool is None:
            return map(function, jobs)
        return (self.pool.imap if ordered else self.pool.imap_unordered)(function, jobs)
