"""The data of a bin-picking check: its settings, its inputs and its verdicts.

Everything here is plain data in the world (robot base) frame and in millimetres; the
units of ``POSES.json`` (:attr:`BinScene.units`) come back only on output.  The inputs
are read by :mod:`o3dgrasp.picking.inputs`, the verdicts filled by :mod:`o3dgrasp.picking.checks`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from .. import _checks
from ..errors import InvalidInputError

if TYPE_CHECKING:
    import numpy as np

    from ..gripper import Gripper
    from ..part import Part

__all__ = [
    "FREE",
    "REASONS",
    "BinGeometry",
    "BinScene",
    "InstanceGrasps",
    "InstancePicks",
    "ModelFreeResult",
    "PickResult",
    "PickSettings",
    "SurfaceRegion",
]

#: Why a grasp is not free, in the order the checks are counted: a grasp that fails
#: several is counted (and coloured) under the first.  ``outside_bin`` comes before them
#: all, though listed last: every grasp of an instance whose pose puts it outside the bin
#: counts under it, and nothing else is checked for it.
REASONS = ("tilt", "covered", "collision", "holds", "outside_bin")
#: The verdict code of a free grasp; reason ``REASONS[k]`` has code ``k + 1``.
FREE = 0


@dataclass(frozen=True, slots=True)
class PickSettings:
    """How strict a pick check is (lengths in mm, angles in degrees).

    Attributes
    ----------
    max_tilt_deg : float
        A grasp's approach must be within this of straight down (-up).
    up : (3,) float
        Unit vector "up" in the world frame.
    sensor_mm : (3,) float or None
        The sensor's position (world, mm).  None: far above along ``up``, i.e. an
        orthographic view along -up.
    surface_tolerance_mm : float
        How far a scan point may lie from the posed part's surface and still show it, and
        (with the gripper's compliance) how far above the contact plane material may lie
        without colliding.  Keep it below the sheet thickness: a part lying on another is
        one thickness above it.
    min_seen_fraction : float
        A switched-on pad counts as seen when at least this fraction of its material is.
    approach_distance_mm : float or None
        The straight approach from the pre-grasp; None: each gripper's
        ``approach_distance_mm``, else :data:`DEFAULT_APPROACH_MM`.
    allow_unknown_holds : bool
        A grasp whose ``holds`` is null (unknown mass) counts as holding.  By default it
        is not free (reason ``holds``): a cell should not drop a part it cannot judge.
    scan_pixel_mm : float or None
        Pixel of the sensor's range image; None: 1.5 times the scan's point spacing.
    bin_clearance_mm : float
        Below the rim, everything outside the bin's inside is solid: a grasp whose swept
        gripper comes nearer a wall than this collides.
    """

    max_tilt_deg: float = 45.0
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    sensor_mm: tuple[float, float, float] | None = None
    surface_tolerance_mm: float = 1.0
    min_seen_fraction: float = 0.9
    approach_distance_mm: float | None = None
    allow_unknown_holds: bool = False
    scan_pixel_mm: float | None = None
    bin_clearance_mm: float = 5.0

    def __post_init__(self) -> None:
        import numpy as np  # here: the CLI reads the defaults without importing numpy

        def put(name, value):
            object.__setattr__(self, name, value)

        put("max_tilt_deg", _checks.number("max_tilt_deg", self.max_tilt_deg, low=0, high=180))
        up = _checks.vector("up", self.up, 3)
        norm = float(np.linalg.norm(up))
        if norm == 0:
            raise InvalidInputError("`up` must not be the zero vector")
        put("up", tuple(float(x) for x in up / norm))
        if self.sensor_mm is not None:
            put("sensor_mm", tuple(float(x) for x in _checks.vector("sensor", self.sensor_mm, 3)))
        put(
            "surface_tolerance_mm",
            _checks.positive("surface_tolerance_mm", self.surface_tolerance_mm),
        )
        put(
            "min_seen_fraction",
            _checks.number(
                "min_seen_fraction", self.min_seen_fraction, low=0, low_open=True, high=1
            ),
        )
        if self.approach_distance_mm is not None:
            put(
                "approach_distance_mm",
                _checks.positive("approach_distance_mm", self.approach_distance_mm),
            )
        if self.scan_pixel_mm is not None:
            put("scan_pixel_mm", _checks.positive("scan_pixel_mm", self.scan_pixel_mm))
        put("allow_unknown_holds", bool(self.allow_unknown_holds))
        put(
            "bin_clearance_mm",
            _checks.number("bin_clearance_mm", self.bin_clearance_mm, low=0.0, high=1000.0),
        )


#: The approach distance of a gripper that names none, mm.
DEFAULT_APPROACH_MM = 50.0


@dataclass(frozen=True, slots=True)
class InstanceGrasps:
    """One detected part and the grasps its grasps JSON holds, in mm.

    Attributes
    ----------
    id : str
        The detection's id in ``POSES.json``.
    part : Part
        The part mesh in its object frame (mm).
    world_from_object : (4, 4) float64
        The detected pose, translation in mm.
    grasps_path : str
        The grasps JSON it came from.
    grippers : tuple of Gripper
        The grippers its grasps use, read from the files the grasps JSON names.
    gripper_index : (G,) int64
        Per grasp, its gripper in ``grippers``.
    rank : (G,) int64
        Per grasp, its rank among its gripper's grasps (1 = best).
    score : (G,) float64
    object_from_tcp : (G, 4, 4) float64
        Translation in mm.
    pads_on : (G, P) bool
        Per grasp and pad, whether the pad works: switched on (a switchable gripper's
        ``on`` in the JSON), or any pad of a gripper that is not switchable (P: the most
        pads of any of the grippers; absent pads False).
    holds : (G,) int8
        1 holds, 0 does not, -1 unknown (null in the JSON).
    """

    id: str
    part: Part
    world_from_object: np.ndarray
    grasps_path: str
    grippers: tuple[Gripper, ...]
    gripper_index: np.ndarray
    rank: np.ndarray
    score: np.ndarray
    object_from_tcp: np.ndarray
    pads_on: np.ndarray
    holds: np.ndarray

    @property
    def count(self) -> int:
        return len(self.rank)


@dataclass(frozen=True, slots=True)
class BinGeometry:
    """The bin as triangles (world, mm); ``box_mm`` is ``(lo, hi)`` of an inner box, or None."""

    vertices_mm: np.ndarray
    triangles: np.ndarray
    box_mm: tuple[np.ndarray, np.ndarray] | None = None
    path: str | None = None


@dataclass(frozen=True, slots=True)
class BinScene:
    """What a pick check reads: the scan, the detected parts with their grasps, the bin.

    ``units`` is ``POSES.json``'s: the unit picks are written in.
    """

    scan_mm: np.ndarray
    instances: tuple[InstanceGrasps, ...]
    units: str
    bin: BinGeometry | None = None
    scan_path: str = "<memory>"
    poses_path: str = "<memory>"
    """``POSES.json``; ``<memory>`` for a scene built by the API, ``<located>`` for the
    instances ``pick --grasps`` located."""

    @property
    def files(self) -> tuple[str, ...]:
        """Every file the scene was read from: the scan, ``POSES.json``, each grasps JSON,
        the part, gripper and mesh files those name, a bin mesh."""
        files = [self.scan_path, self.poses_path]
        for inst in self.instances:
            files += [inst.grasps_path, inst.part.path, *(f for g in inst.grippers for f in g.files)]
        if self.bin is not None and self.bin.path:
            files.append(self.bin.path)
        return tuple(f for f in dict.fromkeys(files) if f and not f.startswith("<"))


@dataclass(frozen=True, slots=True)
class InstancePicks:
    """The verdicts on one instance's grasps.

    Attributes
    ----------
    verdict : (G,) int8
        :data:`FREE`, or ``k + 1`` for the first failed check ``REASONS[k]``.
    failed : (G, 5) bool
        Per grasp, which of :data:`REASONS` it fails.  ``covered`` is checked on the
        grasps within the tilt, ``collision`` on those also covered (a check not run is
        False); ``holds`` on all; for an instance outside the bin only ``outside_bin``.
    seen_fraction : (G,) float64
        The smallest seen fraction over the grasp's switched-on pads (NaN where
        ``covered`` was not checked).
    tilt_deg : (G,) float64
        Angle of the approach from straight down.
    world_from_tcp, pre_grasp : (G, 4, 4) float64
        The grasp and its pre-grasp (moved back along the approach), mm.
    free : (F,) int64
        Indices of the free grasps, best first (by gripper, then rank).
    exposure : float
        Fraction of the part's surface facing the sensor that the scan sees.
    height_mm : float
        Its centre of gravity's height along up.
    outside_bin : bool
        Its centre of gravity lies beyond a wall or below the floor (by more than the
        surface tolerance): the pose cannot be right, and none of its grasps is free.
    """

    id: str
    verdict: np.ndarray
    failed: np.ndarray
    seen_fraction: np.ndarray
    tilt_deg: np.ndarray
    world_from_tcp: np.ndarray
    pre_grasp: np.ndarray
    free: np.ndarray
    exposure: float
    height_mm: float
    outside_bin: bool = False

    def rejected(self) -> dict[str, int]:
        """Rejected grasps per reason (each under its first failed check)."""
        import numpy as np

        counts = np.bincount(self.verdict.astype(np.int64), minlength=len(REASONS) + 1)
        return {reason: int(counts[k + 1]) for k, reason in enumerate(REASONS)}


@dataclass(frozen=True, slots=True)
class PickResult:
    """The verdicts on a bin: per instance (as ``scene.instances``), and the pick order.

    ``order`` holds indices into ``instances`` of those with a free grasp, best first;
    ``timings_s`` the time each stage took; ``pixel_mm`` the range image's pixel.
    """

    scene: BinScene
    settings: PickSettings
    instances: tuple[InstancePicks, ...]
    order: tuple[int, ...]
    pixel_mm: float
    timings_s: dict[str, float]


@dataclass(frozen=True, slots=True)
class SurfaceRegion:
    """One smooth region of the scan (world frame, mm)."""

    id: str
    pixels: np.ndarray
    area_mm2: float
    centroid_mm: np.ndarray
    normal: np.ndarray
    bounded: bool
    world_from_region: np.ndarray
    vertices_mm: np.ndarray
    triangles: np.ndarray
    part: str = ""
    """The part it belongs to: the regions joined at creases (a bent sheet) share it."""
    part_area_mm2: float = 0.0
    part_cog_mm: np.ndarray | None = None
    """The part's area and centre of gravity (its regions' area centroid, world, mm)."""


@dataclass(frozen=True, slots=True)
class ModelFreeResult:
    """The pick check of the regions (``pick.scene.instances[k]`` is ``regions[k]``), their
    masses (kg, None: unknown) and per region the grasps' holding force, safety factor
    and peel safety (arrays over the instance's grasps; NaN where unknown)."""

    pick: PickResult
    regions: tuple[SurfaceRegion, ...]
    mass_kg: tuple[float | None, ...]
    holding: tuple[tuple[np.ndarray, np.ndarray, np.ndarray], ...]
    timings_s: dict[str, float]
