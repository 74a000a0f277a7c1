"""The point-cloud source: one-sided scans (PLY, PCD, XYZ, PTS, NPY) -> a height-field mesh.

A scan is read in the file's own frame and units, checked (empty, NaN/inf, too sparse
for the pixel size), cleaned of statistical outliers (Open3D), given normals oriented
towards the sensor (Open3D), and triangulated as a height field over its own plane
(:mod:`o3dgrasp.sources.pointcloud.heightfield`), so the existing ray caster projects it like any
mesh.  The returned geometry is marked as seen from the sensor's side
(:attr:`o3dgrasp.part.Part.seen_from`): only the view facing the sensor is used.

Which side the sensor was on comes from the ``sensor`` option, else from the normals the
file carries, else the file's +z axis (a scanner looking down).  docs/plugins.md says
why this design was chosen over surface reconstruction.

Every format is parsed with NumPy, none by Open3D: the text formats (XYZ, PTS) because
Open3D's text readers skip bad lines silently and can return stale points (``.pts``
without its count line), see API-FACTS §3; PLY and PCD
(:mod:`o3dgrasp.sources.headers`) because a fuzz test crashed Open3D's PCD reader, and its
PLY reader on damaged meshes, with a segmentation fault (tools/fuzz.py, docs/formats.md),
and Open3D read a truncated PCD as uninitialised memory.
"""

from __future__ import annotations

import logging
import math
import os
import warnings
from pathlib import Path

import numpy as np

from ... import _checks
from ..._checks import readable_file
from ..._open3d import import_open3d
from ...errors import InvalidInputError, SourceError
from ...settings import UNITS_TO_MM, check_units
from .. import Geometry, LoadOptions
from ..headers import PcdError, PlyError, ply_elements, read_pcd, read_ply

__all__ = [
    "CLOUD_SUFFIXES",
    "PointCloudSource",
    "drop_nan_points",
    "points_to_geometry",
    "read_points",
]

logger = logging.getLogger(__name__)

CLOUD_SUFFIXES = (".ply", ".pcd", ".xyz", ".xyzn", ".xyzrgb", ".pts", ".npy")
_TEXT_COLUMNS = {".xyz": 3, ".xyzn": 6, ".xyzrgb": 6, ".pts": 3}

#: Fewer points than this cannot give outlier statistics or normals.
MIN_POINTS = 20
#: A point spacing coarser than this many pixels cannot resolve the part at that pixel size.
#: A scan wider than this many pixels is refused (points far out, or the wrong units).
MAX_SPAN_PIXELS = 100_000
MAX_SPACING_PIXELS = 2.0
# A point the outlier filter took is put back when two of its this many nearest kept
# points are within _RESTORE_NOISE typical neighbour height differences of it.
_RESTORE_NEIGHBOURS = 4
_RESTORE_CANDIDATES = 12
_RESTORE_NOISE = 3.0
_RESTORE_ROUNDS = 4
#: The scan's surface must face the sensor within this angle (else the sensor is wrong).
MAX_TILT_DEG = 75.0
#: A height field needs at least this many cells (3 x 3 pixels) to carry a footprint.
MIN_CELLS = 9
_NORMAL_CONE_DEG = 10.0
_OPTIONS = {
    "sensor": "direction from the part towards the sensor: +z (default), -y, ... or X,Y,Z",
    "outlier_neighbors": "neighbours of the statistical outlier filter (default 20)",
    "outlier_std": "std ratio of the statistical outlier filter (default 2.0)",
}


