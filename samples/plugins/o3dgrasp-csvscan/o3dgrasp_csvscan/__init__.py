"""An o3dgrasp geometry source for scans stored as CSV: one ``x,y,z`` point per line.

A header line (``x,y,z``) is allowed.  The points go through o3dgrasp's own point-cloud
pipeline (outlier removal, normals, height-field mesh), so this plugin only reads.
"""

from __future__ import annotations

from pathlib import Path
from typing import ClassVar

import numpy as np

from o3dgrasp.errors import InvalidInputError, SourceError
from o3dgrasp.sources import Geometry, LoadOptions
from o3dgrasp.sources.pointcloud import parse_direction, points_to_geometry

__all__ = ["CsvScanSource"]


class CsvScanSource:
    """Point-cloud scans as CSV files (x,y,z per line, optional header)."""

    description = "point-cloud scans as CSV: x,y,z per line (sample plugin)"
    suffixes = (".csv",)
    options: ClassVar[dict[str, str]] = {
        "sensor": "direction from the part towards the sensor (default +z)"
    }

    def accepts(self, path: Path) -> bool:
        # By content as well as by name: the first line must be a header or three numbers.
        if path.suffix.lower() != ".csv":
            return False
        try:
            with open(path, encoding="utf-8") as f:
                first = f.readline().strip().lower()
        except (OSError, UnicodeDecodeError):
            return False
        return first.replace(" ", "") == "x,y,z" or _numbers(first) == 3

    def load(self, path: Path, options: LoadOptions) -> Geometry:
        unknown = set(options.params) - set(self.options)
        if unknown:
            raise InvalidInputError(f"csvscan: unknown option {min(unknown)!r}")
        try:
            lines = path.read_text(encoding="utf-8").splitlines()
        except (OSError, UnicodeDecodeError) as exc:
            raise SourceError(f"{path}: cannot read ({exc})") from None
        start = 1 if lines and lines[0].replace(" ", "").lower() == "x,y,z" else 0
        if not any(line.strip() for line in lines[start:]):
            raise SourceError(f"{path}: the point cloud is empty (no points)")
        try:
            points = np.loadtxt(lines[start:], delimiter=",", ndmin=2, dtype=np.float64)
        except ValueError as exc:
            raise SourceError(f"{path}: not x,y,z numbers ({exc})") from None
        if points.shape[1] != 3:
            raise SourceError(f"{path}: expected 3 columns x,y,z, got {points.shape[1]}")
        sensor = parse_direction(options.params.get("sensor", "+z"), "sensor")
        return points_to_geometry(
            points,
            path=str(path),
            units=options.units,
            pixel_size_mm=options.pixel_size_mm,
            towards_sensor=sensor,
        )


def _numbers(line: str) -> int:
    try:
        return len([float(v) for v in line.split(",")])
    except ValueError:
        return 0
