"""A progress line on the terminal: what a long step does, and the seconds since it began.

Shown only when standard error is a terminal (never in a pipe, a log or with -q): the
line is rewritten in place every second and erased before the command prints its table.
"""

from __future__ import annotations

import contextlib
import sys
import threading
import time
from collections.abc import Iterator

from .. import _progress

__all__ = ["terminal_progress"]


class _Line:
    def __init__(self, stream) -> None:
        self.stream = stream
        self.text = ""
        self.t0 = 0.0
        self.shown = 0
        self.lock = threading.Lock()
        self.stop = threading.Event()
        self.thread: threading.Thread | None = None

    def stage(self, text: str) -> None:
        with self.lock:
            if not self.text:
                self.t0 = time.monotonic()  # the seconds count from the first stage
            self.text = text
        self.draw()
        if self.thread is None:
            self.thread = threading.Thread(target=self._tick, daemon=True)
            self.thread.start()

    def _tick(self) -> None:
        while not self.stop.wait(1.0):
            self.draw()

    def draw(self) -> None:
        with self.lock:
            line = f"{self.text}, {time.monotonic() - self.t0:.0f} s"
            pad = max(0, self.shown - len(line))
            self.stream.write("\r" + line + " " * pad)
            self.stream.flush()
            self.shown = len(line)

    def close(self) -> None:
        self.stop.set()
        if self.thread is not None:
            self.thread.join()
        with self.lock:
            if self.shown:
                self.stream.write("\r" + " " * self.shown + "\r")
                self.stream.flush()
            self.shown = 0


@contextlib.contextmanager
def terminal_progress(*, quiet: bool = False, stream=None) -> Iterator[None]:
    """Show the library's progress stages on *stream* (standard error) if it is a terminal."""
    stream = stream or sys.stderr
    if quiet or not stream.isatty():
        yield
        return
    line = _Line(stream)
    try:
        with _progress.listening(line.stage):
            yield
    finally:
        line.close()
