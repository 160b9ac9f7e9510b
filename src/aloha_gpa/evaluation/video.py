"""Episode videos: frames streamed into an mp4 that appears only once it is complete."""

from __future__ import annotations

import os
from pathlib import Path
from types import TracebackType

import imageio.v2 as imageio
import numpy as np


class VideoWriter:
    """An mp4 (H.264) written to a temporary file and renamed into place on a clean exit.

    Use as a context manager; an exception deletes the partial file, so a folder never holds a
    truncated video.
    """

    def __init__(self, path: Path, fps: int) -> None:
        self.path = Path(path)
        self._temporary = self.path.with_name(f"{self.path.stem}.tmp-{os.getpid()}{self.path.suffix}")
        # macro_block_size=2: H.264 needs even sizes; odd ones are padded up instead of failing.
        self._writer = imageio.get_writer(
            self._temporary, fps=fps, codec="libx264", macro_block_size=2, ffmpeg_log_level="error"
        )

    def append(self, frame: np.ndarray) -> None:
        """Add one (H, W, 3) uint8 frame."""
        self._writer.append_data(frame)

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self._writer.close()
        if exc_type is None:
            os.replace(self._temporary, self.path)
        else:
            self._temporary.unlink(missing_ok=True)
