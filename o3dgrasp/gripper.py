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
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import InvalidInputError, SourceError

__all__ = ["Gripper", "Pad", "gripper_from_dict", "load_gripper"]

KINDS = ("vacuum", "magnetic")
_TOP_KEYS = {"name", "kind", "compliance", "pads", "mesh", "contact_tolerance", "mesh_units"}
_PAD_KEYS = {
    "circle": {"shape", "diameter", "x", "y"},
    "rect": {"shape", "width", "height", "x", "y", "angle"},
}
# Pixel centres exactly on a pad's edge are decided as if shifted by this fraction of a
# pixel: the half-open rule, so that a 40 x 20 mm rectangle covers exactly 800 pixels at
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
        A mesh gripper's contact faces projected on the gripper's xy plane.
    path : str
        The file it came from.
    """

    name: str
    kind: str
    compliance_mm: float
    pads: tuple[Pad, ...] = ()
    contact_triangles_mm: np.ndarray | None = None
    path: str = "<memory>"

    @property
    def radius_mm(self) -> float:
        """Distance from the TCP to the farthest contact point."""
        if self.contact_triangles_mm is not None:
            return float(np.linalg.norm(self.contact_triangles_mm.reshape(-1, 2), axis=1).max())
        return max(math.hypot(p.x_mm, p.y_mm) + p.radius_mm for p in self.pads)

    def kernel_half_size(self, pixel_size_mm: float) -> int:
        """Half the footprint's edge in pixels: the footprint is (2k + 1) x (2k + 1)."""
        return math.ceil(self.radius_mm / pixel_size_mm) + 1

    def footprint(self, pixel_size_mm: float) -> np.ndarray:
        """Rasterise the contact surface: b_g, (2k + 1, 2k + 1) bool, TCP at the centre pixel.

        A pixel belongs to the footprint when its centre lies on a pad (half-open edges).
        """
        k = self.kernel_half_size(pixel_size_mm)
        offsets = (np.arange(-k, k + 1) * pixel_size_mm) + _TIE_SHIFT * pixel_size_mm
        x, y = np.meshgrid(offsets, offsets)  # rows are y, columns x
        if self.contact_triangles_mm is not None:
            return _in_triangles(x, y, self.contact_triangles_mm)
        inside = np.zeros(x.shape, bool)
        for pad in self.pads:
            inside |= pad.contains(x, y)
        return inside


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


def _number(source: str, key: str, value: object, *, positive: bool = True) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise InvalidInputError(f"{source}: `{key}` must be a number, got {value!r}")
    if positive and value <= 0:
        raise InvalidInputError(f"{source}: `{key}` must be > 0, got {value!r}")
    return float(value)


def _check_keys(source: str, where: str, table: dict, allowed: set[str]) -> None:
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise InvalidInputError(
            f"{source}: unknown key{'s' if len(unknown) > 1 else ''} {', '.join(map(repr, unknown))}"
            f" in {where} (expected: {', '.join(sorted(allowed))})"
        )


def gripper_from_dict(data: dict, *, path: str = "<memory>", name: str = "gripper") -> Gripper:
    """Build a :class:`Gripper` from the parsed contents of a gripper TOML file.

    Raises
    ------
    InvalidInputError
        Unknown keys or shapes, missing or non-positive sizes, pads and mesh both or
        neither given.
    """
    _check_keys(path, "the gripper", data, _TOP_KEYS)
    gname = data.get("name", name)
    if not isinstance(gname, str) or not gname.strip():
        raise InvalidInputError(f"{path}: `name` must be a non-empty string, got {gname!r}")
    kind = data.get("kind", "vacuum")
    if kind not in KINDS:
        raise InvalidInputError(f"{path}: `kind` must be one of {', '.join(KINDS)}; got {kind!r}")
    compliance = _number(path, "compliance", data.get("compliance", 1.0))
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
        return Gripper(
            gname,
            kind,
            compliance,
            tuple(_pad(path, i, p) for i, p in enumerate(pads, 1)),
            path=path,
        )
    tolerance = _number(path, "contact_tolerance", data.get("contact_tolerance", 0.5))
    mesh_path = data["mesh"]
    if not isinstance(mesh_path, str):
        raise InvalidInputError(f"{path}: `mesh` must be a file path, got {mesh_path!r}")
    units = data.get("mesh_units", "mm")
    full = Path(path).parent / mesh_path if path != "<memory>" else Path(mesh_path)
    tris = _contact_triangles(full, tolerance, units)
    return Gripper(gname, kind, compliance, contact_triangles_mm=tris, path=path)


def _pad(source: str, index: int, table: dict) -> Pad:
    where = f"[[pads]] #{index}"
    shape = table.get("shape")
    if shape not in _PAD_KEYS:
        raise InvalidInputError(
            f"{source}: {where}: unknown pad shape {shape!r} (expected one of {', '.join(_PAD_KEYS)})"
        )
    _check_keys(source, where, table, _PAD_KEYS[shape])
    x = _number(source, f"{where} x", table.get("x", 0.0), positive=False)
    y = _number(source, f"{where} y", table.get("y", 0.0), positive=False)
    if shape == "circle":
        if "diameter" not in table:
            raise InvalidInputError(f"{source}: {where}: a circle pad needs `diameter`")
        return Pad(
            "circle", x, y, diameter_mm=_number(source, f"{where} diameter", table["diameter"])
        )
    for key in ("width", "height"):
        if key not in table:
            raise InvalidInputError(f"{source}: {where}: a rect pad needs `width` and `height`")
    return Pad(
        "rect",
        x,
        y,
        width_mm=_number(source, f"{where} width", table["width"]),
        height_mm=_number(source, f"{where} height", table["height"]),
        angle_deg=_number(source, f"{where} angle", table.get("angle", 0.0), positive=False),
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
