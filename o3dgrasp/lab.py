"""Lab tooling: measurement grids, pressure files, heatmap sampling and Table-1 statistics.

The rig workflow of paper 5.1-5.2: :func:`grid_points` places measurement points on a
regular grid over one view of the part; the rig sets the gripper down on each and records
the vacuum pressure a few times; :func:`read_measurements` reads that file back;
:func:`evaluate` samples a heatmap at the measured points and correlates it with the
mean pressure (paper Table 1).

Frames and units:

* points in files (grid CSV, measurement CSV) are in the **part file's own frame and
  units** (``x, y, z``), the frame the grasps JSON uses;
* inside, everything is in mm: object-frame points ``points_mm`` and view pixel-frame
  coordinates ``pixel_xy_mm``, where pixel ``(row, col)`` has its centre at
  ``((col + 0.5) * px, (row + 0.5) * px)`` (see :mod:`o3dgrasp.projection`).  Object
  points map into a view with :meth:`~o3dgrasp.projection.View.object_to_pixel_xy`.
"""

from __future__ import annotations

import csv
import logging
import math
import os
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import InvalidInputError, SourceError

__all__ = [
    "HEATMAPS",
    "TABLE_SCALE",
    "Correlation",
    "Evaluation",
    "GridPoints",
    "Measurements",
    "average_row",
    "bilinear",
    "correlate",
    "evaluate",
    "find_view",
    "format_table",
    "grid_csv",
    "grid_points",
    "locate",
    "part_extent_mm",
    "read_measurements",
]

logger = logging.getLogger(__name__)

#: Table 1 of the paper gives "maximum overlapping" on a 0-255 image scale times the
#: weights: 255 x (w_og * H_og + w_ow * H_ow), so 255 x 1.8 = 459 is a full fit.
TABLE_SCALE = 255.0

# Pressure repeats: "p", "p1", "p_2", "pressure", "pressure 3", optionally with a unit in
# brackets ("p1 [mbar]", "pressure_2 (mbar)").
_PRESSURE_RE = re.compile(r"^(p|pressure)[ _-]?\d*$")
_UNIT_RE = re.compile(r"\s*[\[(][^\])]*[\])]\s*$")
# A z given in a measurement file further than this from the projected surface (and more
# than two pixels) gets a warning: the file may be in another frame or units.
_Z_WARN_MM = 1.0


# --------------------------------------------------------------------------------------------
# Measurement grid
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class GridPoints:
    """Measurement points on one view, in the order the rig should visit them.

    Attributes
    ----------
    view : str
        The view the grid lies on (``+z`` ...).
    spacing_mm : float
        Distance between neighbouring points, mm.
    index : (n, 2) int64
        Grid steps ``(i, j)`` along the view's image x and y axes.
    pixel_xy_mm : (n, 2) float64
        The points in the view's pixel frame, mm.
    points_mm : (n, 3) float64
        The surface points in the object frame (the part file's axes), mm.
    approach : (n, 3) float64
        Unit approach direction (minus the surface normal, into the part), object frame.
    skipped : int
        Grid points on material that were left out by ``exclude`` (e.g. collisions).
    """

    view: str
    spacing_mm: float
    index: np.ndarray
    pixel_xy_mm: np.ndarray
    points_mm: np.ndarray
    approach: np.ndarray
    skipped: int = 0

    def __len__(self) -> int:
        return len(self.index)


def _axis_points(lo_mm: float, hi_mm: float, spacing_mm: float) -> np.ndarray:
    """Grid coordinates centred on ``[lo, hi]``, at least half a spacing from either end."""
    length = hi_mm - lo_mm
    # A spacing that divides the extent exactly leaves half a spacing at each end, not a
    # point on the very edge (1e-5 absorbs the float32 round-off of mesh files).
    count = max(1, math.floor(length / spacing_mm + 1e-5))
    first = lo_mm + 0.5 * (length - (count - 1) * spacing_mm)
    return first + np.arange(count) * spacing_mm


