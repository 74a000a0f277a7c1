"""How o3dgrasp writes its JSON documents: JSON-ready values and the one text layout.

Floats are rounded to 1e-9 (of the unit they are in), so that last-bit noise can never
change the bytes of a file; long lists (a gripper's grasps, an instance's free grasps) are
written one entry per line, everything else indented.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence

import numpy as np

__all__ = ["clean", "dumps", "rounded"]


def clean(value):
    """JSON-ready copy: numpy to Python, floats rounded to 1e-9, -0.0 to 0.0, NaN to None."""
    if isinstance(value, dict):
        return {k: clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [clean(v) for v in value]
    if isinstance(value, np.ndarray):
        return clean(value.tolist())
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        return round(float(value), 9) + 0.0 if math.isfinite(value) else None
    return value


def rounded(array: np.ndarray) -> list:
    """Vectorised :func:`clean` of a float array: rounded, NaN as None, nested lists."""
    a = np.round(np.asarray(array, dtype=np.float64), 9) + 0.0
    if np.isfinite(a).all():
        return a.tolist()
    return clean(a.tolist())


def dumps(
    document: dict,
    *,
    one_per_line: tuple[str, ...] = ("grasps",),
    lines: Sequence[list[str]] | None = None,
) -> str:
    """JSON text: indented, except that each entry of a ``grasps`` list sits on one line.

    One grasp per line keeps files of thousands of grasps readable and diffable, and lets
    the C encoder do the bulk of the work (Python's indenting encoder is ~10x slower).
    *one_per_line* names the lists written that way (a picks document's ``free``).
    *lines*, if given, are those lists' entries already as JSON lines, in document order
    (the lists themselves are then empty).
    """
    lists: list[list] = []

    def mark(value):
        if isinstance(value, dict):
            return {
                k: (_placeholder(lists, v) if k in one_per_line else mark(v))
                for k, v in value.items()
            }
        if isinstance(value, list):
            return [mark(v) for v in value]
        return value

    text = json.dumps(mark(document), indent=1)
    if lines is None:
        lines = [[json.dumps(g) for g in entries] for entries in lists]
    for i, entries in enumerate(lines):
        body = ",\n".join(entries)
        # json.dumps writes the placeholder's NUL as \u0000, which real text never contains
        text = text.replace(f'"\\u0000grasps{i}"', f"[\n{body}\n]" if entries else "[]", 1)
    return text + "\n"


def _placeholder(lists: list[list], grasps: list) -> str:
    lists.append(grasps)
    return f"\u0000grasps{len(lists) - 1}"
