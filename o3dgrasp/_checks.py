"""The one set of validators: each returns the checked value or raises one line.

numpy is imported only by the array checks, so that settings (and ``o3dgrasp --help``)
stay light.

Every message names the parameter (and, with ``where``, the file or table it came from)
and the value it got, e.g. ``grip.toml: `compliance` must be finite and > 0, got -1``.
"""

from __future__ import annotations

import math
import numbers
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from .errors import InvalidInputError, SourceError

if TYPE_CHECKING:
    import numpy as np

__all__ = [
    "array_2d",
    "choice",
    "coordinate",
    "finite_rows",
    "integer",
    "known_keys",
    "length",
    "number",
    "positive",
    "readable_file",
    "rigid_transform",
    "rigid_transforms",
    "vector",
    "within_reach",
]


def _prefix(where: str | None) -> str:
    return f"{where}: " if where else ""


def number(
    name: str,
    value: object,
    *,
    low: float = -math.inf,
    low_open: bool = False,
    high: float = math.inf,
    where: str | None = None,
) -> float:
    """*value* as a float if it is a finite real number in the range, else a one-line error.

    ``low_open`` excludes *low* itself (``> low`` instead of ``>= low``).
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise InvalidInputError(f"{_prefix(where)}`{name}` must be a number, got {value!r}")
    result = float(value)
    above = result > low if low_open else result >= low
    if not (math.isfinite(result) and above and result <= high):
        bounds = []
        if math.isfinite(low):
            bounds.append(f"> {low:g}" if low_open else f">= {low:g}")
        if math.isfinite(high):
            bounds.append(f"<= {high:g}")
        text = "finite" + (" and " + " and ".join(bounds) if bounds else "")
        raise InvalidInputError(f"{_prefix(where)}`{name}` must be {text}, got {value!r}")
    return result


def positive(name: str, value: object, *, where: str | None = None) -> float:
    """A finite number > 0."""
    return number(name, value, low=0.0, low_open=True, where=where)


#: The longest length a gripper or part file may give: 10 m.  Beyond it a value is a
#: typo or a unit mistake, and rasterising it would ask for more memory than any machine has.
MAX_LENGTH_MM = 10_000.0


def length(
    name: str, value: object, *, where: str | None = None, low: float = 0.0, low_open: bool = True
) -> float:
    """A length in mm: finite, above *low* (> by default, >= without *low_open*), at most
    :data:`MAX_LENGTH_MM`."""
    return number(name, value, low=low, low_open=low_open, high=MAX_LENGTH_MM, where=where)


def coordinate(name: str, value: object, *, where: str | None = None) -> float:
    """A position along an axis in mm: finite, within :data:`MAX_LENGTH_MM` of the origin."""
    return number(name, value, low=-MAX_LENGTH_MM, high=MAX_LENGTH_MM, where=where)


def within_reach(points_mm: np.ndarray, *, where: str, what: str) -> None:
    """Refuse points (mm) farther than :data:`MAX_LENGTH_MM` from the origin along an axis."""
    import numpy as np

    reach = float(np.abs(points_mm).max(initial=0.0))
    if reach > MAX_LENGTH_MM:
        raise InvalidInputError(
            f"{where}: {what} reaches {reach:,.0f} mm from the TCP, more than "
            f"{MAX_LENGTH_MM:,.0f} mm (10 m): check its units (`mesh_units`)"
        )


def integer(name: str, value: object, *, low: int = 1, where: str | None = None) -> int:
    """An integer (not a bool) >= *low*."""
    if (
        isinstance(value, bool)
        or not isinstance(value, numbers.Integral | float)
        or not float(value).is_integer()
        or value < low
    ):
        raise InvalidInputError(
            f"{_prefix(where)}`{name}` must be an integer >= {low}, got {value!r}"
        )
    return int(value)


def choice(name: str, value: object, choices: Iterable[str], *, where: str | None = None) -> str:
    """*value* if it is one of *choices*."""
    choices = tuple(choices)
    if value not in choices:
        raise InvalidInputError(
            f"{_prefix(where)}`{name}` must be one of {', '.join(choices)}; got {value!r}"
        )
    return value  # type: ignore[return-value]


def known_keys(table: dict, allowed: Iterable[str], *, where: str, what: str) -> None:
    """Refuse keys of *table* outside *allowed* (a typo must not be ignored silently)."""
    allowed = set(allowed)
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise InvalidInputError(
            f"{where}: unknown key{'s' if len(unknown) > 1 else ''} {', '.join(map(repr, unknown))}"
            f" in {what} (expected: {', '.join(sorted(allowed))})"
        )


def vector(name: str, value: object, size: int, *, where: str | None = None) -> np.ndarray:
    """*size* finite numbers as a float64 array."""
    import numpy as np

    try:
        v = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidInputError(
            f"{_prefix(where)}`{name}` must be {size} numbers, got {value!r}"
        ) from None
    if v.shape != (size,):
        raise InvalidInputError(
            f"{_prefix(where)}`{name}` must be {size} numbers, got shape {v.shape}"
        )
    if not np.all(np.isfinite(v)):
        raise InvalidInputError(f"{_prefix(where)}`{name}` must be finite, got {v.tolist()}")
    return v


def array_2d(name: str, value: object, *, shape: tuple[int, int] | None = None) -> np.ndarray:
    """A 2-D array (of *shape*, if given)."""
    import numpy as np

    a = np.asarray(value)
    if a.ndim != 2:
        raise InvalidInputError(f"{name} must be a 2-D array, got shape {a.shape}")
    if shape is not None and a.shape != tuple(shape):
        raise InvalidInputError(f"{name} has shape {a.shape}, expected {tuple(shape)}")
    return a


def finite_rows(points: np.ndarray, *, where: str, what: str) -> np.ndarray:
    """Refuse (N, k) *points* with NaN or infinite rows, naming how many and the first."""
    import numpy as np

    bad = ~np.isfinite(points).all(axis=1)
    if bad.any():
        raise InvalidInputError(
            f"{where}: {int(bad.sum())} {what} have NaN or infinite coordinates "
            f"(first at index {int(np.flatnonzero(bad)[0])})"
        )
    return points


#: How far a rotation may be from orthonormal: decimals rounded in a file (cos 45° = 0.7071068).
ORTHONORMAL_TOLERANCE = 1e-6
#: The same for poses from a pose estimator, which often computes in float32.
DETECTED_POSE_TOLERANCE = 1e-4


def rigid_transforms(
    values: object,
    *,
    name: str,
    where: str | None = None,
    labels: Sequence[str] | None = None,
    tolerance: float = ORTHONORMAL_TOLERANCE,
) -> np.ndarray:
    """N 4 x 4 rigid transforms, checked all at once: (N, 4, 4) float64.

    *values* holds N candidates (nested lists or arrays).  Each must be finite, its
    rotation (the upper left 3 x 3) orthonormal within *tolerance* with determinant +1,
    its last row 0 0 0 1.  The first that is not gives one line naming *where*, its label
    (``labels[i]``, e.g. ``"grasp 3: "``) and `name`, and what is wrong with it.
    """
    import numpy as np

    items = list(values) if isinstance(values, list | tuple) else list(np.asarray(values))
    labels = labels if labels is not None else [""] * len(items)

    def fail(i: int, problem: str) -> InvalidInputError:
        return InvalidInputError(f"{_prefix(where)}{labels[i]}`{name}` {problem}")

    if not items:
        return np.zeros((0, 4, 4))
    try:
        m = np.array(items, dtype=np.float64)
    except (TypeError, ValueError):
        m = None
    if m is None or m.shape != (len(items), 4, 4):
        i, shape = _first_not_4x4(items)
        raise fail(i, f"must be a 4 x 4 matrix (a list of 4 rows of 4 numbers), got {shape}")
    finite = np.isfinite(m).all(axis=(1, 2))
    r = np.where(finite[:, None, None], m[:, :3, :3], 0.0)
    error = np.abs(np.swapaxes(r, 1, 2) @ r - np.eye(3)).max(axis=(1, 2))
    bottom = np.abs(m[:, 3] - (0.0, 0.0, 0.0, 1.0)).max(axis=1)
    mirror = np.linalg.det(r) <= 0
    bad = ~finite | (bottom > 1e-9) | (error > tolerance) | mirror
    if not bad.any():
        return m
    i = int(np.flatnonzero(bad)[0])
    if not finite[i]:
        raise fail(i, "is not a rigid transform: it has NaN or infinite entries")
    if bottom[i] > 1e-9:
        raise fail(i, f"must end with the row [0, 0, 0, 1], got {m[i, 3].tolist()}")
    if error[i] > tolerance:
        raise fail(
            i,
            "is not a rigid transform: its rotation (the upper left 3 x 3) is off "
            f"orthonormal by {error[i]:.2g} (at most {tolerance:g})",
        )
    raise fail(i, "is not a rigid transform: its rotation is a reflection (determinant -1)")


def _first_not_4x4(items: list) -> tuple[int, str]:
    """The index of the first item that is not a 4 x 4 array of numbers, and what it is."""
    import numpy as np

    for i, item in enumerate(items):
        try:
            shape = np.asarray(item, dtype=np.float64).shape
        except (TypeError, ValueError):
            return i, f"{item!r}"[:80]
        if shape != (4, 4):
            return i, f"shape {shape}"
    return 0, "a ragged list"


def rigid_transform(name: str, value: object, *, where: str | None = None) -> np.ndarray:
    """A (4, 4) float64 rigid transform from a row-major list of 4 rows of 4 numbers.

    Checked as :func:`rigid_transforms` checks one (within 1e-6, so that rounded decimals
    pass); a rotation that is not exactly orthonormal is replaced by the nearest one.
    """
    import numpy as np
    from scipy.spatial.transform import Rotation

    rows = value if isinstance(value, list | tuple) else None
    if rows is None or len(rows) != 4 or not all(isinstance(r, list | tuple) for r in rows):
        raise InvalidInputError(
            f"{_prefix(where)}`{name}` must be a 4 x 4 matrix: a list of 4 rows of 4 numbers, "
            f"got {value!r}"
        )
    rows = [vector(f"{name} row {i + 1}", r, 4, where=where) for i, r in enumerate(rows)]
    m = rigid_transforms([rows], name=name, where=where)[0]
    if float(np.abs(m[:3, 3]).max()) > MAX_LENGTH_MM:
        raise InvalidInputError(
            f"{_prefix(where)}`{name}`'s translation {m[:3, 3].tolist()} is more than "
            f"{MAX_LENGTH_MM:,.0f} mm (10 m) from the origin"
        )
    r = m[:3, :3]
    if float(np.abs(r.T @ r - np.eye(3)).max()) > 1e-12:
        m[:3, :3] = Rotation.from_matrix(r).as_matrix()
    return m


def readable_file(path: str | os.PathLike[str]) -> Path:
    """*path* as a Path if it is a non-empty, readable regular file, else a SourceError."""
    p = Path(path)
    if not p.exists():
        raise SourceError(f"{p}: no such file")
    if not p.is_file():
        raise SourceError(f"{p}: not a regular file")
    if not os.access(p, os.R_OK):
        raise SourceError(f"{p}: not readable (permission denied)")
    if p.stat().st_size == 0:
        raise SourceError(f"{p}: the file is empty")
    return p
