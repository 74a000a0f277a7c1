"""The data of a locate run: its settings and the instances found (world frame, mm).

Filled by :mod:`o3dgrasp.locating`; read by the outputs (``POSES.json``, the table, the
recording).  Poses are ``world_from_object`` 4 x 4 matrices whose translation is in mm;
the units of the run (:attr:`LocateResult.units`) come back only on output.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from .. import _checks

if TYPE_CHECKING:
    import numpy as np

    from ..part import Part

__all__ = ["LocatePart", "LocateResult", "LocateSettings", "LocatedInstance", "ScanRegion"]


@dataclass(frozen=True, slots=True)
class LocateSettings:
    """How a scan is read and how sure a located pose must be (mm, degrees).

    Attributes
    ----------
    up : (3,) float
        The world's up (unit vector).
    sensor_mm : (3,) float or None
        The sensor's position (world, mm); None: far above along ``up`` (orthographic).
    min_fitness : float
        A pose is reported only when at least this share of the posed part's surface that
        faces the sensor and is not covered by something nearer is confirmed by the scan.
    tolerance_mm : float
        How far a scan point may lie from the posed surface and still confirm it.
    step_mm : float
        A depth step larger than this (along a surface's normal) separates two surfaces:
        a sheet lying on another, a part on the floor.  Keep it below the thinnest sheet.
    scan_pixel_mm : float or None
        The range image's pixel; None: 1.5 x the scan's point spacing.
    """

    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    sensor_mm: tuple[float, float, float] | None = None
    min_fitness: float = 0.8
    tolerance_mm: float = 0.8
    step_mm: float = 0.8
    scan_pixel_mm: float | None = None

    def __post_init__(self) -> None:
        _checks.number("min_fitness", self.min_fitness, low=0, high=1)
        _checks.positive("tolerance_mm", self.tolerance_mm)
        _checks.positive("step_mm", self.step_mm)
        if self.scan_pixel_mm is not None:
            _checks.positive("scan_pixel_mm", self.scan_pixel_mm)


@dataclass(frozen=True, slots=True)
class LocatePart:
    """A part to look for: its mesh, the file named in ``POSES.json``, and its grasps JSON
    when ``--part`` was one (then ``POSES.json`` feeds ``pick --poses``)."""

    name: str
    part: Part
    path: str
    grasps_path: str | None = None


@dataclass(frozen=True, slots=True)
class LocatedInstance:
    """One instance found and verified.

    Attributes
    ----------
    id : str
        ``<part name>_<n>``, numbered per part in the order found.
    part_index : int
        Index into :attr:`LocateResult.parts`.
    world_from_object : (4, 4) float64
        The part file's frame in the world (mm); the member of its symmetry class with the
        object's +z nearest up, then the smallest turn.
    symmetric_to : (K, 4, 4) float64
        The other members of that class (poses that put the part onto itself); K = 0
        for a part without symmetries.
    fitness, rmse_mm, visible_fraction : float
        See docs/formats.md (``locate``'s keys of ``POSES.json``).
    pixels : (P,) int64
        The range image's pixels (flat indices) this instance explains.
    sigma_mm : float
        How far the fitted outline could be off (one standard deviation, mm, at the face's
        rim), from the outline fit on the scan's points; inf for a pose not fitted so.
    """

    id: str
    part_index: int
    world_from_object: np.ndarray
    symmetric_to: np.ndarray
    fitness: float
    rmse_mm: float
    visible_fraction: float
    pixels: np.ndarray
    sigma_mm: float = float("inf")


@dataclass(frozen=True, slots=True)
class ScanRegion:
    """A smooth region of the scan that no located part explains (world, mm)."""

    centre_mm: np.ndarray
    area_mm2: float
    normal: np.ndarray
    pixels: np.ndarray


@dataclass(frozen=True, slots=True)
class LocateResult:
    """What ``locate`` found in a scan.

    Attributes
    ----------
    scan_path : str
    scan_mm : (N, 3) float64
        The scan, world frame, mm.
    units : str
        The unit of ``POSES.json``'s translations.
    parts : tuple of LocatePart
    instances : tuple of LocatedInstance
    unexplained : tuple of ScanRegion
    labels : (N,) int64
        Per scan point: the index of the instance that explains it, -1 for none, -2 for
        the bin (floor and walls).
    pixel_mm : float
        The range image's pixel.
    settings : LocateSettings
    timings_s : dict
    """

    scan_path: str
    scan_mm: np.ndarray
    units: str
    parts: tuple[LocatePart, ...]
    instances: tuple[LocatedInstance, ...]
    unexplained: tuple[ScanRegion, ...]
    labels: np.ndarray
    pixel_mm: float
    settings: LocateSettings
    timings_s: dict
