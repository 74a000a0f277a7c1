"""Progress of a long step, for whoever shows it: the library never prints.

A step that can take long (a STEP file's conversion) calls :func:`stage` with what it is
doing; a command that shows progress (on a terminal) listens with :func:`listening`.
Without a listener a stage costs nothing.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator

__all__ = ["listening", "stage"]

_listener: Callable[[str], None] | None = None


def stage(text: str) -> None:
    """Say that the work now does *text* (``"part.step (57 kB): converting the STEP file"``)."""
    if _listener is not None:
        _listener(text)


@contextlib.contextmanager
def listening(callback: Callable[[str], None]) -> Iterator[None]:
    """Pass every :func:`stage` of the block to *callback*."""
    global _listener
    before, _listener = _listener, callback
    try:
        yield
    finally:
        _listener = before
