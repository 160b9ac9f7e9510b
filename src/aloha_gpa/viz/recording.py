"""The rerun recording file both families' loggers write to: atomic on success, discarded on error."""

from __future__ import annotations

import os
import sys
from pathlib import Path
from types import TracebackType
from typing import Self

import rerun as rr


class RecordingFile:
    """One rerun recording written to an .rrd file (headless), or streamed to a spawned viewer.

    The file is written under a temporary name in the same folder and renamed on :meth:`close`;
    leaving a ``with`` block by an exception discards it. ``path=None`` streams to a newly spawned
    rerun viewer instead. Both families' loggers write through one.
    """

    def __init__(self, path: str | os.PathLike | None, *, application_id: str = "aloha_gpa") -> None:
        self.path = None if path is None else Path(path)
        self._recording = rr.RecordingStream(application_id)
        self._recording.set_log_time_enabled(False)  # only our two timelines
        self._open = True
        if self.path is None:
            viewer = Path(sys.executable).with_name("rerun")  # this SDK's viewer, venv activated or not
            rr.spawn(executable_path=str(viewer) if viewer.exists() else None, recording=self._recording)
            self._temporary = None
        else:
            self._temporary = self.path.with_name(f"{self.path.name}.tmp-{os.getpid()}")
            self._recording.save(self._temporary)

    @property
    def recording(self) -> rr.RecordingStream:
        """The underlying stream, for logging other layouts into the same file."""
        return self._recording

    def close(self) -> None:
        """Flush everything and move the file to its final name."""
        if self._open:
            self._finish()
            if self._temporary is not None:
                os.replace(self._temporary, self.path)

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if exc_type is None:
            self.close()
        elif self._open:
            self._finish()
            if self._temporary is not None:
                self._temporary.unlink(missing_ok=True)

    def _finish(self) -> None:
        self._recording.flush()
        self._recording.disconnect()  # writes the file's footer and closes it
        self._open = False
