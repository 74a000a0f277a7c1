"""Fit the weights of the combined heatmap (paper eq. 4) to measured vacuum pressure.

The objective is the mean, over measurement sets (one per part and gripper), of the
Pearson correlation between H_c at the measured points and the mean pressure there.
H_c = w_og·H̃_og + w_ow·H̃_ow + w_cog·H̃_cog + w_s·H̃_s is linear in the weights and so is
bilinear sampling, so each set is reduced once to the four normalised maps sampled at its
points, an (n, 4) matrix; no heatmap is recomputed while fitting.

Which weights are free, and why:

* a correlation does not change when H_c is scaled, so only the *ratios* of the weights
  can be fitted; the scale is fixed by keeping ``w_og`` at its start value (1.8 by
  default), which also keeps Table 1's 255 x w_og = 459 "full fit" scale;
* within one view H̃_og and H̃_ow are the same map up to a constant factor (both are H_o
  divided by a constant), so measurements on one view cannot tell ``w_og`` from ``w_ow``;
  ``w_ow`` is kept at its start value, and with it the gripper-selection trade-off of
  paper 4.1, which depends only on ``w_og : w_ow``.

So ``w_cog`` and ``w_s`` are fitted (either may be held as well), bounded to
``[0, max_weight]``: a deterministic grid search, polished with L-BFGS-B from the best
grid points and from the start weights.  A weight whose map is constant at the measured
points of every set (H_s on flat parts) cannot change any correlation and keeps its start
value rather than drifting to an arbitrary one.  If nothing beats the start weights, the
start weights are returned: the reported mean correlation is never below theirs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .. import _checks
from ..errors import InvalidInputError
from ..results import TERMS
from ..settings import Weights
from .evaluate import find_view
from .sampling import bilinear, locate

if TYPE_CHECKING:
    from ..results import GraspResult
    from .measurements import Measurements

__all__ = ["FITTABLE", "FitSet", "WeightFit", "correlations", "fit_set", "fit_weights"]

# Feature matrices hold H~_og, H~_ow, H~_cog, H~_s in the order of eq. 4's terms
# (o3dgrasp.results.TERMS), the order of Weights' fields.
#: The weights fit-weights can fit (see the module docstring).
FITTABLE = ("cog", "s")
_GRID = 21  # grid-search steps per fitted weight
_IMPROVED = 1e-9  # a fit must beat the start's mean r by more than this to replace it


@dataclass(frozen=True, slots=True)
class FitSet:
    """One measurement set reduced for fitting.

    Attributes
    ----------
    name : str
        ``part/gripper``, for tables and figures.
    features : (n, 4) float64
        H̃_og, H̃_ow, H̃_cog, H̃_s (:data:`~o3dgrasp.results.TERMS` order) sampled (bilinear) at the measured points.
    pressure : (n,) float64
        Mean pressure at each point.
    """

    name: str
    features: np.ndarray
    pressure: np.ndarray

    def __post_init__(self) -> None:
        f = np.asarray(self.features, dtype=np.float64)
        p = np.asarray(self.pressure, dtype=np.float64).ravel()
        if f.ndim != 2 or f.shape[1] != len(TERMS) or len(f) != len(p):
            raise InvalidInputError(
                f"{self.name}: features must be (n, 4) with n = {len(p)} pressures, got {f.shape}"
            )
        if len(p) < 3:
            raise InvalidInputError(f"{self.name}: fitting needs at least 3 points, got {len(p)}")
        if not (np.isfinite(f).all() and np.isfinite(p).all()):
            raise InvalidInputError(f"{self.name}: features and pressures must be finite")
        if np.ptp(p) == 0:
            raise InvalidInputError(
                f"{self.name}: the pressure is the same at every point; nothing to correlate"
            )
        object.__setattr__(self, "features", f)
        object.__setattr__(self, "pressure", p)


def fit_set(
    result: GraspResult, measurements: Measurements, *, view: str = "+z", name: str | None = None
) -> FitSet:
    """Reduce one measured part to a :class:`FitSet`.

    Parameters
    ----------
    result : o3dgrasp.GraspResult
        From :func:`o3dgrasp.generate_grasps` with the one measured gripper.
    measurements : o3dgrasp.lab.Measurements
        From :func:`~o3dgrasp.lab.read_measurements`, in the part file's frame and units.
    view : str
        The view the points lie on.
    name : str, optional
        Default ``part-stem/gripper``.
    """
    gripper_result = result.grippers[0]
    the_view = find_view(result, view)
    maps = gripper_result.heatmaps_of(view)  # every kept view has heatmaps
    pixel_xy = locate(the_view, measurements)
    px = the_view.pixel_size_mm
    features = np.stack(
        [bilinear(maps.normalised[t], pixel_xy, pixel_size_mm=px) for t in TERMS], axis=1
    )
    label = name or f"{Path(result.part.path).stem}/{gripper_result.gripper.name}"
    return FitSet(label, features, measurements.pressure_mean)


def correlations(sets: Sequence[FitSet], weights: np.ndarray) -> np.ndarray:
    """Pearson r of H_c = features @ w with the pressure, for many weight vectors at once.

    Parameters
    ----------
    sets : sequence of FitSet
    weights : (G, 4) float
        Weight vectors in :data:`~o3dgrasp.results.TERMS` order.

    Returns
    -------
    (G, len(sets)) float64
        0 where H_c is constant over a set's points (no linear relation to measure).
    """
    w = np.atleast_2d(np.asarray(weights, dtype=np.float64))
    out = np.empty((len(w), len(sets)))
    for k, s in enumerate(sets):
        h = s.features @ w.T  # (n, G)
        hc = h - h.mean(axis=0)
        pc = s.pressure - s.pressure.mean()
        hh = np.einsum("ij,ij->j", hc, hc)
        scale = np.einsum("ij,ij->j", h, h) + 1.0
        with np.errstate(divide="ignore", invalid="ignore"):
            r = (hc.T @ pc) / np.sqrt(hh * (pc @ pc))
        out[:, k] = np.where(hh > 1e-24 * scale, np.clip(r, -1.0, 1.0), 0.0)
    return out


@dataclass(frozen=True, slots=True)
class WeightFit:
    """The outcome of :func:`fit_weights`.

    Attributes
    ----------
    names : tuple of str
        The sets, in input order.
    start, weights : Weights
        The start weights and the fitted ones (equal to ``start`` unless ``improved``).
    improved : bool
        The fit beat the start weights' mean correlation.
    r_start, r_fitted : (k,) float64
        Each set's Pearson r with the start and the fitted weights.
    r_left_out : (k,) float64
        Each set's r with weights fitted on the *other* sets (leave one part out); NaN
        with a single set.
    left_out_weights : tuple of Weights
        Those weights, one per set (empty with a single set).
    fitted : tuple of str
        The weights that were fitted (of ``cog``, ``s``); the others kept their start.
    inert : tuple of str
        Weights asked for but held because their map is constant at every set's points.
    grid : (G,) float64
        The values each fitted weight took in the grid search.
    grid_mean_r : float64 array, one (G,) axis per fitted weight
        Mean r over all sets at each grid point, indexed in ``fitted`` order.
    max_weight : float
        Upper bound of the fitted weights.
    """

    names: tuple[str, ...]
    start: Weights
    weights: Weights
    improved: bool
    fitted: tuple[str, ...]
    inert: tuple[str, ...]
    r_start: np.ndarray
    r_fitted: np.ndarray
    r_left_out: np.ndarray
    left_out_weights: tuple[Weights, ...]
    grid: np.ndarray
    grid_mean_r: np.ndarray
    max_weight: float

    @property
    def mean_r_start(self) -> float:
        return float(self.r_start.mean())

    @property
    def mean_r_fitted(self) -> float:
        return float(self.r_fitted.mean())

    @property
    def gain(self) -> float:
        """Mean r of the fitted weights minus that of the start weights (>= 0)."""
        return self.mean_r_fitted - self.mean_r_start

    @property
    def mean_r_left_out(self) -> float:
        return float(np.mean(self.r_left_out)) if len(self.left_out_weights) else math.nan


def _vectors(start: Weights, free: tuple[str, ...], thetas: np.ndarray) -> np.ndarray:
    """Weight vectors (G, 4): the start weights with the *free* ones set from *thetas* (G, F)."""
    thetas = np.asarray(thetas, dtype=np.float64).reshape(-1, len(free))
    w = np.tile([getattr(start, t) for t in TERMS], (len(thetas), 1))
    for j, term in enumerate(free):
        w[:, TERMS.index(term)] = thetas[:, j]
    return w


@dataclass(frozen=True, slots=True)
class _Problem:
    """What one fit varies: the sets, the start weights and which of them are free."""

    sets: Sequence[FitSet]
    start: Weights
    free: tuple[str, ...]
    max_weight: float

    def mean_r(self, theta) -> float:
        return float(correlations(self.sets, _vectors(self.start, self.free, theta)).mean())


def _fit(problem: _Problem) -> tuple[Weights, bool, tuple[np.ndarray, np.ndarray]]:
    """Best values of the free weights: grid search, then L-BFGS-B; never below the start.

    Returns the weights, whether they beat the start, and (grid, mean r over the grid).
    """
    from scipy.optimize import minimize

    start, free, max_weight = problem.start, problem.free, problem.max_weight
    theta_start = np.array([getattr(start, k) for k in free])
    r0 = problem.mean_r(theta_start)
    grid = max_weight * np.linspace(0.0, 1.0, _GRID) ** 2  # finer near 0, where weights sit
    if not free:
        return start, False, (grid, np.array(r0))
    mesh = np.meshgrid(*([grid] * len(free)), indexing="ij")
    thetas = np.stack([m.ravel() for m in mesh], axis=1)
    mean_r = correlations(problem.sets, _vectors(start, free, thetas)).mean(axis=1)
    # Stable order: the best grid points first (ties by index), then the start point.
    order = np.lexsort((np.arange(len(mean_r)), -mean_r))[:3]
    seeds = [thetas[i] for i in order] + [np.clip(theta_start, 0.0, max_weight)]
    best_theta, best_r = theta_start, r0
    for seed in seeds:
        res = minimize(
            lambda t: -problem.mean_r(t),
            seed,
            method="L-BFGS-B",
            bounds=[(0.0, max_weight)] * len(free),
            options={"ftol": 1e-13, "gtol": 1e-10, "maxiter": 200},
        )
        for theta in (seed, np.clip(res.x, 0.0, max_weight)):
            r = problem.mean_r(theta)
            if r > best_r + _IMPROVED:
                best_theta, best_r = theta, r
    improved = best_r > r0 + _IMPROVED
    weights = start
    if improved:
        weights = replace(start, **{k: float(v) for k, v in zip(free, best_theta, strict=True)})
    return weights, improved, (grid, mean_r.reshape(mesh[0].shape))


def _as_vector(weights: Weights) -> list[float]:
    return [getattr(weights, t) for t in TERMS]


def fit_weights(
    sets: Sequence[FitSet],
    *,
    start: Weights | None = None,
    fit: Sequence[str] = FITTABLE,
    max_weight: float = 10.0,
    leave_one_out: bool = True,
) -> WeightFit:
    """Fit w_cog and w_s to maximise the mean correlation of H_c with pressure.

    Parameters
    ----------
    sets : sequence of FitSet
        One per measured part (and gripper); from :func:`fit_set`.
    start : Weights, optional
        Start weights, default the paper's 1.8 / 0.01 / 1.5 / 0.5; ``og`` and ``ow`` stay
        fixed (see the module docstring).
    fit : sequence of {"cog", "s"}
        The weights to fit; the others keep their start values.  A weight whose map is
        constant at the points of every set (H_s on flat parts) has no effect on any
        correlation and is held too (listed in ``WeightFit.inert``).
    max_weight : float
        Upper bound of the fitted weights.
    leave_one_out : bool
        Also fit once without each set and score that set (the over-fitting check).

    Returns
    -------
    WeightFit
        Its ``mean_r_fitted`` is never below ``mean_r_start``.
    """
    start = start or Weights()
    sets = list(sets)
    if not sets:
        raise InvalidInputError("fit-weights needs at least one measurement set")
    wanted = tuple(dict.fromkeys(fit))
    unknown = [k for k in wanted if k not in FITTABLE]
    if unknown:
        raise InvalidInputError(
            f"only {' and '.join(FITTABLE)} can be fitted, not {', '.join(unknown)}: og sets "
            "the scale and ow is the same map as og on one view (docs/lab.md)"
        )
    max_weight = _checks.positive("max_weight", max_weight)
    if start.og + start.ow <= 0:
        raise InvalidInputError(
            "the start weights need og + ow > 0: they are kept fixed and set the scale"
        )
    varies = {k: any(np.ptp(s.features[:, TERMS.index(k)]) > 1e-9 for s in sets) for k in FITTABLE}
    free = tuple(k for k in FITTABLE if k in wanted and varies[k])
    inert = tuple(k for k in FITTABLE if k in wanted and not varies[k])
    names = tuple(s.name for s in sets)
    weights, improved, (grid, grid_r) = _fit(_Problem(sets, start, free, max_weight))
    r_start, r_fitted = correlations(sets, np.array([_as_vector(start), _as_vector(weights)]))
    left_out: list[Weights] = []
    r_left = np.full(len(sets), math.nan)
    if leave_one_out and len(sets) > 1:
        for k in range(len(sets)):
            others = sets[:k] + sets[k + 1 :]
            w_k, _, _ = _fit(_Problem(others, start, free, max_weight))
            left_out.append(w_k)
            r_left[k] = correlations([sets[k]], np.array([_as_vector(w_k)]))[0, 0]
    return WeightFit(
        names=names,
        start=start,
        weights=weights,
        improved=improved,
        fitted=free,
        inert=inert,
        r_start=r_start,
        r_fitted=r_fitted,
        r_left_out=r_left,
        left_out_weights=tuple(left_out),
        grid=grid,
        grid_mean_r=grid_r,
        max_weight=max_weight,
    )
