"""Settings of a grasp-generation run: frozen dataclasses, validated on construction.

Every length is in millimetres (the internal unit), whatever units the part file uses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

from . import _checks
from .errors import InvalidInputError

__all__ = [
    "COG_MODES",
    "DEFAULT_VIEWER_URL",
    "OVERLAP_MODES",
    "SMOOTHNESS_MODES",
    "UNITS_TO_MM",
    "VIEW_AXES",
    "VIEW_NAMES",
    "Settings",
    "Weights",
    "check_units",
    "describe",
]

#: Millimetres per unit of each length unit a part file may declare (``--units``).
UNITS_TO_MM: dict[str, float] = {"mm": 1.0, "m": 1000.0, "in": 25.4}

#: Where a Rerun viewer started with `rerun` listens (``--connect`` without a URL).
DEFAULT_VIEWER_URL = "rerun+http://127.0.0.1:9876/proxy"
#: The six projections (paper 3.1): the ray direction's sign and axis, top view first.
VIEW_NAMES = ("+z", "-z", "+x", "-x", "+y", "-y")
VIEW_AXES = ("principal", "world")
COG_MODES = ("mass", "projection")
SMOOTHNESS_MODES = ("plane", "paper")
OVERLAP_MODES = ("contact", "paper")


def check_units(units: str) -> str:
    """Return *units* if it is a known length unit, else raise :class:`InvalidInputError`."""
    if units not in UNITS_TO_MM:
        raise InvalidInputError(
            f"unknown units {units!r} (expected one of {', '.join(UNITS_TO_MM)})"
        )
    return units


@dataclass(frozen=True, slots=True)
class Weights:
    """Weights of the combined heatmap (paper eq. 4); defaults from paper section 5.2.

    Parameters
    ----------
    og, ow : float
        Overlap normalised by the gripper area (H_og) and by the workpiece area (H_ow).
    cog : float
        Closeness to the centre of gravity (H_cog).
    s : float
        Surface smoothness (H_s).
    """

    og: float = 1.8
    ow: float = 0.01
    cog: float = 1.5
    s: float = 0.5

    def __post_init__(self) -> None:
        for f in fields(self):
            value = _checks.number(f"weights.{f.name}", getattr(self, f.name), low=0.0)
            object.__setattr__(self, f.name, value)
        if self.total == 0:
            raise InvalidInputError("weights must not all be 0")

    @classmethod
    def parse(cls, text: str) -> Weights:
        """Parse ``"og=1.8,ow=0.01,cog=1.5,s=0.5"``; keys left out keep their defaults."""
        names = {f.name for f in fields(cls)}
        values: dict[str, float] = {}
        for item in filter(None, (part.strip() for part in text.split(","))):
            key, sep, raw = item.partition("=")
            key = key.strip()
            if not sep or key not in names:
                raise InvalidInputError(
                    f"bad weights {text!r}: expected key=value pairs with keys "
                    f"{', '.join(sorted(names))}, got {item!r}"
                )
            if key in values:
                raise InvalidInputError(f"bad weights {text!r}: `{key}` given twice")
            try:
                values[key] = float(raw)
            except ValueError:
                raise InvalidInputError(
                    f"bad weights {text!r}: `{key}` must be a number, got {raw.strip()!r}"
                ) from None
        return cls(**values)

    @property
    def total(self) -> float:
        """The sum of the weights: the largest value H_c can take."""
        return self.og + self.ow + self.cog + self.s

    def as_dict(self) -> dict[str, float]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


# The numeric settings' ranges: (low, low excluded, high); None is allowed for _OPTIONAL.
_RANGES = {
    "pixel_size_mm": (0.0, True, math.inf),
    "pick_tolerance": (0.0, False, 1.0),
    "min_view_fraction": (0.0, False, 1.0),
    "angle_step_deg": (0.5, False, 360.0),  # MIN_ANGLE_STEP_DEG: at most 720 angles
    "density_g_cm3": (0.0, True, math.inf),
    "mass_kg": (0.0, True, math.inf),
    "accel_m_s2": (0.0, False, math.inf),
    "min_safety": (0.0, False, math.inf),
    "min_tolerance_mm": (0.0, False, math.inf),
    "pose_error_mm": (0.0, False, 10_000.0),
}
_OPTIONAL = {"angle_step_deg", "mass_kg"}


@dataclass(frozen=True, slots=True)
class Settings:
    """How grasps are generated.  All lengths in mm.

    Parameters
    ----------
    pixel_size_mm : float
        Edge of one projection pixel (paper 3.1).
    grid_mm : (float, float)
        Cell size (g_w, g_h) of the grasp grid (paper 4.2); grasps closer than g_w / 2
        to a better one are dropped.
    pick_tolerance : float
        In [0, 1]: candidates of a grid cell scoring within this fraction of the largest
        possible H_c (the sum of the weights) of the cell's best are *near-best*, and the
        cell's grasp is the middle of them (see :func:`o3dgrasp.grasps.cell_maxima`).
        0 keeps the paper's pick, the best pixel (the middle of exact ties).
    weights : Weights
        Weights of the combined heatmap (paper eq. 4).
    view_axes : {"principal", "world"}
        View axes: the part's own principal frame (default), or the file's axes.
    min_view_fraction : float
        A view with fewer valid pixels than this fraction of the largest view's is
        discarded (paper 3.1: 60 %).
    cog_mode : {"mass", "projection"}
        Centre of gravity: the part's 3-D centre of mass, or the paper's pixel centroid.
    overlap_mode : {"contact", "paper"}
        H_o counts the material under the footprint within the gripper's compliance of the
        contact height (default), or, as the paper does, at any height.
    smoothness_mode : {"plane", "paper"}
        RMS residual of a least-squares plane under the footprint, or the paper's mean
        height difference to the anchor pixel.
    max_grasps : int or None
        Keep at most this many grasps per gripper (None: all).
    angle_step_deg : float or None
        Step between the gripper orientations tried about the approach axis; None uses
        each gripper's own ``angle_step`` or else 15 degrees.
    density_g_cm3 : float
        Density of the part's material for its mass (default steel, 7.85).
    mass_kg : float or None
        The part's mass, overriding volume x density (needed for open meshes).
    accel_m_s2 : float
        Robot acceleration added to gravity in the safety factor.
    min_safety : float
        Grasps whose safety factor is below this are flagged ``holds = False`` and ranked
        after the ones that hold.
    min_tolerance_mm : float
        Grasps whose pose tolerance (the TCP offset they survive, ``Grasp.tolerance_mm``)
        is below this are dropped; 0 keeps every grasp.
    pose_error_mm : float
        How far the robot may place the TCP off the grasp (its repeatability plus the
        part's pose error): a grasp whose pose tolerance is below this does not hold
        (``holds = False``), since such an error can lose its pads' contact; 0 judges the
        grasp at its exact pose.
    """

    pixel_size_mm: float = 1.0
    grid_mm: tuple[float, float] = (10.0, 10.0)
    pick_tolerance: float = 0.0025
    weights: Weights = field(default_factory=Weights)
    view_axes: str = "principal"
    min_view_fraction: float = 0.6
    cog_mode: str = "mass"
    overlap_mode: str = "contact"
    smoothness_mode: str = "plane"
    max_grasps: int | None = None
    angle_step_deg: float | None = None
    density_g_cm3: float = 7.85
    mass_kg: float | None = None
    accel_m_s2: float = 0.0
    min_safety: float = 2.0
    min_tolerance_mm: float = 0.0
    pose_error_mm: float = 1.0

    def __post_init__(self) -> None:
        for name, (low, low_open, high) in _RANGES.items():
            value = getattr(self, name)
            if value is not None or name not in _OPTIONAL:
                number = _checks.number(name, value, low=low, low_open=low_open, high=high)
                object.__setattr__(self, name, number)
        grid = tuple(self.grid_mm) if isinstance(self.grid_mm, tuple | list) else ()
        if len(grid) != 2:
            raise InvalidInputError(f"`grid_mm` must be two sizes (g_w, g_h), got {self.grid_mm!r}")
        object.__setattr__(self, "grid_mm", tuple(_checks.positive("grid_mm", g) for g in grid))
        if not isinstance(self.weights, Weights):
            raise InvalidInputError(f"`weights` must be a Weights, got {self.weights!r}")
        _checks.choice("view_axes", self.view_axes, VIEW_AXES)
        _checks.choice("cog_mode", self.cog_mode, COG_MODES)
        _checks.choice("smoothness_mode", self.smoothness_mode, SMOOTHNESS_MODES)
        _checks.choice("overlap_mode", self.overlap_mode, OVERLAP_MODES)
        if self.max_grasps is not None:
            if isinstance(self.max_grasps, float):  # 2.0 is no count of grasps
                raise InvalidInputError(
                    f"`max_grasps` must be an integer >= 1, got {self.max_grasps!r}"
                )
            _checks.integer("max_grasps", self.max_grasps, low=1)


def describe(settings: Settings) -> dict:
    """The settings of a run as the JSON document and the recording both state them.

    Lengths in mm (``length_unit``); the keys are the JSON's (docs/formats.md), which
    predate the Python names: ``views`` is :attr:`Settings.view_axes`, ``cog``
    :attr:`Settings.cog_mode`, ``overlap`` :attr:`Settings.overlap_mode`, ``smoothness``
    :attr:`Settings.smoothness_mode`,
    ``pixel_size`` :attr:`Settings.pixel_size_mm` and ``grid`` :attr:`Settings.grid_mm`.
    """
    return {
        "length_unit": "mm",
        "pixel_size": settings.pixel_size_mm,
        "grid": list(settings.grid_mm),
        "pick_tolerance": settings.pick_tolerance,
        "weights": settings.weights.as_dict(),
        "views": settings.view_axes,
        "min_view_fraction": settings.min_view_fraction,
        "cog": settings.cog_mode,
        "overlap": settings.overlap_mode,
        "smoothness": settings.smoothness_mode,
        "max_grasps": settings.max_grasps,
        "angle_step_deg": settings.angle_step_deg,
        "density_g_cm3": settings.density_g_cm3,
        "mass_kg": settings.mass_kg,
        "accel_m_s2": settings.accel_m_s2,
        "min_safety": settings.min_safety,
        "min_tolerance_mm": settings.min_tolerance_mm,
        "pose_error_mm": settings.pose_error_mm,
    }
