"""Gripper models (TOML files) and their rasterised contact footprints b_g (paper 3.1).

The gripper frame: origin at the tool centre point (TCP, the anchor p_a), z along the
approach direction (from the robot into the part), lengths in mm.  A gripper is either a
set of pads (circles and rectangles) or a mesh whose contact surface is the top-view
projection of the faces within ``contact_tolerance`` of its extreme point along +z.
"""

from __future__ import annotations

import math
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import _checks
from .errors import InvalidInputError, SourceError
from .gripper_body import BodyElement, body_elements, body_plan, body_symmetric

__all__ = [
    "DEFAULT_ANGLE_STEP_DEG",
    "DEFAULT_APPROACH_DISTANCE_MM",
    "DEFAULT_RETREAT_DISTANCE_MM",
    "MIN_PAD_PIXELS",
    "AnglePlan",
    "Gripper",
    "Pad",
    "angle_plan",
    "gripper_from_dict",
    "load_gripper",
]

#: The step between orientations when neither the settings nor the gripper file give one.
DEFAULT_ANGLE_STEP_DEG = 15.0
#: A pad must cover at least this many pixels (a 3 x 3 patch): below, its overlap is a
#: pixel count of one or two and its plane fit has no residual to speak of.
MIN_PAD_PIXELS = 9
#: The atmosphere's pressure at sea level: no vacuum pulls harder.
ATMOSPHERE_KPA = 101.325

KINDS = ("vacuum", "magnetic")
#: How a vacuum pad seals: a rigid cup along its rim, a form-flexible or foam pad with an
#: open (uncovered) fraction up to its ``max_open_fraction`` (docs/method.md, holding).
SEALS = ("rim", "foam")
#: Default rim width of a rigid cup, mm: the lip that must lie on material.
DEFAULT_RIM_WIDTH_MM = 2.0
#: Default straight approach to and retreat from a grasp along the approach axis, mm.
DEFAULT_APPROACH_DISTANCE_MM = 50.0
DEFAULT_RETREAT_DISTANCE_MM = 50.0
_TOP_KEYS = {
    "name",
    "kind",
    "compliance",
    "pads",
    "mesh",
    "contact_tolerance",
    "mesh_units",
    "switchable",
    "pad_min_overlap",
    "vacuum_kpa",
    "holding_n_per_cm2",
    "angle_step",
    "seal",
    "rim_width",
    "max_open_fraction",
    "open_derating",
    # where the robot holds the gripper, and its straight moves in and out (_robot_keys)
    "flange_from_tcp",
    "tool_length",
    "approach_distance",
    "retreat_distance",
    "body",  # [[body]]: what stands above the contact surface (gripper_body.py)
}
_PAD_KEYS = {
    "circle": {"shape", "diameter", "x", "y"},
    "rect": {"shape", "width", "height", "x", "y", "angle"},
}
# Pixel centres exactly on a pad's edge are decided as if shifted by this fraction of a
# pixel along the gripper's +x and +y: the half-open rule, so that a 40 x 20 mm rectangle covers exactly 800 pixels at
# 1 mm and touching pads never share a pixel.
_TIE_SHIFT = 1e-7


