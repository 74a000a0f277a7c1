"""The gripper's contact surface: its pads, rasterised as footprints b_g (paper 3.1).

The gripper frame: origin at the tool centre point (TCP, the anchor p_a), z along the
approach direction (from the robot into the part), lengths in mm.  A gripper is either a
set of pads (circles and rectangles) or a mesh whose contact surface is the top-view
projection of the faces within ``contact_tolerance`` of its extreme point along +z.
How its pads hold (vacuum, magnet) is its :mod:`kind <o3dgrasp.gripper.kinds>`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

from ._raster import TIE_SHIFT, inside_outline
from .body import BodyElement, body_symmetric
from .kinds import DEFAULT_RIM_WIDTH_MM, Kind, kind_named

__all__ = [
    "DEFAULT_APPROACH_DISTANCE_MM",
    "DEFAULT_RETREAT_DISTANCE_MM",
    "Gripper",
    "Pad",
]

#: Default straight approach to and retreat from a grasp along the approach axis, mm.
DEFAULT_APPROACH_DISTANCE_MM = 50.0
DEFAULT_RETREAT_DISTANCE_MM = 50.0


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
        return inside_outline(self, x, y, circle=self.shape == "circle")


@dataclass(frozen=True, slots=True)
class Gripper:
    """A vacuum or magnetic gripper (or one of another registered kind).

    Attributes
    ----------
    name : str
    kind : Kind
        How its pads hold (:mod:`~o3dgrasp.gripper.kinds`); given as a Kind or its name
        (``"vacuum"``, ``"magnetic"``, a registered one), kept as the Kind.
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
        What stands above the contact surface (:mod:`~o3dgrasp.gripper.body`); empty: none.
    kind_options : dict
        The values of a registered kind's own keys (the built-in kinds keep theirs in the
        fields above).
    """

    name: str
    kind: Kind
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
    kind_options: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if isinstance(self.kind, str):
            object.__setattr__(self, "kind", kind_named(self.kind, where=self.path))

    def __repr__(self) -> str:
        # The dataclass's repr with the kind by its name (and no empty kind_options): a
        # batch's content hash covers it, so it reads as it did when the kind was a str.
        shown = [
            f"{f.name}={self.kind.name if f.name == 'kind' else getattr(self, f.name)!r}"
            for f in fields(self)
            if f.name != "kind_options" or self.kind_options
        ]
        return f"{type(self).__qualname__}({', '.join(shown)})"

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
        tie = TIE_SHIFT * pixel_size_mm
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