class PointCloudSource:
    """One-sided scans: PLY without faces, PCD, XYZ/XYZN/XYZRGB, PTS, NPY (N x 3)."""

    description = "one-sided point-cloud scans: PLY without faces, PCD, XYZ, PTS, NPY (N x 3)"
    suffixes = CLOUD_SUFFIXES
    options = _OPTIONS

    def accepts(self, path: Path) -> bool:
        suffix = path.suffix.lower()
        if suffix == ".ply":
            elements = ply_elements(path)
            return elements is not None and "vertex" in elements and not elements.get("face")
        return suffix in CLOUD_SUFFIXES

    def load(self, path: Path, options: LoadOptions) -> Geometry:
        sensor, neighbours, std_ratio = _parse_options(options.params)
        points, normals = drop_nan_points(*read_points(path), where=str(path))
        if path.suffix.lower() == ".ply" and len(points) < MIN_POINTS:
            raise InvalidInputError(
                f"{path}: {len(points)} points are too few for a surface (at least "
                f"{MIN_POINTS} needed; a PLY without faces is read as a point cloud)"
            )
        if sensor is None:
            sensor = _sensor_from_normals(normals)
        return points_to_geometry(
            points,
            path=str(path),
            units=options.units,
            pixel_size_mm=options.pixel_size_mm,
            towards_sensor=sensor,
            outlier_neighbors=neighbours,
            outlier_std=std_ratio,
        )


def drop_nan_points(
    points: np.ndarray, normals: np.ndarray | None = None, *, where: str
) -> tuple[np.ndarray, np.ndarray | None]:
    """The points (and their normals) without those with a NaN coordinate.

    Scanners write NaN where a ray found no surface; those points are dropped with one
    warning giving their count.  A cloud of NaN points only is an error.
    """
    nan = np.isnan(points).any(axis=1) if len(points) else np.zeros(0, bool)
    count = int(nan.sum())
    if not count:
        return points, normals
    if count == len(points):
        raise InvalidInputError(f"{where}: all {count:,} points have NaN coordinates")
    logger.warning("%s: %s points with NaN coordinates dropped", where, f"{count:,}")
    keep = ~nan
    return points[keep], None if normals is None else normals[keep]


def read_points(path: str | os.PathLike[str]) -> tuple[np.ndarray, np.ndarray | None]:
    """Read a point-cloud file.

    Returns
    -------
    points : (N, 3) float64
        In the file's own frame and units; NaN/inf kept (the caller reports them).
    normals : (N, 3) float64 or None
        The file's normals, if it has any.

    Raises
    ------
    SourceError
        Missing, unreadable, empty, truncated or corrupt file, or an unsupported suffix.
    """
    p = readable_file(path)
    suffix = p.suffix.lower()
    if suffix == ".npy":
        return _read_npy(p), None
    if suffix in _TEXT_COLUMNS:
        return _read_text(p, suffix)
    with np.errstate(all="ignore"):  # a damaged file's NaN bit patterns
        if suffix == ".ply":
            return _read_ply(p)
        if suffix == ".pcd":
            return _read_pcd(p)
    raise SourceError(
        f"{p}: unsupported point-cloud format {p.suffix!r} "
        f"(expected one of {', '.join(CLOUD_SUFFIXES)})"
    )


def _read_ply(p: Path) -> tuple[np.ndarray, np.ndarray | None]:
    try:
        header, data = read_ply(p)
    except PlyError as exc:
        raise SourceError(
            f"{p}: cannot read the point cloud (truncated or corrupt: {exc.reason})"
        ) from None
    vertex, face = header.element("vertex"), header.element("face")
    if face is not None and face.count:
        raise SourceError(
            f"{p}: this PLY is a mesh ({face.count} faces), not a point cloud; "
            "read it with the mesh source"
        )
    if vertex is None or vertex.count == 0:
        raise SourceError(f"{p}: the point cloud is empty (0 points)")
    missing = [axis for axis in "xyz" if vertex.property(axis) is None]
    if missing:
        raise SourceError(
            f"{p}: cannot read the point cloud: the vertices have no {', '.join(missing)} property"
        )
    values = data["vertex"]
    points = np.stack([values[a] for a in "xyz"], axis=1).astype(np.float64)
    normals = None
    if all(vertex.property(n) is not None for n in ("nx", "ny", "nz")):
        normals = np.stack([values[n] for n in ("nx", "ny", "nz")], axis=1).astype(np.float64)
    return points, normals