@dataclass(frozen=True, slots=True)
class Pad:
    """One contact element in the gripper frame (mm).

    ``shape`` is ``"circle"`` (``diameter_mm``) or ``"rect"`` (``width_mm`` along x,
    ``height_mm`` along y, turned by ``angle_deg`` about z); centred at (x_mm, y_mm).
    """

    shape: str
    x_mm: float
    y_mm: float
    diameter_mm: float = 0.0
    width_mm: float = 0.0
    height_mm: float = 0.0
    angle_deg: float = 0.0

    @property
    def radius_mm(self) -> float:
        """Distance from the pad's centre to its farthest point."""
        if self.shape == "circle":
            return self.diameter_mm / 2
        return math.hypot(self.width_mm, self.height_mm) / 2

    @property
    def area_mm2(self) -> float:
        if self.shape == "circle":
            return math.pi * self.diameter_mm**2 / 4
        return self.width_mm * self.height_mm

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Which gripper-frame points (mm) lie on the pad."""
        dx, dy = x - self.x_mm, y - self.y_mm
        if self.shape == "circle":
            return dx * dx + dy * dy < (self.diameter_mm / 2) ** 2
        c, s = math.cos(math.radians(self.angle_deg)), math.sin(math.radians(self.angle_deg))
        u, v = c * dx + s * dy, -s * dx + c * dy
        half_w, half_h = self.width_mm / 2, self.height_mm / 2
        return (-half_w <= u) & (u < half_w) & (-half_h <= v) & (v < half_h)


@dataclass(frozen=True, slots=True)
class Gripper:
    """A vacuum or magnetic gripper.

    Attributes
    ----------
    name : str
    kind : {"vacuum", "magnetic"}
    compliance_mm : float
        How far the contact surface conforms to the part: the tolerance of the smoothness
        score and of the collision rule (material higher than the contact point plus
        this collides).
    pads : tuple of Pad
        Empty for a mesh gripper.
    contact_triangles_mm : (T, 3, 2) float64 or None
        A mesh gripper's contact faces projected on the gripper's xy plane; it counts as
        one pad.
    path : str
        The file it came from.
    switchable : bool
        Pads can be switched on individually: only pads with at least ``pad_min_overlap``
        of their area on material are switched on, and only those count.
    pad_min_overlap : float
        Fraction of a pad over material needed to switch it on.
    vacuum_kpa : float
        Vacuum level (vacuum grippers) for the holding force.
    holding_n_per_cm2 : float or None
        Holding pressure of a magnetic gripper on the part's material.
    angle_step_deg : float or None
        The gripper's own angle step (None: the run's setting).
    seal : {"rim", "foam"}
        How a vacuum pad seals: ``"rim"``, a rigid cup, when its rim (the outer ring of
        ``rim_width_mm``) lies entirely on material within the compliance; ``"foam"``, a
        form-flexible or foam pad, whatever its rim does.  Either way its open (uncovered)
        fraction must be at most ``max_open_fraction``.
    rim_width_mm : float
        Width of a cup's rim.
    max_open_fraction : float
        In [0, 1): the largest uncovered fraction of a pad that still seals (0: fully
        covered, the default).
    open_derating : float
        A sealed pad's force is vacuum x contact area x (1 - open_derating x open
        fraction): the leak through its open part lowers the vacuum under it.
    mesh_path : str or None
        A mesh gripper's mesh file.
    flange_from_tcp : (4, 4) float64
        The TCP frame in the robot's flange frame, translation in mm (the robot's tool
        data): ``p_in_flange = flange_from_tcp @ p_in_tcp``, so that ``object_from_flange
        = object_from_tcp @ inv(flange_from_tcp)``.  A tool of length L along the approach
        axis is ``translation(0, 0, L)``: the flange sits L behind the TCP, away from the
        part.  Identity by default (the TCP is the flange).
    approach_distance_mm, retreat_distance_mm : float
        The straight moves along the approach axis before the grasp (from the pre-grasp
        pose, the TCP backed off by this along -approach) and after it (back out along
        -approach).
    body : tuple of BodyElement
        What stands above the contact surface (:mod:`~o3dgrasp.gripper_body`); empty: none.
    """

    name: str
    kind: str
    compliance_mm: float
    pads: tuple[Pad, ...] = ()
    contact_triangles_mm: np.ndarray | None = None
    path: str = "<memory>"
    switchable: bool = False
    pad_min_overlap: float = 0.9
    vacuum_kpa: float = 60.0
    holding_n_per_cm2: float | None = None
    angle_step_deg: float | None = None
    seal: str = "rim"
    rim_width_mm: float = DEFAULT_RIM_WIDTH_MM
    max_open_fraction: float = 0.0
    open_derating: float = 1.0
    mesh_path: str | None = None
    flange_from_tcp: np.ndarray = field(default_factory=lambda: np.eye(4))
    approach_distance_mm: float = DEFAULT_APPROACH_DISTANCE_MM
    retreat_distance_mm: float = DEFAULT_RETREAT_DISTANCE_MM
    body: tuple[BodyElement, ...] = ()

    @property
    def files(self) -> tuple[str, ...]:
        """The files this gripper was read from (its TOML and, for a mesh gripper, the mesh)."""
        files = (self.path, self.mesh_path, *dict.fromkeys(e.path for e in self.body))
        return tuple(f for f in files if f and f != "<memory>")

    @property
    def pad_count(self) -> int:
        return 1 if self.contact_triangles_mm is not None else len(self.pads)

    @property
    def pad_areas_mm2(self) -> tuple[float, ...]:
        """Contact area of each pad (a mesh gripper's contact faces count as one)."""
        if self.contact_triangles_mm is not None:
            t = self.contact_triangles_mm
            e1, e2 = t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]
            return (float(0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]).sum()),)
        return tuple(p.area_mm2 for p in self.pads)

    @property
    def radius_mm(self) -> float:
        """Distance from the TCP to the farthest contact point."""
        if self.contact_triangles_mm is not None:
            return float(np.linalg.norm(self.contact_triangles_mm.reshape(-1, 2), axis=1).max())
        return max(math.hypot(p.x_mm, p.y_mm) + p.radius_mm for p in self.pads)

    def kernel_half_size(self, pixel_size_mm: float) -> int:
        """Half the footprint's edge in pixels: the footprint is (2k + 1) x (2k + 1).

        The same at every angle: it covers the circle through the farthest contact point.
        """
        return math.ceil(self.radius_mm / pixel_size_mm) + 1

    def pad_footprints(self, pixel_size_mm: float, angle_deg: float = 0.0) -> np.ndarray:
        """Rasterise each pad, the gripper turned by *angle_deg* about its approach axis.

        Returns
        -------
        (n_pads, 2k + 1, 2k + 1) bool
            On the view's image grid (rows = image y), TCP at the centre pixel.  A pixel
            belongs to a pad when its centre lies on it (half-open edges).

        Notes
        -----
        The TCP's z axis points into the part, away from the viewer, so the gripper frame
        seen from the viewer is mirrored: with the TCP x axis at *angle_deg* from the image
        x axis, the gripper point (gx, gy) lies at the image offset
        ``(gx cos a + gy sin a, gx sin a - gy cos a)``; this is the inverse of that map.
        """
        k = self.kernel_half_size(pixel_size_mm)
        offsets = np.arange(-k, k + 1) * pixel_size_mm
        dx, dy = np.meshgrid(offsets, offsets)  # rows are image y, columns image x
        c, s = math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))
        # The tie shift is applied in the gripper frame, so that the same placement of the
        # gripper covers the same pixels whichever way the view's image axes point.
        tie = _TIE_SHIFT * pixel_size_mm
        gx, gy = dx * c + dy * s + tie, dx * s - dy * c + tie
        if self.contact_triangles_mm is not None:
            return _in_triangles(gx, gy, self.contact_triangles_mm)[None]
        return np.stack([pad.contains(gx, gy) for pad in self.pads])

    def footprint(self, pixel_size_mm: float, angle_deg: float = 0.0) -> np.ndarray:
        """The whole contact surface b_g: (2k + 1, 2k + 1) bool (see :meth:`pad_footprints`)."""
        return self.pad_footprints(pixel_size_mm, angle_deg).any(axis=0)

    def symmetry_deg(self) -> float:
        """The smallest rotation about the TCP that maps the footprint onto itself.

        Detected from the rasterised shape: 0 for a circle (every angle is the same), 90 for
        a square 2 x 2 array, 180 for a rectangle, 360 when there is none.
        """
        pixel = self.radius_mm / 48  # fine enough for any gripper, whatever the run's pixel
        base = self.footprint(pixel)
        edge = base & ~_eroded(base)
        tolerance = 0.5 * max(int(edge.sum()), 1)

        def symmetric(angle: float) -> bool:
            if self.body and not body_symmetric(self.body, angle):
                return False
            return int(np.count_nonzero(self.footprint(pixel, angle) ^ base)) <= tolerance

        if all(symmetric(a) for a in _CONTINUOUS_PROBES_DEG):
            return 0.0
        for order in _SYMMETRY_ORDERS:
            if symmetric(360.0 / order):
                return 360.0 / order
        return 360.0

    def angles_deg(
        self, step_deg: float, *, symmetry_deg: float | None = None
    ) -> tuple[float, ...]:
        """The angles to evaluate: one symmetry period at *step_deg* (one angle for a circle)."""
        period = self.symmetry_deg() if symmetry_deg is None else symmetry_deg
        if period == 0:
            return (0.0,)
        count = max(1, math.ceil(period / step_deg - 1e-9))
        return tuple(float(i * step_deg) for i in range(count))