def part_extent_mm(view, vertices_mm: np.ndarray) -> tuple[tuple[float, float], ...]:
    """The part's extent in *view*'s pixel frame: ``((x_min, x_max), (y_min, y_max))``, mm."""
    xy = view.object_to_pixel_xy(vertices_mm)
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    return (float(lo[0]), float(hi[0])), (float(lo[1]), float(hi[1]))


def grid_points(
    view,
    *,
    spacing_mm: float,
    extent_mm: tuple[tuple[float, float], tuple[float, float]] | None = None,
    exclude: np.ndarray | None = None,
) -> GridPoints:
    """Points of a regular grid over *view* where the gripper's anchor is on material.

    The grid is axis-aligned in the view's pixel frame, ``spacing_mm`` apart in both
    directions and centred on the part's extent, with as many points per direction as
    fit at least half a spacing inside it.  A point is on material when the pixel
    containing it is on the part (``view.mask``).  The points are ordered row by row,
    alternating direction (a short path for a linear-axis rig).

    Parameters
    ----------
    view : o3dgrasp.projection.View
    spacing_mm : float
        Grid spacing, mm, > 0.
    extent_mm : ((x_min, x_max), (y_min, y_max)), optional
        The part's extent in the view's pixel frame (:func:`part_extent_mm`); default the
        pixel grid's, which may be up to a pixel larger.
    exclude : (H, W) bool, optional
        Pixels to leave out although on material (e.g. where the pad would collide).

    Returns
    -------
    GridPoints
    """
    px = view.pixel_size_mm
    if (
        isinstance(spacing_mm, bool)
        or not isinstance(spacing_mm, int | float)
        or not math.isfinite(spacing_mm)
        or spacing_mm <= 0
    ):
        raise InvalidInputError(f"`spacing` must be > 0 mm, got {spacing_mm!r}")
    spacing_mm = float(spacing_mm)
    h, w = view.shape
    (x_lo, x_hi), (y_lo, y_hi) = extent_mm or ((0.0, w * px), (0.0, h * px))
    xs = _axis_points(x_lo, x_hi, spacing_mm)
    ys = _axis_points(y_lo, y_hi, spacing_mm)
    j, i = np.mgrid[0 : len(ys), 0 : len(xs)]
    # Serpentine order: even grid rows left to right, odd rows right to left.
    i = np.where(j % 2 == 1, len(xs) - 1 - i, i)
    i, j = i.ravel(), j.ravel()
    x, y = xs[i], ys[j]
    cols = np.floor(x / px).astype(np.int64)
    rows = np.floor(y / px).astype(np.int64)
    inside = (cols >= 0) & (cols < w) & (rows >= 0) & (rows < h)
    cols, rows = np.clip(cols, 0, w - 1), np.clip(rows, 0, h - 1)
    on = inside & view.mask[rows, cols]
    keep = on.copy()
    if exclude is not None:
        exclude = np.asarray(exclude, dtype=bool)
        if exclude.shape != view.shape:
            raise InvalidInputError(
                f"`exclude` has shape {exclude.shape}, expected the view's {view.shape}"
            )
        keep &= ~exclude[rows, cols]
    rows, cols, x, y = rows[keep], cols[keep], x[keep], y[keep]
    local = np.stack([x, y, view.height_mm[rows, cols].astype(np.float64)], axis=1)
    r, t = view.object_from_pixel[:3, :3], view.object_from_pixel[:3, 3]
    approach = -view.normals[rows, cols].astype(np.float64)
    approach /= np.linalg.norm(approach, axis=1, keepdims=True)
    return GridPoints(
        view=view.name,
        spacing_mm=spacing_mm,
        index=np.stack([i[keep], j[keep]], axis=1),
        pixel_xy_mm=np.stack([x, y], axis=1),
        points_mm=local @ r.T + t,
        approach=approach,
        skipped=int(np.count_nonzero(on & ~keep)),
    )


def _number_text(values: np.ndarray, decimals: int) -> list[str]:
    # Rounded, so the float32 noise of mesh files never shows; + 0.0 turns -0 into 0.
    return [f"{v:.12g}" for v in (np.round(np.asarray(values, dtype=np.float64), decimals) + 0.0)]


