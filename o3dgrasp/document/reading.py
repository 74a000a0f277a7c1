"""What the readers of o3dgrasp's JSON documents share: the file, the JSON, units, poses.

Each document kind (:mod:`.grasps`, :mod:`.picks`, :mod:`.poses`) reads its file with
:func:`read_json` and checks its values with these helpers, so that the same mistake gets
the same one-line message whichever command reads it: the file, the entry and the value.
"""

from __future__ import annotations

import json
import os

from .. import _checks
from .._checks import DETECTED_POSE_TOLERANCE, ORTHONORMAL_TOLERANCE, rigid_transforms
from ..errors import InvalidInputError, SourceError
from ..settings import check_units

__all__ = [
    "DETECTED_POSE_TOLERANCE",
    "ORTHONORMAL_TOLERANCE",
    "document_units",
    "read_json",
    "rigid_transforms",  # (N, 4, 4) poses checked at once, the tolerance a parameter
]


def read_json(path: str | os.PathLike[str], what: str) -> object:
    """The JSON value in *path*, a *what* ("grasps JSON", "poses file", ...).

    Raises
    ------
    SourceError
        The file is missing, not a regular file, unreadable or empty.
    InvalidInputError
        It is not UTF-8 text or not valid JSON (the message gives the line and column).
    """
    p = _checks.readable_file(path)
    try:
        return json.loads(p.read_bytes().decode("utf-8"))
    except UnicodeDecodeError:
        raise InvalidInputError(f"{p}: not a {what} (not UTF-8 text)") from None
    except json.JSONDecodeError as exc:
        raise InvalidInputError(
            f"{p}: not a {what} (invalid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg})"
        ) from None
    except OSError as exc:
        raise SourceError(f"{p}: cannot read ({exc.strerror})") from None


def document_units(doc: dict, *, where: str, what: str = "the lengths") -> str:
    """The document's ``units`` (mm, m or in), required."""
    if "units" not in doc:
        raise InvalidInputError(f"{where}: `units` is missing (the unit of {what}: mm, m or in)")
    try:
        return check_units(doc["units"])
    except InvalidInputError as exc:
        raise InvalidInputError(f"{where}: `units`: {exc}") from None