# Rotations a circle survives but no polygonal pad layout does; then the orders tried,
# largest first, so the smallest symmetric rotation wins.
_CONTINUOUS_PROBES_DEG = (360 / 7, 360 / 11, 13.0)
_SYMMETRY_ORDERS = (12, 8, 6, 5, 4, 3, 2)


def _eroded(mask: np.ndarray) -> np.ndarray:
    """*mask* eroded by the 4-neighbour cross (outside the image counts as set)."""
    import cv2

    cross = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
    eroded = cv2.erode(mask.astype(np.uint8), cross, borderType=cv2.BORDER_REPLICATE)
    return eroded.astype(bool)


@dataclass(frozen=True, slots=True)
class AnglePlan:
    """The angles one gripper is evaluated at, and its pads rasterised at each.

    ``pad_footprints`` is (A, P, k, k) bool: pad p at angle a; ``rim_footprints`` the
    same for each pad's rim (its pixels within the rim width of its outline, at least its
    outermost ring); ``symmetry_deg`` the footprint's rotational symmetry (0: any angle).
    With a body (:func:`~o3dgrasp.gripper_body.body_plan`), ``body_footprints`` (A, E, kb,
    kb) bool and ``body_lower_mm`` (E,) its elements' footprints and lower faces.
    """

    angles_deg: tuple[float, ...]
    symmetry_deg: float
    pad_footprints: np.ndarray
    rim_footprints: np.ndarray
    body_footprints: np.ndarray | None = None
    body_lower_mm: np.ndarray | None = None

    @property
    def footprints(self) -> np.ndarray:
        """(A, k, k) bool: the whole footprint b_g at each angle."""
        return self.pad_footprints.any(axis=1)

    @property
    def footprint_pixels(self) -> np.ndarray:
        """(A,) int64: pixels of b_g at each angle."""
        return self.footprints.sum(axis=(1, 2))

    @property
    def pad_pixels(self) -> np.ndarray:
        """(A, P) int64: pixels of each pad at each angle."""
        return self.pad_footprints.sum(axis=(2, 3))

    @property
    def rim_pixels(self) -> np.ndarray:
        """(A, P) int64: pixels of each pad's rim at each angle."""
        return self.rim_footprints.sum(axis=(2, 3))