def grid_csv(grid: GridPoints, *, mm_per_unit: float = 1.0) -> str:
    """The grid as CSV text for the rig: ``id,x,y,z,approach_x,approach_y,approach_z``.

    Positions are in the part file's units (``mm_per_unit`` mm each), rounded to 0.1 µm;
    the approach is a unit vector rounded to 1e-6; both in the part file's frame.
    """
    decimals = 4 + max(0, round(math.log10(mm_per_unit)))
    columns = [_number_text(grid.points_mm[:, k] / mm_per_unit, decimals) for k in range(3)]
    columns += [_number_text(grid.approach[:, k], 6) for k in range(3)]
    lines = ["id,x,y,z,approach_x,approach_y,approach_z"]
    for n, row in enumerate(zip(*columns, strict=True), start=1):
        lines.append(",".join([str(n), *row]))
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------------------------
# Measurement files
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Measurements:
    """Pressure measurements read from a CSV file.

    Attributes
    ----------
    path : str
    lines : (n,) int64
        Line number (1-based) of each point in the file, for error messages.
    xyz : (n, 3) float64
        Points as written, in the part file's units; z is NaN when the file has none.
    has_z : bool
    mm_per_unit : float
    pressure : (n, k) float64
        The k repeats per point (mbar, as recorded); NaN for an empty cell.
    pressure_columns : tuple of str
        Header names of the repeat columns.
    """

    path: str
    lines: np.ndarray
    xyz: np.ndarray
    has_z: bool
    mm_per_unit: float
    pressure: np.ndarray
    pressure_columns: tuple[str, ...]

    def __len__(self) -> int:
        return len(self.lines)

    @property
    def xyz_mm(self) -> np.ndarray:
        return self.xyz * self.mm_per_unit

    @property
    def pressure_mean(self) -> np.ndarray:
        """Mean over the repeats of each point, (n,)."""
        return np.nanmean(self.pressure, axis=1)

    @property
    def pressure_spread(self) -> np.ndarray:
        """Sample standard deviation of each point's repeats, (n,); NaN with one repeat."""
        count = np.count_nonzero(~np.isnan(self.pressure), axis=1)
        mean = self.pressure_mean
        sq = np.nansum((self.pressure - mean[:, None]) ** 2, axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(count > 1, np.sqrt(sq / (count - 1)), np.nan)


def _column_key(name: str) -> str:
    return _UNIT_RE.sub("", name.strip().lower()).strip()


def _sniff_delimiter(header: str) -> str:
    for delimiter in (",", ";", "\t"):
        if delimiter in header:
            return delimiter
    return ","


def _parse_number(text: str, *, decimal_comma: bool) -> float:
    cleaned = text.strip()
    if decimal_comma:
        cleaned = cleaned.replace(",", ".")
    value = float(cleaned)  # ValueError for anything that is not a number
    if not math.isfinite(value):
        raise ValueError(text)
    return value


def read_measurements(path: str | os.PathLike[str], *, mm_per_unit: float = 1.0) -> Measurements:
    """Read a measurement CSV: ``x, y`` (optionally ``z``) and one or more pressure columns.

    The first line that is neither blank nor a ``#`` comment is the header.  Column names
    are matched case-insensitively, ignoring a trailing unit in brackets (``p1 [mbar]``).
    Pressure repeats are the columns named ``p``, ``p1``, ``p_2``, ``pressure``,
    ``pressure_3`` ...; other columns (``id``, ``approach_x`` ...) are ignored.  The
    delimiter is taken from the header (comma, semicolon or tab); with semicolons or tabs a
    decimal comma is accepted.  An empty pressure cell is a missing repeat; every point
    needs at least one.

    Parameters
    ----------
    path : path-like
    mm_per_unit : float
        Millimetres per unit of the file's coordinates (the part file's units).

    Raises
    ------
    SourceError
        Missing, unreadable or not UTF-8 text.
    InvalidInputError
        Empty file, missing columns, a non-numeric cell, a row of the wrong length: the
        message names the file, the line and the column.
    """
    p = Path(path)
    if not p.is_file():
        raise SourceError(f"{p}: no such measurement file")
    try:
        text = p.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise SourceError(f"{p}: not a UTF-8 text file") from None
    except OSError as exc:
        raise SourceError(f"{p}: cannot read ({exc.strerror})") from None

    rows: list[tuple[int, list[str]]] = []
    header: list[str] | None = None
    header_line = 0
    delimiter = ","
    for number, line in enumerate(text.splitlines(), start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        if header is None:
            delimiter = _sniff_delimiter(line)
        fields = next(csv.reader([line], delimiter=delimiter))
        if header is None:
            header, header_line = fields, number
        else:
            rows.append((number, fields))
    if header is None:
        raise InvalidInputError(f"{p}: the file is empty (expected a header line and points)")

    keys = [_column_key(h) for h in header]
    seen: dict[str, int] = {}
    for col, key in enumerate(keys, start=1):
        if key in seen:
            raise InvalidInputError(
                f"{p}:{header_line}: column {col} {header[col - 1].strip()!r} repeats column "
                f"{seen[key]}"
            )
        seen[key] = col
    for needed in ("x", "y"):
        if needed not in seen:
            raise InvalidInputError(
                f"{p}:{header_line}: no column {needed!r} (the header has: "
                f"{', '.join(h.strip() for h in header)})"
            )
    pressure_cols = [c for c, key in enumerate(keys) if _PRESSURE_RE.match(key)]
    if not pressure_cols:
        raise InvalidInputError(
            f"{p}:{header_line}: no pressure column (expected p1, p2, ... or pressure, "
            f"pressure_1, ...; the header has: {', '.join(h.strip() for h in header)})"
        )
    if not rows:
        raise InvalidInputError(f"{p}: no measurement rows after the header on line {header_line}")

    decimal_comma = delimiter != ","
    coord_cols = [seen["x"] - 1, seen["y"] - 1] + ([seen["z"] - 1] if "z" in seen else [])
    xyz = np.full((len(rows), 3), np.nan)
    pressure = np.full((len(rows), len(pressure_cols)), np.nan)
    lines = np.empty(len(rows), dtype=np.int64)
    for k, (number, fields) in enumerate(rows):
        if len(fields) != len(header):
            raise InvalidInputError(
                f"{p}:{number}: expected {len(header)} columns like the header, got {len(fields)}"
            )
        lines[k] = number
        for target, col in enumerate(coord_cols):
            xyz[k, target] = _cell(p, number, col, header, fields, decimal_comma, empty_ok=False)
        for target, col in enumerate(pressure_cols):
            pressure[k, target] = _cell(
                p, number, col, header, fields, decimal_comma, empty_ok=True
            )
        if np.isnan(pressure[k]).all():
            names = ", ".join(header[c].strip() for c in pressure_cols)
            raise InvalidInputError(f"{p}:{number}: no pressure value (columns {names} are empty)")
    return Measurements(
        path=str(p),
        lines=lines,
        xyz=xyz,
        has_z="z" in seen,
        mm_per_unit=float(mm_per_unit),
        pressure=pressure,
        pressure_columns=tuple(header[c].strip() for c in pressure_cols),
    )


def _cell(path, number, col, header, fields, decimal_comma, *, empty_ok: bool) -> float:
    raw = fields[col]
    where = f"{path}:{number}: column {col + 1} ({header[col].strip()!r})"
    if not raw.strip():
        if empty_ok:
            return math.nan
        raise InvalidInputError(f"{where} is empty")
    try:
        return _parse_number(raw, decimal_comma=decimal_comma)
    except ValueError:
        raise InvalidInputError(f"{where}: {raw.strip()!r} is not a finite number") from None


# --------------------------------------------------------------------------------------------
# Sampling
# --------------------------------------------------------------------------------------------


def bilinear(image: np.ndarray, pixel_xy_mm: np.ndarray, *, pixel_size_mm: float) -> np.ndarray:
    """Bilinear interpolation of an image at pixel-frame points.

    Pixel ``(r, c)`` holds the value at its centre ``((c + 0.5) * px, (r + 0.5) * px)``;
    between centres the four nearest values are blended.  Beyond the outermost centres the
    edge value is held; NaN neighbours are left out and the other weights renormalised.

    Parameters
    ----------
    image : (H, W) float
    pixel_xy_mm : (n, 2) float
        Points ``(x, y)`` in the pixel frame, mm.
    pixel_size_mm : float

    Returns
    -------
    (n,) float64
        NaN where all four neighbours are NaN.
    """
    image = np.asarray(image, dtype=np.float64)
    xy = np.asarray(pixel_xy_mm, dtype=np.float64).reshape(-1, 2)
    h, w = image.shape
    u = xy[:, 0] / pixel_size_mm - 0.5  # fractional column of the pixel centres
    v = xy[:, 1] / pixel_size_mm - 0.5
    c0, r0 = np.floor(u), np.floor(v)
    fu, fv = u - c0, v - r0
    c0, r0 = c0.astype(np.int64), r0.astype(np.int64)
    total = np.zeros(len(xy))
    weight = np.zeros(len(xy))
    for dr, dc, wgt in (
        (0, 0, (1 - fv) * (1 - fu)),
        (0, 1, (1 - fv) * fu),
        (1, 0, fv * (1 - fu)),
        (1, 1, fv * fu),
    ):
        value = image[np.clip(r0 + dr, 0, h - 1), np.clip(c0 + dc, 0, w - 1)]
        ok = ~np.isnan(value)
        total += np.where(ok, wgt * np.where(ok, value, 0.0), 0.0)
        weight += np.where(ok, wgt, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(weight > 0, total / weight, np.nan)


def locate(view, measurements: Measurements) -> np.ndarray:
    """Pixel-frame ``(x, y)`` mm of the measured points in *view*, checked to be on the part.

    Without a z column the points are taken as ``(x, y, 0)``, which is only the same point
    when the view looks along the part's z axis (the default top view); other views need z.

    Raises
    ------
    InvalidInputError
        A point outside the view or off the part (file, line and columns named), or no z
        column where the view needs one.
    """
    xyz = measurements.xyz_mm.copy()
    where = measurements.path
    if not measurements.has_z:
        image_z = view.object_from_pixel[2, :2]  # object z of the image axes
        if np.abs(image_z).max() > 1e-6:
            raise InvalidInputError(
                f"{where}: view {view.name} does not look along the part's z axis, so the "
                "points need a z column"
            )
        xyz[:, 2] = 0.0
    pixel_xy = view.object_to_pixel_xy(xyz)
    px = view.pixel_size_mm
    h, w = view.shape
    inside = (
        (pixel_xy[:, 0] >= 0)
        & (pixel_xy[:, 0] < w * px)
        & (pixel_xy[:, 1] >= 0)
        & (pixel_xy[:, 1] < h * px)
    )
    _fail_first(
        ~inside,
        measurements,
        f"lies outside view {view.name} (the part's extent, {w * px:g} x {h * px:g} mm)",
    )
    cols = np.minimum((pixel_xy[:, 0] // px).astype(np.int64), w - 1)
    rows = np.minimum((pixel_xy[:, 1] // px).astype(np.int64), h - 1)
    _fail_first(
        ~view.mask[rows, cols],
        measurements,
        f"is off the part: no material under it in view {view.name}",
    )
    if measurements.has_z:
        local_z = (xyz - view.object_from_pixel[:3, 3]) @ view.object_from_pixel[:3, 2]
        dz = np.abs(local_z - view.height_mm[rows, cols])
        far = dz > max(_Z_WARN_MM, 2 * px)
        if far.any():
            k = int(np.flatnonzero(far)[0])
            logger.warning(
                "%s:%d: z is %.3g mm from the part's surface in view %s (%d point(s) like "
                "that); is the file in the part's frame and units?",
                where,
                measurements.lines[k],
                dz[k],
                view.name,
                int(far.sum()),
            )
    return pixel_xy


def _fail_first(bad: np.ndarray, measurements: Measurements, what: str) -> None:
    if not bad.any():
        return
    k = int(np.flatnonzero(bad)[0])
    x, y, z = measurements.xyz[k]
    point = f"x={x:g}, y={y:g}" + (f", z={z:g}" if measurements.has_z else "")
    more = int(bad.sum()) - 1
    raise InvalidInputError(
        f"{measurements.path}:{measurements.lines[k]}: columns x, y: the point ({point}) {what}"
        + (f" ({more} more point{'s' if more > 1 else ''} too)" if more else "")
    )


# --------------------------------------------------------------------------------------------
# Statistics and evaluation
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Correlation:
    """Pearson and Spearman correlation of two samples.

    ``pearson_r``/``spearman_rho`` are NaN when either sample is constant.
    """

    n: int
    pearson_r: float
    p_value: float
    spearman_rho: float
    spearman_p: float


def correlate(x: np.ndarray, y: np.ndarray) -> Correlation:
    """Pearson r (with its two-sided p-value) and Spearman rho of *x* and *y*.

    Raises
    ------
    InvalidInputError
        Fewer than three pairs, or different lengths.
    """
    from scipy import stats

    x = np.asarray(x, dtype=np.float64).ravel()
    y = np.asarray(y, dtype=np.float64).ravel()
    if len(x) != len(y):
        raise InvalidInputError(f"correlate needs samples of equal length, got {len(x)}, {len(y)}")
    if len(x) < 3:
        raise InvalidInputError(f"a correlation needs at least 3 points, got {len(x)}")
    if np.ptp(x) == 0 or np.ptp(y) == 0:
        return Correlation(len(x), math.nan, math.nan, math.nan, math.nan)
    pearson = stats.pearsonr(x, y)
    spearman = stats.spearmanr(x, y)
    return Correlation(
        n=len(x),
        pearson_r=float(pearson.statistic),
        p_value=float(pearson.pvalue),
        spearman_rho=float(spearman.statistic),
        spearman_p=float(spearman.pvalue),
    )


@dataclass(frozen=True, slots=True)
class HeatmapChoice:
    """A heatmap that :func:`evaluate` can sample: how to get it and how to label it."""

    label: str
    get: Callable[[object, float], np.ndarray]


#: The heatmaps ``evaluate --heatmap`` can sample (all of one gripper, on one view).
HEATMAPS: dict[str, HeatmapChoice] = {
    "overlap": HeatmapChoice("pad area on the part H_o (mm²)", lambda m, px: m.overlap * px * px),
    "overlap_gripper": HeatmapChoice(
        "share of the pad on the part H_og", lambda m, px: m.overlap_gripper
    ),
    "overlap_workpiece": HeatmapChoice(
        "share of the part under the pad H_ow", lambda m, px: m.overlap_workpiece
    ),
    "cog": HeatmapChoice("centre-of-gravity score H_cog (mm)", lambda m, px: m.cog),
    "smoothness": HeatmapChoice("smoothness H_s", lambda m, px: m.smoothness),
    "roughness": HeatmapChoice("roughness (mm)", lambda m, px: m.roughness_mm),
    "combined": HeatmapChoice("combined score H_c", lambda m, px: m.combined),
}


@dataclass(frozen=True, slots=True)
class Evaluation:
    """One row of Table 1: a heatmap against measured pressure on one part and gripper.

    Attributes
    ----------
    part, gripper : str
        Names for the table (the part file's stem, the gripper's name).
    view, heatmap : str
    measurements : Measurements
    values : (n,) float64
        The heatmap sampled (bilinear) at each measured point.
    pressure : (n,) float64
        Mean pressure over the repeats.
    spread : (n,) float64
        Standard deviation of each point's repeats (NaN with one repeat).
    correlation : Correlation
        Of ``values`` and ``pressure``.
    max_pressure : float
        Largest mean pressure.
    max_overlap : float
        ``255 x`` the gripper's selection score (paper 4.1: the largest
        ``w_og * H_og + w_ow * H_ow`` over its candidates): Table 1's "maximum
        overlapping", 459 = 255 x 1.8 for a full fit with the default weights.
    max_overlap_measured : float
        The same quantity at the measured points only (bilinear).
    line : (float, float)
        Least-squares line ``pressure = slope * value + intercept``.
    """

    part: str
    gripper: str
    view: str
    heatmap: str
    measurements: Measurements
    values: np.ndarray
    pressure: np.ndarray
    spread: np.ndarray
    correlation: Correlation
    max_pressure: float
    max_overlap: float
    max_overlap_measured: float
    line: tuple[float, float]

    @property
    def label(self) -> str:
        return HEATMAPS[self.heatmap].label

    def row(self) -> dict:
        """The table row: the JSON names of docs/lab.md."""
        c = self.correlation
        return {
            "part": self.part,
            "gripper": self.gripper,
            "n": c.n,
            "pearson_r": c.pearson_r,
            "p_value": c.p_value,
            "spearman_rho": c.spearman_rho,
            "max_pressure": self.max_pressure,
            "max_overlap": self.max_overlap,
            "max_overlap_measured": self.max_overlap_measured,
            "mean_spread": _nanmean(self.spread),
            "repeats": self.measurements.pressure.shape[1],
            "view": self.view,
            "heatmap": self.heatmap,
            "measurements": self.measurements.path,
        }


def _nanmean(values: np.ndarray) -> float:
    values = np.asarray(values, dtype=np.float64)
    values = values[~np.isnan(values)]
    return float(values.mean()) if values.size else math.nan


def find_view(result, name: str):
    """The kept :class:`~o3dgrasp.projection.View` called *name* of a grasp result."""
    names = [v.name for v in result.views]
    if name not in names:
        raise InvalidInputError(f"unknown view {name!r} (expected one of {', '.join(names)})")
    view = result.views[names.index(name)]
    if not view.kept:
        kept = ", ".join(v.name for v in result.views if v.kept)
        raise InvalidInputError(
            f"{result.part.path}: view {name} was discarded ({view.reason}); kept: {kept}"
        )
    return view


def _view_heatmaps(gripper_result, name: str):
    for m in gripper_result.heatmaps:
        if m.view == name:
            return m
    raise InvalidInputError(f"gripper {gripper_result.gripper.name} has no heatmaps in view {name}")


def evaluate(
    result,
    measurements: Measurements,
    *,
    view: str = "+z",
    heatmap: str = "overlap",
    gripper: str | None = None,
) -> Evaluation:
    """Sample a heatmap at the measured points and correlate it with the pressure (Table 1).

    Parameters
    ----------
    result : o3dgrasp.GraspResult
        From :func:`o3dgrasp.generate_grasps` on the measured part.
    measurements : Measurements
        From :func:`read_measurements`, in the part file's frame and units.
    view : str
        The view the points lie on (the one ``grid`` used).
    heatmap : str
        A key of :data:`HEATMAPS`.
    gripper : str, optional
        The gripper's name; default the first (best) of *result*.

    Returns
    -------
    Evaluation
    """
    if heatmap not in HEATMAPS:
        raise InvalidInputError(
            f"unknown heatmap {heatmap!r} (expected one of {', '.join(HEATMAPS)})"
        )
    gripper_result = result.grippers[0]
    if gripper is not None:
        matches = [g for g in result.grippers if g.gripper.name == gripper]
        if not matches:
            raise InvalidInputError(f"no gripper named {gripper!r} in this result")
        gripper_result = matches[0]
    the_view = find_view(result, view)
    maps = _view_heatmaps(gripper_result, view)
    px = the_view.pixel_size_mm
    pixel_xy = locate(the_view, measurements)
    values = bilinear(HEATMAPS[heatmap].get(maps, px), pixel_xy, pixel_size_mm=px)
    pressure = measurements.pressure_mean
    correlation = correlate(values, pressure)
    w = result.settings.weights
    fit_overlap = w.og * maps.overlap_gripper + w.ow * maps.overlap_workpiece
    at_points = bilinear(fit_overlap, pixel_xy, pixel_size_mm=px)
    if np.ptp(values) > 0:
        slope, intercept = np.polyfit(values, pressure, 1)
    else:
        slope, intercept = 0.0, float(pressure.mean())
    return Evaluation(
        part=Path(result.part.path).stem,
        gripper=gripper_result.gripper.name,
        view=view,
        heatmap=heatmap,
        measurements=measurements,
        values=values,
        pressure=pressure,
        spread=measurements.pressure_spread,
        correlation=correlation,
        max_pressure=float(pressure.max()),
        max_overlap=TABLE_SCALE * gripper_result.selection_score,
        max_overlap_measured=TABLE_SCALE * float(np.nanmax(at_points)),
        line=(float(slope), float(intercept)),
    )


# --------------------------------------------------------------------------------------------
# The table
# --------------------------------------------------------------------------------------------

_TABLE = (
    # key, markdown/console header, format
    ("part", "part", "{}"),
    ("gripper", "gripper", "{}"),
    ("n", "n", "{}"),
    ("pearson_r", "Pearson r", "{:.3f}"),
    ("p_value", "p-value", "{:.2g}"),
    ("spearman_rho", "Spearman ρ", "{:.3f}"),
    ("max_pressure", "max pressure", "{:.1f}"),
    ("max_overlap", "max overlap (x255)", "{:.2f}"),
    ("mean_spread", "repeat spread", "{:.1f}"),
)
_CSV_COLUMNS = (
    "part",
    "gripper",
    "n",
    "pearson_r",
    "p_value",
    "spearman_rho",
    "max_pressure",
    "max_overlap",
    "max_overlap_measured",
    "mean_spread",
    "repeats",
    "view",
    "heatmap",
    "measurements",
)


def average_row(rows: Sequence[dict]) -> dict:
    """Table 1's "Average" row: the plain mean of the correlations (NaN rows left out)."""
    return {
        "part": "average",
        "gripper": "",
        "n": int(sum(r["n"] for r in rows)),
        "pearson_r": _nanmean(np.array([r["pearson_r"] for r in rows])),
        "spearman_rho": _nanmean(np.array([r["spearman_rho"] for r in rows])),
        "mean_spread": _nanmean(np.array([r["mean_spread"] for r in rows])),
    }


def _fmt(row: dict, key: str, pattern: str) -> str:
    if key not in row:
        return ""  # the average row has no p-value or maxima
    value = row[key]
    if isinstance(value, float) and math.isnan(value):
        return "n/a"
    return pattern.format(value)


def _json_value(value):
    if isinstance(value, float):
        return round(value, 9) + 0.0 if math.isfinite(value) else None
    return value


def format_table(rows: Sequence[dict], fmt: str = "text") -> str:
    """Rows (``Evaluation.row()``) with the average row, as ``text``, ``md``, ``csv`` or ``json``."""
    import json

    average = average_row(rows)
    if fmt == "json":
        doc = {
            "rows": [{k: _json_value(v) for k, v in r.items()} for r in rows],
            "average": {k: _json_value(v) for k, v in average.items() if k not in ("part",)},
        }
        return json.dumps(doc, indent=1) + "\n"
    if fmt == "csv":
        import io

        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="\n")
        writer.writerow(_CSV_COLUMNS)
        for r in [*rows, average]:
            writer.writerow(
                [
                    ""
                    if r.get(k) is None or (isinstance(r.get(k), float) and math.isnan(r[k]))
                    else (f"{r[k]:.9g}" if isinstance(r[k], float) else r[k])
                    for k in _CSV_COLUMNS
                ]
            )
        return buffer.getvalue()
    cells = [[_fmt(r, k, f) for k, _, f in _TABLE] for r in [*rows, average]]
    headers = [h for _, h, _ in _TABLE]
    if fmt == "md":
        lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
        lines += ["| " + " | ".join(c) + " |" for c in cells]
        return "\n".join(lines) + "\n"
    if fmt != "text":
        raise InvalidInputError(f"unknown table format {fmt!r} (expected text, md, csv or json)")
    widths = [max(len(h), *(len(c[i]) for c in cells)) for i, h in enumerate(headers)]
    left = {0, 1}

    def line(values):
        return "  ".join(
            v.ljust(wd) if i in left else v.rjust(wd)
            for i, (v, wd) in enumerate(zip(values, widths, strict=True))
        ).rstrip()

    out = [line(headers)] + [line(c) for c in cells[:-1]]
    out.append(line(cells[-1]))
    return "\n".join(out) + "\n"
