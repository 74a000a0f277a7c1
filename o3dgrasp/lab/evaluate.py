"""Correlation statistics and the Table-1 evaluation of a heatmap against measured pressure.

Takes a :class:`~o3dgrasp.results.GraspResult` of the measured part and the
:class:`~o3dgrasp.lab.measurements.Measurements` on one of its views; samples the chosen
heatmap (bilinear) at the measured points and correlates it with the mean pressure (paper
5.2, Table 1).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .. import _checks
from ..errors import InvalidInputError
from ..results import TERMS, heatmap_name
from .measurements import Measurements
from .sampling import bilinear, locate

if TYPE_CHECKING:
    from ..projection import View
    from ..results import GraspResult, GripperResult, ViewHeatmaps

__all__ = [
    "HEATMAPS",
    "TABLE_SCALE",
    "Correlation",
    "Evaluation",
    "HeatmapChoice",
    "correlate",
    "evaluate",
    "find_gripper",
    "find_view",
    "mean_ignoring_nan",
]

#: Table 1 of the paper gives "maximum overlapping" on a 0-255 image scale times the
#: weights: 255 x (w_og * H_og + w_ow * H_ow), so 255 x 1.8 = 459 is a full fit.
TABLE_SCALE = 255.0


def mean_ignoring_nan(values) -> float:
    """The mean of the values that are not NaN; NaN when there are none."""
    values = np.asarray(values, dtype=np.float64)
    values = values[~np.isnan(values)]
    return float(values.mean()) if values.size else math.nan


# --------------------------------------------------------------------------------------------
# Statistics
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


# --------------------------------------------------------------------------------------------
# The heatmaps that can be evaluated
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class HeatmapChoice:
    """A heatmap that :func:`evaluate` can sample: how to label it and how to get it.

    ``get(maps, pixel_size_mm)`` returns the (H, W) map of a
    :class:`~o3dgrasp.results.ViewHeatmaps`.
    """

    label: str
    get: Callable[[ViewHeatmaps, float], np.ndarray]


def _raw(term: str) -> Callable[[ViewHeatmaps, float], np.ndarray]:
    return lambda maps, px: maps.raw(term)


_TERM_LABELS = {
    "og": "share of the pad on the part",
    "ow": "share of the part under the pad",
    "cog": "centre-of-gravity score",
    "s": "smoothness",
}
_TERM_UNITS = {"cog": " (mm)"}

#: The heatmaps ``evaluate --heatmap`` can sample (all of one gripper, on one view), keyed
#: by the heatmaps' names (:func:`o3dgrasp.results.heatmap_name`); ``H_o`` is sampled in
#: mm² of pad on the part.
HEATMAPS: dict[str, HeatmapChoice] = {
    "H_o": HeatmapChoice("pad area on the part H_o (mm²)", lambda m, px: m.H_o * px * px),
    **{
        heatmap_name(t): HeatmapChoice(
            f"{_TERM_LABELS[t]} {heatmap_name(t)}{_TERM_UNITS.get(t, '')}", _raw(t)
        )
        for t in TERMS
    },
    "roughness_mm": HeatmapChoice("roughness (mm)", lambda m, px: m.roughness_mm),
    "H_c": HeatmapChoice("combined score H_c", lambda m, px: m.H_c),
}


# --------------------------------------------------------------------------------------------
# Table 1
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Evaluation:
    """One row of Table 1: a heatmap against measured pressure on one part and gripper.

    Attributes
    ----------
    part, gripper : str
        Names for the table (the part file's stem, the gripper's name).
    view, heatmap : str
        The view, and the key of :data:`HEATMAPS` (``H_o`` ...).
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
            "mean_spread": mean_ignoring_nan(self.spread),
            "repeats": self.measurements.pressure.shape[1],
            "view": self.view,
            "heatmap": self.heatmap,
            "measurements": self.measurements.path,
        }


def find_view(result: GraspResult, name: str) -> View:
    """The kept :class:`~o3dgrasp.projection.View` called *name* of a grasp result.

    Raises
    ------
    InvalidInputError
        No view of that name, or the view was discarded (the message lists the kept ones).
    """
    try:
        view = result.view(name)
    except KeyError:
        names = ", ".join(v.name for v in result.views)
        raise InvalidInputError(f"unknown view {name!r} (expected one of {names})") from None
    if not view.kept:
        kept = ", ".join(v.name for v in result.views if v.kept)
        raise InvalidInputError(
            f"{result.part.path}: view {name} was discarded ({view.reason}); kept: {kept}"
        )
    return view


def find_gripper(result: GraspResult, name: str | None = None) -> GripperResult:
    """The result of the gripper called *name*; default the first (best) one."""
    if name is None:
        return result.grippers[0]
    for g in result.grippers:
        if g.gripper.name == name:
            return g
    names = ", ".join(g.gripper.name for g in result.grippers)
    raise InvalidInputError(f"no gripper named {name!r} in this result (it has {names})")


def evaluate(
    result: GraspResult,
    measurements: Measurements,
    *,
    view: str = "+z",
    heatmap: str = "H_o",
    gripper: str | None = None,
) -> Evaluation:
    """Sample a heatmap at the measured points and correlate it with the pressure (Table 1).

    Parameters
    ----------
    result : o3dgrasp.GraspResult
        From :func:`o3dgrasp.generate_grasps` on the measured part.
    measurements : Measurements
        From :func:`~o3dgrasp.lab.read_measurements`, in the part file's frame and units.
    view : str
        The view the points lie on (the one ``grid`` used).
    heatmap : str
        A key of :data:`HEATMAPS`: ``H_o`` (default, as in the paper), ``H_og``, ``H_ow``,
        ``H_cog``, ``H_s``, ``roughness_mm`` or ``H_c``.
    gripper : str, optional
        The gripper's name; default the first (best) of *result*.

    Returns
    -------
    Evaluation
    """
    _checks.choice("heatmap", heatmap, HEATMAPS)
    gripper_result = find_gripper(result, gripper)
    the_view = find_view(result, view)
    maps = gripper_result.heatmaps_of(view)  # every kept view has heatmaps
    px = the_view.pixel_size_mm
    pixel_xy = locate(the_view, measurements)
    values = bilinear(HEATMAPS[heatmap].get(maps, px), pixel_xy, pixel_size_mm=px)
    pressure = measurements.pressure_mean
    correlation = correlate(values, pressure)
    w = result.settings.weights
    fit_overlap = w.og * maps.H_og + w.ow * maps.H_ow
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