def _read_npy(p: Path) -> np.ndarray:
    try:
        array = np.load(p, allow_pickle=False)
    except Exception as exc:  # noqa: BLE001 - a damaged header fails in numpy's parser (tokenize ...)
        reason = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:120]
        raise SourceError(f"{p}: cannot read a NumPy array ({reason})") from None
    if not isinstance(array, np.ndarray) or array.ndim != 2 or array.shape[1] != 3:
        shape = getattr(array, "shape", None)
        raise SourceError(f"{p}: expected an N x 3 array of points, got shape {shape}")
    if not np.issubdtype(array.dtype, np.number) or np.issubdtype(array.dtype, np.complexfloating):
        raise SourceError(f"{p}: expected real numbers, got dtype {array.dtype}")
    return array.astype(np.float64)


def _read_pcd(p: Path) -> tuple[np.ndarray, np.ndarray | None]:
    try:
        header, fields = read_pcd(p)
    except PcdError as exc:
        if exc.reason.startswith("no PCD header"):
            raise SourceError(
                f"{p}: cannot read a point cloud from this file (no PCD header)"
            ) from None
        if exc.truncated:
            raise SourceError(f"{p}: truncated PCD file: {exc.reason}") from None
        raise SourceError(
            f"{p}: cannot read the point cloud (truncated or corrupt: {exc.reason})"
        ) from None
    if header.points == 0:
        raise SourceError(f"{p}: the point cloud is empty (0 points)")
    missing = [axis for axis in "xyz" if axis not in fields]
    if missing:
        raise SourceError(
            f"{p}: cannot read the point cloud: the PCD has no {', '.join(missing)} field"
        )
    points = np.concatenate([fields[a][:, :1] for a in "xyz"], axis=1)
    names = ("normal_x", "normal_y", "normal_z")
    normals = None
    if all(n in fields for n in names):
        normals = np.concatenate([fields[n][:, :1] for n in names], axis=1)
    return points, normals


def _read_text(p: Path, suffix: str) -> tuple[np.ndarray, np.ndarray | None]:
    """XYZ-like text: one point per line, whitespace or comma separated; PTS has a count line."""
    text = p.read_text(encoding="utf-8", errors="replace")
    lines = text.splitlines()
    first = 0
    expected = None
    if suffix == ".pts":
        first = next((i for i, line in enumerate(lines) if line.strip()), len(lines))
        words = lines[first].split() if first < len(lines) else []
        if len(words) != 1 or not words[0].isdigit():
            raise SourceError(
                f"{p}: line {first + 1}: a PTS file must start with its point count, "
                f"got {lines[first].strip()[:40]!r}"
                if first < len(lines)
                else f"{p}: the point cloud is empty (no points)"
            )
        expected = int(words[0])
        first += 1
    body = lines[first:]
    columns = _TEXT_COLUMNS[suffix]
    sample = next((line for line in body if line.strip() and not line.lstrip().startswith("#")), "")
    delimiter = "," if "," in sample else None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "input contained no data": checked below
            data = np.loadtxt(
                body,
                comments="#",
                delimiter=delimiter,
                ndmin=2,
                usecols=range(columns),
                dtype=np.float64,
            )
    except ValueError:
        raise SourceError(
            _bad_text_line(p, lines, first=first, columns=columns, delimiter=delimiter)
        ) from None
    if expected is not None and len(data) != expected:
        raise SourceError(
            f"{p}: the PTS count line says {expected} points, the file has {len(data)}"
        )
    if len(data) == 0:
        raise SourceError(f"{p}: the point cloud is empty (no points)")
    normals = data[:, 3:6] if suffix == ".xyzn" else None
    return data[:, :3], normals