def angle_plan(
    gripper: Gripper, *, pixel_size_mm: float, angle_step_deg: float | None = None
) -> AnglePlan:
    """The orientations to try (one symmetry period) and the pads rasterised at each.

    The step is *angle_step_deg*, else the gripper file's ``angle_step``, else
    :data:`DEFAULT_ANGLE_STEP_DEG`.

    Raises
    ------
    InvalidInputError
        A pad covers fewer than :data:`MIN_PAD_PIXELS` pixels at some angle; the message
        names the coarsest pixel size that works.
    """
    step = angle_step_deg or gripper.angle_step_deg or DEFAULT_ANGLE_STEP_DEG
    symmetry = gripper.symmetry_deg()
    angles = gripper.angles_deg(step, symmetry_deg=symmetry)
    px = pixel_size_mm
    pads = np.stack([gripper.pad_footprints(px, a) for a in angles])
    fewest = _fewest_pad_pixels(pads)
    if fewest.min() < MIN_PAD_PIXELS:
        i = int(np.argmin(fewest))
        raise InvalidInputError(
            f"{gripper.path}: at {px:g} mm pixels pad {i + 1} of {gripper.name} covers "
            f"{int(fewest[i])} pixels, too few for its overlap and smoothness (at least "
            f"{MIN_PAD_PIXELS}): use --pixel-size {_coarsest_pixel(gripper, angles):g} or less"
        )
    body = body_plan(gripper.body, angles, pixel_size_mm=px, floor_mm=gripper.compliance_mm)
    return AnglePlan(angles, symmetry, pads, _rims(pads, gripper.rim_width_mm / px), **body)


