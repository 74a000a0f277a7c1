"""The cyclic garbage collector paused while many small acyclic objects are made."""

from __future__ import annotations

import contextlib
import gc
from collections.abc import Iterator


@contextlib.contextmanager
def paused() -> Iterator[None]:
    """The collector off for the block (and back on after it, if it was on).

    Building tens of thousands of grasps, or the millions of values of a big document,
    makes the collector walk every new object again and again although none of them holds
    a cycle: half to two thirds of the time, for nothing.
    """
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()