def _bad_text_line(p: Path, lines: list[str], *, first: int, columns: int, delimiter) -> str:
    for number in range(first, len(lines)):
        line = lines[number].split("#", 1)[0]
        if not line.strip():
            continue
        words = line.split(delimiter) if delimiter else line.split()
        try:
            [float(w) for w in words[:columns]]
            if len(words) >= columns:
                continue
        except ValueError:
            pass
        return (
            f"{p}: line {number + 1}: expected {columns} numbers per point, "
            f"got {line.strip()[:40]!r}"
        )
    return f"{p}: cannot parse the points"


def _parse_options(params) -> tuple[np.ndarray | None, int, float]:
    unknown = sorted(set(params) - set(_OPTIONS))
    if unknown:
        raise InvalidInputError(
            f"unknown point-cloud option {unknown[0]!r} (known: {', '.join(_OPTIONS)})"
        )
    sensor = params.get("sensor")
    if sensor is not None:
        sensor = parse_direction(sensor, "sensor")
    try:
        neighbours = int(params.get("outlier_neighbors", 20))
        std_ratio = float(params.get("outlier_std", 2.0))
    except (TypeError, ValueError):
        raise InvalidInputError(
            "`outlier_neighbors` must be an integer and `outlier_std` a number"
        ) from None
    if neighbours < 1 or not (math.isfinite(std_ratio) and std_ratio > 0):
        raise InvalidInputError(
            f"`outlier_neighbors` must be >= 1 and `outlier_std` > 0, got {neighbours}, {std_ratio}"
        )
    return sensor, neighbours, std_ratio


def parse_direction(value, name: str = "direction") -> np.ndarray:
    """A unit 3-vector from ``"+z"``, ``"-x"``, ``"0,0.7,0.7"`` or a sequence of 3 numbers."""
    if isinstance(value, str):
        text = value.strip().lower()
        if len(text) == 2 and text[0] in "+-" and text[1] in "xyz":
            d = np.zeros(3)
            d["xyz".index(text[1])] = 1.0 if text[0] == "+" else -1.0
            return d
        value = text.split(",")
    try:
        d = np.asarray([float(x) for x in value], dtype=np.float64)
    except (TypeError, ValueError):
        d = np.zeros(0)
    norm = float(np.linalg.norm(d)) if d.shape == (3,) else 0.0
    if not (math.isfinite(norm) and norm > 0):
        raise InvalidInputError(
            f"`{name}` must be +x, -x, +y, -y, +z, -z or three numbers X,Y,Z; got {value!r}"
        )
    return d / norm


def _sensor_from_normals(normals: np.ndarray | None) -> np.ndarray:
    """The sensor's side from the file's normals (scanners orient them towards the sensor)."""
    if normals is not None and len(normals):
        n = normals[np.isfinite(normals).all(axis=1)]
        mean = n.sum(axis=0)
        # Normals of one sign point, on average, well away from zero.
        if len(n) and np.linalg.norm(mean) > 0.3 * len(n):
            return mean / np.linalg.norm(mean)
    return np.array([0.0, 0.0, 1.0])