def _rims(pad_footprints: np.ndarray, width_px: float) -> np.ndarray:
    """The rim of every pad footprint (..., k, k): its pixels within *width_px* of outside."""
    import cv2

    r = max(1, round(width_px))
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    flat = pad_footprints.reshape(-1, *pad_footprints.shape[-2:])
    inner = np.stack(
        [cv2.erode(f.astype(np.uint8), disc, borderType=cv2.BORDER_CONSTANT, borderValue=0)
         for f in flat]
    ).astype(bool)
    return (flat & ~inner).reshape(pad_footprints.shape)


def _fewest_pad_pixels(pad_footprints: np.ndarray) -> np.ndarray:
    """(P,) pixels of each pad at its worst angle, from (A, P, k, k) footprints."""
    return pad_footprints.sum(axis=(2, 3)).min(axis=0)


def _coarsest_pixel(gripper: Gripper, angles: tuple[float, ...]) -> float:
    """The coarsest pixel (mm, in 0.1 mm steps) at which every pad covers MIN_PAD_PIXELS.

    Searched down from the smallest pad's area: rasterised at an angle, a pad may lose a
    pixel or two.
    """
    tenths = math.floor(math.sqrt(min(gripper.pad_areas_mm2) / MIN_PAD_PIXELS) * 10)
    for k in range(max(tenths, 1), 1, -1):
        pads = np.stack([gripper.pad_footprints(k / 10, a) for a in angles])
        if _fewest_pad_pixels(pads).min() >= MIN_PAD_PIXELS:
            return k / 10
    return 0.1


