"""The exceptions o3dgrasp raises.

Each also inherits the built-in it resembles, so callers may catch either
(``except ValueError`` keeps working for bad input).  The CLI turns every
:class:`O3dGraspError` into one line on stderr and exit code 2.
"""

from __future__ import annotations

__all__ = ["InvalidInputError", "O3dGraspError", "SourceError"]


class O3dGraspError(Exception):
    """Base class of every error o3dgrasp raises on purpose."""


class InvalidInputError(O3dGraspError, ValueError):
    """A setting, gripper file or geometry is invalid (the message says which and why)."""


class SourceError(O3dGraspError, OSError):
    """A file cannot be read: missing, unreadable, empty or corrupt."""