def points_to_geometry(
    points: np.ndarray,
    *,
    path: str = "<memory>",
    units: str | None = "mm",
    pixel_size_mm: float = 1.0,
    towards_sensor=(0.0, 0.0, 1.0),
    outlier_neighbors: int = 20,
    outlier_std: float = 2.0,
) -> Geometry:
    """Turn a one-sided scan's points into the part's geometry (a height-field mesh).

    This is the whole point-cloud pipeline after reading; a plugin for another scan
    format reads its points and calls this.

    Parameters
    ----------
    points : (N, 3) float
        In the file's frame and *units*.
    path : str
        Named in error messages.
    units : {"mm", "m", "in"} or None
        None (the caller said nothing): mm.
    pixel_size_mm : float
        The surface is resolved on a grid of this size.
    towards_sensor : (3,) float
        Direction from the part towards the sensor (which side was scanned).
    outlier_neighbors, outlier_std : int, float
        Parameters of Open3D's statistical outlier removal.

    Returns
    -------
    Geometry
        Vertices in *units*, ``seen_from`` the scan's surface normal towards the sensor.

    Raises
    ------
    SourceError
        An empty cloud.
    InvalidInputError
        NaN/inf points, too few points, a spacing far coarser than the pixel size, or a
        surface that does not face the sensor.
    """
    from .heightfield import heightfield_mesh

    units = check_units(units or "mm")
    px = float(pixel_size_mm)
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
        raise SourceError(f"{path}: the point cloud is empty (no points)")
    _checks.finite_rows(pts, where=path, what="points")
    if len(pts) < MIN_POINTS:
        raise InvalidInputError(
            f"{path}: {len(pts)} points are too few for a surface at {px:g} mm pixels "
            f"(at least {MIN_POINTS} needed)"
        )
    towards = parse_direction(towards_sensor, "towards_sensor")
    scale = UNITS_TO_MM[units]
    pts_mm = pts * scale

    o3d = import_open3d()
    all_mm = pts_mm
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts_mm))
    cloud, kept = cloud.remove_statistical_outlier(
        nb_neighbors=int(outlier_neighbors), std_ratio=float(outlier_std)
    )
    kept = np.asarray(kept, dtype=np.int64)
    pts_mm = np.asarray(cloud.points)
    if len(pts_mm) < MIN_POINTS:
        raise InvalidInputError(
            f"{path}: only {len(pts_mm)} points remain after removing "
            f"{len(all_mm) - len(pts_mm)} outliers: "
            f"too few for a surface (at least {MIN_POINTS} needed)"
        )
    span = float(np.ptp(pts_mm, axis=0).max())
    if span > MAX_SPAN_PIXELS * px or span <= 0:
        raise InvalidInputError(
            f"{path}: the points span {span:.3g} mm, "
            + ("nothing" if span <= 0 else f"over {MAX_SPAN_PIXELS:,} pixels of {px:g} mm")
            + ": check --units (and the file)"
        )
    spacing = point_spacing_mm(pts_mm)
    if spacing > MAX_SPACING_PIXELS * px:
        suggest = math.ceil(spacing * 10.0) / 10.0
        raise InvalidInputError(
            f"{path}: {len(pts_mm)} points are too few for the {px:g} mm pixel size: their "
            f"spacing, about {spacing:.2g} mm, is far coarser than a pixel; use a pixel size "
            f"of {suggest:g} mm or more (--pixel-size {suggest:g}) or a denser scan"
        )
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=3.0 * spacing, max_nn=30))
    cloud.orient_normals_to_align_with_direction(towards)
    height_axis = _dominant_normal(np.asarray(cloud.normals))
    tilt = math.degrees(math.acos(min(1.0, abs(float(height_axis @ towards)))))
    if tilt > MAX_TILT_DEG:
        raise InvalidInputError(
            f"{path}: the scan's surface faces {tilt:.0f} deg away from the sensor direction "
            f"{_fmt(towards)}: give the direction from the part towards the sensor "
            "(--source-option sensor=X,Y,Z)"
        )
    if height_axis @ towards < 0:
        height_axis = -height_axis
    pts_mm = all_mm[_restore_surface_points(all_mm, kept, height_axis)]
    outliers = len(all_mm) - len(pts_mm)
    try:
        field = heightfield_mesh(pts_mm, height_axis, cell_mm=px, spacing_mm=spacing)
    except RuntimeError as exc:  # scipy's QhullError: points without an area (on a line)
        raise InvalidInputError(
            f"{path}: the scan's points span no surface ({type(exc).__name__})"
        ) from None
    if field.cells < MIN_CELLS:
        raise InvalidInputError(
            f"{path}: the scan covers only {field.cells} pixels of {px:g} mm: too few points "
            f"for this pixel size (use a smaller --pixel-size)"
        )
    summary = (
        f"{len(pts)} points, {outliers} outliers removed, spacing {spacing:.2g} mm, "
        f"noise {field.noise_mm:.2g} mm, {field.cells} cells of {px:g} mm "
        f"({field.filled_cells} gaps filled), seen from {_fmt(height_axis)}"
    )
    return Geometry(
        field.vertices_mm / scale, field.triangles, units, seen_from=height_axis, summary=summary
    )