def _in_triangles(x: np.ndarray, y: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """Points inside any of the 2-D triangles (T, 3, 2), either winding."""
    pts = np.stack([x.ravel(), y.ravel()], axis=1)
    inside = np.zeros(len(pts), bool)
    for chunk in np.array_split(tris, max(1, len(tris) // 256)):
        a, b, c = chunk[:, 0], chunk[:, 1], chunk[:, 2]

        def side(p, q):
            return (q[:, None, 0] - p[:, None, 0]) * (pts[None, :, 1] - p[:, None, 1]) - (
                q[:, None, 1] - p[:, None, 1]
            ) * (pts[None, :, 0] - p[:, None, 0])

        d1, d2, d3 = side(a, b), side(b, c), side(c, a)
        pos = (d1 >= 0) & (d2 >= 0) & (d3 >= 0)
        neg = (d1 <= 0) & (d2 <= 0) & (d3 <= 0)
        inside |= (pos | neg).any(axis=0)
    return inside.reshape(x.shape)


def gripper_from_dict(data: dict, *, path: str = "<memory>", name: str = "gripper") -> Gripper:
    """Build a :class:`Gripper` from the parsed contents of a gripper TOML file.

    Raises
    ------
    InvalidInputError
        Unknown keys or shapes, missing or non-positive sizes, pads and mesh both or
        neither given.
    """
    _checks.known_keys(data, _TOP_KEYS, where=path, what="the gripper")
    gname = data.get("name", name)
    if not isinstance(gname, str) or not gname.strip():
        raise InvalidInputError(f"{path}: `name` must be a non-empty string, got {gname!r}")
    kind = data.get("kind", "vacuum")
    if kind not in KINDS:
        raise InvalidInputError(f"{path}: `kind` must be one of {', '.join(KINDS)}; got {kind!r}")
    compliance = _checks.positive("compliance", data.get("compliance", 1.0), where=path)
    common = {"path": path, **_holding_keys(path, kind, data), **_robot_keys(path, data)}
    common.update(body_elements(data, path=path))
    has_pads, has_mesh = "pads" in data, "mesh" in data
    if has_pads == has_mesh:
        raise InvalidInputError(
            f"{path}: give either [[pads]] or `mesh`, not {'both' if has_pads else 'neither'}"
        )
    if has_pads:
        for key in ("contact_tolerance", "mesh_units"):
            if key in data:
                raise InvalidInputError(f"{path}: `{key}` only applies to a mesh gripper")
        pads = data["pads"]
        if not isinstance(pads, list) or not pads or not all(isinstance(p, dict) for p in pads):
            raise InvalidInputError(f"{path}: `pads` must be a non-empty list of [[pads]] tables")
        gripper = Gripper(
            gname,
            kind,
            compliance,
            tuple(_pad(path, i, p) for i, p in enumerate(pads, 1)),
            **common,
        )
        _check_disjoint(gripper)
        return gripper
    tolerance = _checks.positive(
        "contact_tolerance", data.get("contact_tolerance", 0.5), where=path
    )
    mesh_path = data["mesh"]
    if not isinstance(mesh_path, str):
        raise InvalidInputError(f"{path}: `mesh` must be a file path, got {mesh_path!r}")
    units = data.get("mesh_units", "mm")
    full = Path(path).parent / mesh_path if path != "<memory>" else Path(mesh_path)
    tris = _contact_triangles(full, tolerance, units)
    return Gripper(
        gname, kind, compliance, contact_triangles_mm=tris, mesh_path=str(full), **common
    )


def _holding_keys(path: str, kind: str, data: dict) -> dict:
    """The keys of orientation, pad switching and holding force, checked."""
    out: dict = {}
    switchable = data.get("switchable", False)
    if not isinstance(switchable, bool):
        raise InvalidInputError(f"{path}: `switchable` must be true or false, got {switchable!r}")
    out["switchable"] = switchable
    fraction = _checks.positive("pad_min_overlap", data.get("pad_min_overlap", 0.9), where=path)
    if fraction > 1:
        raise InvalidInputError(f"{path}: `pad_min_overlap` must be in (0, 1], got {fraction!r}")
    out["pad_min_overlap"] = fraction
    if "angle_step" in data:
        step = _checks.positive("angle_step", data["angle_step"], where=path)
        if step > 360:
            raise InvalidInputError(
                f"{path}: `angle_step` must be in (0, 360] degrees, got {step!r}"
            )
        out["angle_step_deg"] = step
    if kind == "vacuum":
        out["seal"] = _checks.choice("seal", data.get("seal", "rim"), SEALS, where=path)
        out["rim_width_mm"] = _checks.positive(
            "rim_width", data.get("rim_width", DEFAULT_RIM_WIDTH_MM), where=path
        )
        out["max_open_fraction"] = _checks.number(
            "max_open_fraction", data.get("max_open_fraction", 0.0), low=0.0, high=0.99,
            where=path,
        )
        out["open_derating"] = _checks.number(
            "open_derating", data.get("open_derating", 1.0), low=0.0, high=1.0, where=path
        )
        if "holding_n_per_cm2" in data:
            raise InvalidInputError(
                f"{path}: `holding_n_per_cm2` is for magnetic grippers; a vacuum gripper sets `vacuum_kpa`"
            )
        # a vacuum pulls at most the atmosphere's pressure (101.325 kPa at sea level)
        out["vacuum_kpa"] = _checks.number(
            "vacuum_kpa",
            data.get("vacuum_kpa", 60.0),
            low=0.0,
            low_open=True,
            high=ATMOSPHERE_KPA,
            where=path,
        )
    else:
        for key in ("seal", "rim_width", "max_open_fraction", "open_derating"):
            if key in data:
                raise InvalidInputError(
                    f"{path}: `{key}` is for vacuum pads; a magnet holds by contact area"
                )
        if "vacuum_kpa" in data:
            raise InvalidInputError(
                f"{path}: `vacuum_kpa` is for vacuum grippers; a magnetic gripper sets `holding_n_per_cm2`"
            )
        if "holding_n_per_cm2" not in data:
            raise InvalidInputError(
                f"{path}: a magnetic gripper needs `holding_n_per_cm2` (its rated holding pressure on the part's material)"
            )
        out["holding_n_per_cm2"] = _checks.positive(
            "holding_n_per_cm2", data["holding_n_per_cm2"], where=path
        )
    return out


def _robot_keys(path: str, data: dict) -> dict:
    """``flange_from_tcp`` (or ``tool_length``), ``approach_distance``, ``retreat_distance``."""
    out: dict = {}
    if "flange_from_tcp" in data and "tool_length" in data:
        raise InvalidInputError(
            f"{path}: give `flange_from_tcp` or `tool_length`, not both (a tool length L "
            "is flange_from_tcp = translation(0, 0, L))"
        )
    if "tool_length" in data:
        length = _checks.number("tool_length", data["tool_length"], low=0.0, where=path)
        out["flange_from_tcp"] = flange_from_tool_length(length)
    elif "flange_from_tcp" in data:
        out["flange_from_tcp"] = _checks.rigid_transform(
            "flange_from_tcp", data["flange_from_tcp"], where=path
        )
    for key, default in (
        ("approach_distance", DEFAULT_APPROACH_DISTANCE_MM),
        ("retreat_distance", DEFAULT_RETREAT_DISTANCE_MM),
    ):
        out[f"{key}_mm"] = _checks.number(key, data.get(key, default), low=0.0, where=path)
    return out


def flange_from_tool_length(length_mm: float) -> np.ndarray:
    """``flange_from_tcp`` of a straight tool: the TCP *length_mm* ahead of the flange along z."""
    t = np.eye(4)
    t[2, 3] = length_mm
    return t


def _check_disjoint(gripper: Gripper) -> None:
    """Pads must not overlap: the per-pad areas and the holding force add them up."""
    if len(gripper.pads) < 2:
        return
    masks = gripper.pad_footprints(gripper.radius_mm / 100)
    shared = masks.sum(axis=0) > 1
    if shared.any():
        i, j = np.flatnonzero(masks[:, shared].any(axis=1))[:2]
        raise InvalidInputError(f"{gripper.path}: pads #{i + 1} and #{j + 1} overlap")


def _pad(source: str, index: int, table: dict) -> Pad:
    where = f"[[pads]] #{index}"
    shape = table.get("shape")
    if shape not in _PAD_KEYS:
        raise InvalidInputError(
            f"{source}: {where}: unknown pad shape {shape!r} (expected one of {', '.join(_PAD_KEYS)})"
        )
    _checks.known_keys(table, _PAD_KEYS[shape], where=source, what=where)
    x = _checks.number(f"{where} x", table.get("x", 0.0), where=source)
    y = _checks.number(f"{where} y", table.get("y", 0.0), where=source)
    if shape == "circle":
        if "diameter" not in table:
            raise InvalidInputError(f"{source}: {where}: a circle pad needs `diameter`")
        return Pad(
            "circle",
            x,
            y,
            diameter_mm=_checks.positive(f"{where} diameter", table["diameter"], where=source),
        )
    for key in ("width", "height"):
        if key not in table:
            raise InvalidInputError(f"{source}: {where}: a rect pad needs `width` and `height`")
    return Pad(
        "rect",
        x,
        y,
        width_mm=_checks.positive(f"{where} width", table["width"], where=source),
        height_mm=_checks.positive(f"{where} height", table["height"], where=source),
        angle_deg=_checks.number(f"{where} angle", table.get("angle", 0.0), where=source),
    )


def _contact_triangles(mesh_path: Path, tolerance_mm: float, units: str) -> np.ndarray:
    from .part import make_part
    from .sources.mesh import read_mesh

    vertices, triangles = read_mesh(mesh_path)
    part = make_part(vertices, triangles, path=str(mesh_path), units=units)
    v, t = part.vertices_mm, part.triangles
    tip = v[:, 2].max()  # the extreme along the approach axis touches the part first
    near = (tip - v[t, 2] <= tolerance_mm).all(axis=1)
    tris = v[t[near]][:, :, :2]
    e1, e2 = tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]
    area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    tris = tris[area > 1e-9]
    if len(tris) == 0:
        raise InvalidInputError(
            f"{mesh_path}: no faces with a contact area within contact_tolerance={tolerance_mm} mm "
            "of the mesh's extreme point along +z (the approach axis)"
        )
    return tris


def load_gripper(path: str | os.PathLike[str]) -> Gripper:
    """Load a gripper TOML file.

    Examples
    --------
    A 20 mm round pad::

        name = "pad20"
        kind = "vacuum"        # or "magnetic"
        compliance = 1.0       # mm the contact surface can conform
        [[pads]]
        shape = "circle"       # "circle" (diameter) or "rect" (width, height[, angle])
        diameter = 20.0
        x = 0.0
        y = 0.0
    """
    p = Path(path)
    if not p.is_file():
        raise SourceError(f"{p}: no such gripper file")
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InvalidInputError(f"{p}: not a valid TOML file ({exc})") from None
    except OSError as exc:
        raise SourceError(f"{p}: cannot read ({exc.strerror})") from None
    return gripper_from_dict(data, path=str(p), name=p.stem)
