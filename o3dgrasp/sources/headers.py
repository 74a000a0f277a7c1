"""Reading file headers without reading the files: how sources tell their files apart.

Open3D's readers never fail loudly: a truncated PCD reads as uninitialised memory and a
PLY's faces decide whether it is a mesh or a point cloud.  These helpers read only the
ASCII header of a PLY or PCD file, so a source can check a file before (and after)
handing it to Open3D.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

__all__ = ["PcdHeader", "pcd_header", "ply_elements"]

_MAX_HEADER_BYTES = 1 << 16


def _header_lines(path: str | os.PathLike[str], end: bytes) -> tuple[list[str], int] | None:
    """The header lines up to and including the line starting with *end*, and its length."""
    try:
        with open(path, "rb") as f:
            head = f.read(_MAX_HEADER_BYTES)
    except OSError:
        return None
    lines, offset = [], 0
    while offset < len(head):
        newline = head.find(b"\n", offset)
        if newline < 0:
            return None
        raw = head[offset:newline]
        offset = newline + 1
        try:
            line = raw.decode("ascii").strip()
        except UnicodeDecodeError:
            return None
        lines.append(line)
        if line.startswith(end.decode()):
            return lines, offset
    return None


def ply_elements(path: str | os.PathLike[str]) -> dict[str, int] | None:
    """Element counts of a PLY header (``{"vertex": 8, "face": 12}``), or None if none parses."""
    parsed = _header_lines(path, b"end_header")
    if parsed is None or not parsed[0] or parsed[0][0] != "ply":
        return None
    counts: dict[str, int] = {}
    for line in parsed[0][1:]:
        words = line.split()
        if len(words) == 3 and words[0] == "element":
            try:
                counts[words[1]] = int(words[2])
            except ValueError:
                return None
    return counts


@dataclass(frozen=True, slots=True)
class PcdHeader:
    """The fields of a PCD header that say how much data must follow it."""

    points: int
    data: str
    point_bytes: int
    header_bytes: int


def pcd_header(path: str | os.PathLike[str]) -> PcdHeader | None:
    """The PCD header of *path*, or None if it does not parse."""
    parsed = _header_lines(path, b"DATA")
    if parsed is None:
        return None
    lines, header_bytes = parsed
    fields: dict[str, list[str]] = {}
    for line in lines:
        if line and not line.startswith("#"):
            key, *values = line.split()
            fields[key.upper()] = values
    try:
        points = int(fields["POINTS"][0])
        data = fields["DATA"][0].lower()
        sizes = [int(s) for s in fields["SIZE"]]
        counts = [int(c) for c in fields.get("COUNT", ["1"] * len(sizes))]
    except (KeyError, IndexError, ValueError):
        return None
    return PcdHeader(points, data, sum(s * c for s, c in zip(sizes, counts)), header_bytes)