def _restore_surface_points(
    points_mm: np.ndarray, kept: np.ndarray, height_axis: np.ndarray
) -> np.ndarray:
    """*kept* (indices) plus the removed points that lie on the scanned surface, sorted.

    The statistical filter flags a point whose neighbours are far on average, which is
    also a good point with few neighbours on its own level: at the corners of a rib's
    top and along the outline (it took 5 mm off each end of a 4 mm rib).  A flagged
    point comes back when at least two of its _RESTORE_NEIGHBOURS nearest kept points (of
    its _RESTORE_CANDIDATES nearest points) lie within _RESTORE_NOISE times the scan's
    typical neighbour height difference of it along the height axis: it continues a
    surface rather than floating off one.  Flagged points come in clumps (a rib's
    corner), so this runs for up to _RESTORE_ROUNDS rounds, each counting the points put
    back before it.
    """
    from scipy.spatial import cKDTree

    is_kept = np.zeros(len(points_mm), bool)
    is_kept[kept] = True
    removed = np.flatnonzero(~is_kept)
    if not len(removed) or len(kept) <= _RESTORE_CANDIDATES:
        return np.flatnonzero(is_kept)
    height = points_mm @ height_axis
    tree = cKDTree(points_mm)
    sample = kept[:: max(1, len(kept) // 4096)]
    _, nn = tree.query(points_mm[sample], k=2)
    tolerance = _RESTORE_NOISE * float(np.median(np.abs(height[sample] - height[nn[:, 1]])))
    _, near = tree.query(points_mm[removed], k=_RESTORE_CANDIDATES)  # nearest first
    level = np.abs(height[near] - height[removed][:, None]) <= tolerance
    for _ in range(_RESTORE_ROUNDS):
        around = is_kept[near]
        first = around & (np.cumsum(around, axis=1) <= _RESTORE_NEIGHBOURS)
        back = ~is_kept[removed] & ((first & level).sum(axis=1) >= 2)
        if not back.any():
            break
        is_kept[removed[back]] = True
    return np.flatnonzero(is_kept)


def point_spacing_mm(points_mm: np.ndarray, *, sample: int = 4096) -> float:
    """Typical distance between neighbouring points: ``sqrt(area per point)``.

    From the distance to the 8th nearest neighbour of up to *sample* points (a fixed
    subset, so the figure moves with the cloud): for evenly spread points, ``k``
    neighbours fill a disc of ``k`` times the area per point.
    """
    from scipy.spatial import cKDTree

    k = 8
    n = len(points_mm)
    step = max(1, n // sample)
    query = points_mm[::step]
    distances, _ = cKDTree(points_mm).query(query, k=min(k + 1, n), workers=-1)
    kth = distances[:, -1]
    return float(np.median(kth) * math.sqrt(math.pi / (distances.shape[1] - 1)))


def _dominant_normal(normals: np.ndarray) -> np.ndarray:
    """Axis of most normals: principal axis of their scatter, refined inside a 10 deg cone."""
    n = normals[np.isfinite(normals).all(axis=1)]
    axis = np.linalg.eigh(n.T @ n)[1][:, -1]
    inside = np.abs(n @ axis) >= math.cos(math.radians(_NORMAL_CONE_DEG))
    if inside.sum() >= 3:
        axis = np.linalg.eigh(n[inside].T @ n[inside])[1][:, -1]
    return axis / np.linalg.norm(axis)


def _fmt(v: np.ndarray) -> str:
    return "(" + ", ".join(f"{x:.2f}" for x in v) + ")"
