"""The STEP writer behind tools/make_step_samples.py: prisms (planar regions of lines and
circular arcs, swept along their normal, with round holes drilled through pairs of their flat
sides) and the AP214 B-rep text of parts and assemblies made of them.

tools/ is no package: tools/make_step_samples.py puts its own folder on ``sys.path`` and
imports this; tools/bench.py and tests/test_step.py reach the writer through that tool.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

#: Unit name -> (millimetres per unit, the STEP entities that declare it; ``{mm}`` is the
#: id of the millimetre SI unit the conversion refers to).
UNITS = {"mm": 1.0, "m": 1000.0, "in": 25.4}


# ----------------------------------------------------------------------------- profiles
@dataclass(frozen=True)
class Segment:
    """A line (``center`` None) or a circular arc from ``a`` to ``b`` in the sketch plane.

    An arc turns counter-clockwise about the sketch normal when ``ccw``.
    """

    a: tuple[float, float]
    b: tuple[float, float]
    center: tuple[float, float] | None = None
    ccw: bool = True


def rectangle_loop(x0: float, y0: float, x1: float, y1: float) -> list[Segment]:
    """A counter-clockwise rectangle (an outer boundary)."""
    p = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
    return [Segment(p[k], p[(k + 1) % 4]) for k in range(4)]


def hole_loop(x: float, y: float, diameter: float) -> list[Segment]:
    """A round hole: two clockwise half circles (two cylindrical faces, no seam edge)."""
    r = 0.5 * diameter
    east, west = (x + r, y), (x - r, y)
    return [Segment(east, west, (x, y), ccw=False), Segment(west, east, (x, y), ccw=False)]



def polygon(loop: Sequence[Segment], *, step_deg: float = 0.5) -> np.ndarray:
    """The loop as a polygon (arcs as inscribed chords of at most *step_deg*), (K, 2)."""
    points: list[tuple[float, float]] = []
    for s in loop:
        points.append(s.a)
        if s.center is None:
            continue
        cx, cy = s.center
        a0 = math.atan2(s.a[1] - cy, s.a[0] - cx)
        a1 = math.atan2(s.b[1] - cy, s.b[0] - cx)
        sweep = (a1 - a0) % (2 * math.pi) if s.ccw else -((a0 - a1) % (2 * math.pi))
        if abs(sweep) < 1e-12:
            sweep = 2 * math.pi if s.ccw else -2 * math.pi
        n = max(2, math.ceil(abs(math.degrees(sweep)) / step_deg))
        r = math.hypot(s.a[0] - cx, s.a[1] - cy)
        for k in range(1, n):
            ang = a0 + sweep * k / n
            points.append((cx + r * math.cos(ang), cy + r * math.sin(ang)))
    return np.asarray(points, dtype=np.float64)


@dataclass(frozen=True)
class Drill:
    """A round hole drilled from the side face of segment ``entry`` (of the outer loop) to
    the parallel side face of segment ``exit``: centre on the entry face, ``axis`` into the
    material, ``length`` the distance between the faces (mm)."""

    entry: int
    exit: int
    center: tuple[float, float, float]
    axis: tuple[float, float, float]
    length: float
    diameter: float


@dataclass(frozen=True)
class Prism:
    """A solid: the region inside ``outer`` and outside each of ``holes`` (in the sketch
    plane through ``origin`` spanned by ``u``, ``v``), swept ``depth`` along ``u x v``,
    with ``drills`` through pairs of its flat side faces.

    Coordinates in mm; ``outer`` counter-clockwise, ``holes`` clockwise about ``u x v``.
    """

    outer: tuple[Segment, ...]
    holes: tuple[tuple[Segment, ...], ...] = ()
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    u: tuple[float, float, float] = (1.0, 0.0, 0.0)
    v: tuple[float, float, float] = (0.0, 1.0, 0.0)
    depth: float = 1.0
    drills: tuple[Drill, ...] = ()



# ----------------------------------------------------------------------------- STEP text
def _real(x: float) -> str:
    """A STEP REAL: always with a decimal point (``1.``, ``-0.5``, ``1.E-07``)."""
    x = float(x)
    if x == 0:
        return "0."
    text = repr(x)
    mantissa, _, exponent = text.upper().partition("E")
    if "." not in mantissa:
        mantissa += "."
    if mantissa.endswith(".0"):
        mantissa = mantissa[:-1]
    return mantissa + (f"E{int(exponent):+03d}" if exponent else "")


def _name(text: str) -> str:
    return "'" + text.replace("'", "''") + "'"


class StepText:
    """Entities of one STEP file, numbered in the order they are added."""

    def __init__(self, *, pcurves: bool = True) -> None:
        self.pcurves = pcurves
        self._context_2d: int | None = None
        self.lines: list[str] = []
        self._points: dict[tuple[float, ...], int] = {}
        self._directions: dict[tuple[float, ...], int] = {}

    def add(self, text: str) -> int:
        self.lines.append(text)
        return len(self.lines)

    def point(self, p) -> int:
        key = tuple(float(c) for c in p)
        if key not in self._points:
            self._points[key] = self.add(f"CARTESIAN_POINT('',({','.join(_real(c) for c in key)}))")
        return self._points[key]

    def direction(self, d) -> int:
        d = np.asarray(d, dtype=np.float64)
        key = tuple(round(float(c), 15) for c in d / np.linalg.norm(d))
        if key not in self._directions:
            self._directions[key] = self.add(f"DIRECTION('',({','.join(_real(c) for c in key)}))")
        return self._directions[key]

    def axis(self, origin, z, x) -> int:
        return self.add(
            f"AXIS2_PLACEMENT_3D('',#{self.point(origin)},#{self.direction(z)},"
            f"#{self.direction(x)})"
        )

    def line(self, origin, direction) -> int:
        """A LINE through *origin*, parametrised by arc length along *direction*."""
        vector = self.add(f"VECTOR('',#{self.direction(direction)},1.)")
        return self.add(f"LINE('',#{self.point(origin)},#{vector})")

    def edge(self, start: int, end: int, curve: int, sense: str, on) -> int:
        """An EDGE_CURVE; with ``pcurves``, its curve wrapped with its images on the two
        surfaces *on*: ``[(surface, ("line", point, direction) | ("circle", centre, ref,
        radius)), ...]``."""
        if self.pcurves:
            curves = []
            for surface, image in on:
                curves.append(self.add(f"PCURVE('',#{surface.id},#{self._definitional(image)})"))
            curve = self.add(
                f"SURFACE_CURVE('',#{curve},({','.join(f'#{c}' for c in curves)}),.PCURVE_S1.)"
            )
        return self.add(f"EDGE_CURVE('',#{start},#{end},#{curve},{sense})")

    def _definitional(self, image) -> int:
        if self._context_2d is None:
            self._context_2d = self.add(
                "( GEOMETRIC_REPRESENTATION_CONTEXT(2) PARAMETRIC_REPRESENTATION_CONTEXT() "
                "REPRESENTATION_CONTEXT('2D SPACE','') )"
            )

        def p2(x) -> int:
            return self.add(f"CARTESIAN_POINT('',({_real(x[0])},{_real(x[1])}))")

        def d2(x) -> int:
            x = np.asarray(x, dtype=np.float64) / np.hypot(*x)
            return self.add(f"DIRECTION('',({_real(x[0])},{_real(x[1])}))")

        if image[0] == "line":
            vector = self.add(f"VECTOR('',#{d2(image[2])},1.)")
            curve = self.add(f"LINE('',#{p2(image[1])},#{vector})")
        else:
            axis = self.add(f"AXIS2_PLACEMENT_2D('',#{p2(image[1])},#{d2(image[2])})")
            curve = self.add(f"CIRCLE('',#{axis},{_real(image[3])})")
        return self.add(f"DEFINITIONAL_REPRESENTATION('',(#{curve}),#{self._context_2d})")

    def text(self, *, name: str) -> str:
        header = (
            "ISO-10303-21;\nHEADER;\n"
            "FILE_DESCRIPTION(('o3dgrasp sample part'),'2;1');\n"
            f"FILE_NAME({_name(name)},'2025-01-01T00:00:00',('o3dgrasp'),('o3dgrasp'),"
            "'tools/make_step_samples.py','o3dgrasp','');\n"
            "FILE_SCHEMA(('AUTOMOTIVE_DESIGN { 1 0 10303 214 1 1 1 1 }'));\nENDSEC;\nDATA;\n"
        )
        body = "".join(f"#{k} = {line};\n" for k, line in enumerate(self.lines, start=1))
        return header + body + "ENDSEC;\nEND-ISO-10303-21;\n"


@dataclass(frozen=True)
class _Surface:
    """A plane or cylinder entity and its parametrisation, for the edges' pcurves.

    Plane: (u, v) = coordinates along ``ref`` and ``normal x ref`` from ``origin``.
    Cylinder: u = angle about ``normal`` (its axis) from ``ref``, v = height along the axis.
    """

    id: int
    kind: str
    origin: np.ndarray
    normal: np.ndarray
    ref: np.ndarray
    radius: float = 0.0

    def uv(self, p: np.ndarray) -> tuple[float, float]:
        d = p - self.origin
        if self.kind == "plane":
            return float(d @ self.ref), float(d @ np.cross(self.normal, self.ref))
        other = np.cross(self.normal, self.ref)
        return math.atan2(float(d @ other), float(d @ self.ref)) % (2 * math.pi), float(
            d @ self.normal
        )

    def line(self, p: np.ndarray, d: np.ndarray) -> tuple:
        """The 2-D image of the 3-D line ``p + t d`` (unit d): ("line", point, direction)."""
        if self.kind == "plane":
            y = np.cross(self.normal, self.ref)
            return ("line", self.uv(p), (float(d @ self.ref), float(d @ y)))
        u0, v0 = self.uv(p)
        return (
            "line",
            (0.0 if abs(u0 - 2 * math.pi) < 1e-9 else u0, v0),
            (0.0, float(d @ self.normal)),
        )

    def circle(self, c: np.ndarray, axis: np.ndarray, ref: np.ndarray, radius: float) -> tuple:
        """The 2-D image of a 3-D circle whose axis is this surface's normal."""
        assert float(axis @ self.normal) > 1 - 1e-12
        if self.kind == "plane":
            y = np.cross(self.normal, self.ref)
            return ("circle", self.uv(c), (float(ref @ self.ref), float(ref @ y)), radius)
        assert float(ref @ self.ref) > 1 - 1e-12, "a circle on a cylinder starts at its ref"
        return ("line", (0.0, float((c - self.origin) @ self.normal)), (1.0, 0.0))


def _unit(a) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    return a / np.linalg.norm(a)


def _plane(w: StepText, origin, normal, ref) -> _Surface:
    normal, ref = _unit(normal), _unit(ref)
    return _Surface(
        w.add(f"PLANE('',#{w.axis(origin, normal, ref)})"), "plane", origin, normal, ref
    )


def _cylinder(w: StepText, origin, axis, ref, radius: float) -> _Surface:
    axis, ref = _unit(axis), _unit(ref)
    entity = w.add(f"CYLINDRICAL_SURFACE('',#{w.axis(origin, axis, ref)},{_real(radius)})")
    return _Surface(entity, "cylinder", origin, axis, ref, radius)


def _solid(w: StepText, prism: Prism, *, scale: float) -> int:
    """Add *prism* as a MANIFOLD_SOLID_BREP, coordinates divided by *scale* (mm per unit)."""
    o = np.asarray(prism.origin, dtype=np.float64) / scale
    u, v = _unit(prism.u), _unit(prism.v)
    n = np.cross(u, v)
    depth = prism.depth / scale

    def at(p2, level: int) -> np.ndarray:
        return o + (p2[0] / scale) * u + (p2[1] / scale) * v + level * depth * n

    # Surfaces first: every edge names the two it lies on (its pcurves). A plane's normal
    # follows the drills' axes through it (a circle's pcurve must turn the plane's way);
    # the face's sense then says which way its material lies.
    caps = [_plane(w, o, n, u), _plane(w, o + depth * n, n, u)]
    drilled = {}
    for d in prism.drills:
        drilled[d.entry] = drilled[d.exit] = _unit(d.axis)
    loops = [(True, prism.outer), *((False, h) for h in prism.holes)]
    sides: list[list[tuple[_Surface, str]]] = []
    for outer, loop in loops:
        row = []
        for i, s in enumerate(loop):
            a0 = at(s.a, 0)
            if s.center is None:
                tangent = _unit(at(s.b, 0) - a0)
                outward = np.cross(tangent, n)
                axis = drilled.get(i) if outer else None
                flip = axis is not None and float(axis @ outward) < 0
                row.append(
                    (
                        _plane(w, a0, -outward if flip else outward, tangent),
                        ".F." if flip else ".T.",
                    )
                )
            else:
                c0 = at(s.center, 0)
                start = at(s.a if s.ccw else s.b, 0)  # the arc runs counter-clockwise from here
                radius = float(np.linalg.norm(a0 - c0))
                row.append((_cylinder(w, c0, n, start - c0, radius), ".T." if s.ccw else ".F."))
        sides.append(row)

    faces: list[int] = []
    side_holes = _drills(
        w, prism.drills, scale=scale, faces=faces, planes={i: sides[0][i][0] for i in drilled}
    )
    bottom_bounds: list[tuple[list[tuple[int, bool]], bool]] = []
    top_bounds: list[tuple[list[tuple[int, bool]], bool]] = []
    for (outer, loop), row in zip(loops, sides, strict=True):
        vb = [w.add(f"VERTEX_POINT('',#{w.point(at(s.a, 0))})") for s in loop]
        vt = [w.add(f"VERTEX_POINT('',#{w.point(at(s.a, 1))})") for s in loop]
        k = len(loop)
        vertical = []
        for i, s in enumerate(loop):
            p = at(s.a, 0)
            vertical.append(
                w.edge(
                    vb[i],
                    vt[i],
                    w.line(p, n),
                    ".T.",
                    [(f, f.line(p, n)) for f in (row[i - 1][0], row[i][0])],
                )
            )
        bottom, top = [], []
        for i, s in enumerate(loop):
            j = (i + 1) % k
            side = row[i][0]
            for level, verts, edges in ((0, vb, bottom), (1, vt, top)):
                a3, b3 = at(s.a, level), at(s.b, level)
                if s.center is None:
                    d = _unit(b3 - a3)
                    curve = w.line(a3, d)
                    on = [(caps[level], caps[level].line(a3, d)), (side, side.line(a3, d))]
                else:
                    c3 = at(s.center, level)
                    radius = float(np.linalg.norm(a3 - c3))
                    curve = w.add(f"CIRCLE('',#{w.axis(c3, n, side.ref)},{_real(radius)})")
                    on = [(f, f.circle(c3, n, side.ref, radius)) for f in (caps[level], side)]
                sense = ".T." if (s.center is None or s.ccw) else ".F."
                edges.append(w.edge(verts[i], verts[j], curve, sense, on))
            # The side face: its loop runs along the bottom edge, up at b, back along the top
            # edge and down at a (counter-clockwise about the outward normal).
            oriented = [
                w.add(f"ORIENTED_EDGE('',*,*,#{bottom[i]},.T.)"),
                w.add(f"ORIENTED_EDGE('',*,*,#{vertical[j]},.T.)"),
                w.add(f"ORIENTED_EDGE('',*,*,#{top[i]},.F.)"),
                w.add(f"ORIENTED_EDGE('',*,*,#{vertical[i]},.F.)"),
            ]
            edge_loop = w.add(f"EDGE_LOOP('',({','.join(f'#{e}' for e in oriented)}))")
            bounds = [w.add(f"FACE_OUTER_BOUND('',#{edge_loop},.T.)")]
            if outer:
                bounds += side_holes.get(i, [])
            listed = ",".join(f"#{b}" for b in bounds)
            faces.append(w.add(f"ADVANCED_FACE('',({listed}),#{side.id},{row[i][1]})"))
        # Caps: the top (normal +n) runs every loop forwards, the bottom (normal -n)
        # backwards, so each outer bound is counter-clockwise about its face's normal.
        top_bounds.append(([(e, True) for e in top], outer))
        bottom_bounds.append(([(e, False) for e in reversed(bottom)], outer))
    for cap, bounds, sense in ((caps[0], bottom_bounds, ".F."), (caps[1], top_bounds, ".T.")):
        ids = []
        for edges, outer in bounds:
            oriented = [
                w.add(f"ORIENTED_EDGE('',*,*,#{e},{'.T.' if fwd else '.F.'})") for e, fwd in edges
            ]
            edge_loop = w.add(f"EDGE_LOOP('',({','.join(f'#{e}' for e in oriented)}))")
            kind = "FACE_OUTER_BOUND" if outer else "FACE_BOUND"
            ids.append(w.add(f"{kind}('',#{edge_loop},.T.)"))
        faces.append(
            w.add(f"ADVANCED_FACE('',({','.join(f'#{b}' for b in ids)}),#{cap.id},{sense})")
        )
    shell = w.add(f"CLOSED_SHELL('',({','.join(f'#{f}' for f in faces)}))")
    return w.add(f"MANIFOLD_SOLID_BREP('',#{shell})")


def _drills(
    w: StepText, drills, *, scale: float, faces: list[int], planes: dict[int, _Surface]
) -> dict[int, list[int]]:
    """Add each drill's two half-cylinder walls to *faces*; the inner bounds (hole loops)
    of the side faces (*planes*, by segment) they pass through."""
    bounds: dict[int, list[int]] = {}
    for d in drills:
        axis = _unit(d.axis)
        helper = np.eye(3)[int(np.argmin(np.abs(axis)))]
        e = _unit(np.cross(axis, helper))
        refs = (e, -e)  # half k starts at refs[k] and turns 180 degrees about the axis
        r = 0.5 * d.diameter / scale
        length = d.length / scale
        c0 = np.asarray(d.center, dtype=np.float64) / scale
        centres = (c0, c0 + axis * length)
        walls = [_cylinder(w, c0, axis, ref, r) for ref in refs]
        corners = [
            [w.add(f"VERTEX_POINT('',#{w.point(c + r * ref)})") for ref in refs] for c in centres
        ]
        arcs = []  # arcs[end][k]: half k's arc at that end, counter-clockwise about the axis
        for end, (c, plane) in enumerate(zip(centres, (planes[d.entry], planes[d.exit]))):
            row = []
            for k, ref in enumerate(refs):
                curve = w.add(f"CIRCLE('',#{w.axis(c, axis, ref)},{_real(r)})")
                on = [(f, f.circle(c, axis, ref, r)) for f in (plane, walls[k])]
                row.append(w.edge(corners[end][k], corners[end][1 - k], curve, ".T.", on))
            arcs.append(row)
        lines = []  # lines[k] at the start of half k, the end of half 1 - k
        for k, ref in enumerate(refs):
            p = c0 + r * ref
            on = [(f, f.line(p, axis)) for f in (walls[k], walls[1 - k])]
            lines.append(w.edge(corners[0][k], corners[1][k], w.line(p, axis), ".T.", on))
        for k in (0, 1):
            # The wall faces the axis (the surface's normal reversed): up at its start, along
            # the far circle, down at its end, back along the near circle.
            oriented = [
                w.add(f"ORIENTED_EDGE('',*,*,#{lines[k]},.T.)"),
                w.add(f"ORIENTED_EDGE('',*,*,#{arcs[1][k]},.T.)"),
                w.add(f"ORIENTED_EDGE('',*,*,#{lines[1 - k]},.F.)"),
                w.add(f"ORIENTED_EDGE('',*,*,#{arcs[0][k]},.F.)"),
            ]
            loop = w.add(f"EDGE_LOOP('',({','.join(f'#{o}' for o in oriented)}))")
            bound = w.add(f"FACE_OUTER_BOUND('',#{loop},.T.)")
            faces.append(w.add(f"ADVANCED_FACE('',(#{bound}),#{walls[k].id},.F.)"))
        # Hole loops run clockwise about their face's outward normal: the entry face's
        # normal is -axis, the exit face's +axis.
        for face, row, forward in ((d.entry, arcs[0], True), (d.exit, arcs[1], False)):
            order = row if forward else row[::-1]
            flag = ".T." if forward else ".F."
            oriented = [w.add(f"ORIENTED_EDGE('',*,*,#{a},{flag})") for a in order]
            loop = w.add(f"EDGE_LOOP('',({','.join(f'#{o}' for o in oriented)}))")
            bounds.setdefault(face, []).append(w.add(f"FACE_BOUND('',#{loop},.T.)"))
    return bounds


def _context(w: StepText, unit: str) -> int:
    """The geometric context declaring *unit* as the length unit; its id."""
    if unit == "mm":
        length = w.add("( LENGTH_UNIT() NAMED_UNIT(*) SI_UNIT(.MILLI.,.METRE.) )")
    elif unit == "m":
        length = w.add("( LENGTH_UNIT() NAMED_UNIT(*) SI_UNIT($,.METRE.) )")
    elif unit == "in":
        mm = w.add("( LENGTH_UNIT() NAMED_UNIT(*) SI_UNIT(.MILLI.,.METRE.) )")
        measure = w.add(f"LENGTH_MEASURE_WITH_UNIT(LENGTH_MEASURE(25.4),#{mm})")
        exponents = w.add("DIMENSIONAL_EXPONENTS(1.,0.,0.,0.,0.,0.,0.)")
        length = w.add(
            f"( CONVERSION_BASED_UNIT('INCH',#{measure}) LENGTH_UNIT() NAMED_UNIT(#{exponents}) )"
        )
    else:
        raise ValueError(f"unit must be one of {', '.join(UNITS)}, got {unit!r}")
    angle = w.add("( NAMED_UNIT(*) PLANE_ANGLE_UNIT() SI_UNIT($,.RADIAN.) )")
    solid_angle = w.add("( NAMED_UNIT(*) SI_UNIT($,.STERADIAN.) SOLID_ANGLE_UNIT() )")
    uncertainty = w.add(
        f"UNCERTAINTY_MEASURE_WITH_UNIT(LENGTH_MEASURE(1.E-07),#{length},"
        "'distance_accuracy_value','confusion accuracy')"
    )
    return w.add(
        "( GEOMETRIC_REPRESENTATION_CONTEXT(3) "
        f"GLOBAL_UNCERTAINTY_ASSIGNED_CONTEXT((#{uncertainty})) "
        f"GLOBAL_UNIT_ASSIGNED_CONTEXT((#{length},#{angle},#{solid_angle})) "
        "REPRESENTATION_CONTEXT('Context #1','3D Context with UNIT and UNCERTAINTY') )"
    )


def _product(w: StepText, name: str, app: int) -> tuple[int, int]:
    """A PRODUCT with its definition; (product_definition, product_definition_shape)."""
    context = w.add(f"PRODUCT_CONTEXT('',#{app},'mechanical')")
    product = w.add(f"PRODUCT({_name(name)},{_name(name)},'',(#{context}))")
    formation = w.add(f"PRODUCT_DEFINITION_FORMATION('','',#{product})")
    pd_context = w.add(f"PRODUCT_DEFINITION_CONTEXT('part definition',#{app},'design')")
    definition = w.add(f"PRODUCT_DEFINITION('design','',#{formation},#{pd_context})")
    shape = w.add(f"PRODUCT_DEFINITION_SHAPE('','',#{definition})")
    w.add(f"PRODUCT_RELATED_PRODUCT_CATEGORY('part',$,(#{product}))")
    return definition, shape


def _application(w: StepText) -> int:
    app = w.add("APPLICATION_CONTEXT('core data for automotive mechanical design processes')")
    w.add(
        f"APPLICATION_PROTOCOL_DEFINITION('international standard','automotive_design',2000,#{app})"
    )
    return app


def _brep_representation(
    w: StepText, solids: Sequence[Prism], *, scale: float, context: int
) -> tuple[int, int]:
    """(representation, its placement axis) of a part made of *solids*."""
    placement = w.axis((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), (1.0, 0.0, 0.0))
    items = [placement, *(_solid(w, s, scale=scale) for s in solids)]
    rep = w.add(
        f"ADVANCED_BREP_SHAPE_REPRESENTATION('',({','.join(f'#{i}' for i in items)}),#{context})"
    )
    return rep, placement


def part_step(solids: Sequence[Prism], *, name: str, unit: str = "mm") -> str:
    """STEP text of one part (product *name*) made of one or more *solids* (mm)."""
    w = StepText()
    app = _application(w)
    context = _context(w, unit)
    _, shape = _product(w, name, app)
    rep, _ = _brep_representation(w, solids, scale=UNITS[unit], context=context)
    w.add(f"SHAPE_DEFINITION_REPRESENTATION(#{shape},#{rep})")
    return w.text(name=name)


def assembly_step(
    children: Sequence[tuple[str, Sequence[Prism], np.ndarray]], *, name: str, unit: str = "mm"
) -> str:
    """STEP text of an assembly *name* of named parts, each placed by a (4, 4) rigid
    ``assembly_from_part`` transform (translation in mm)."""
    w = StepText()
    app = _application(w)
    context = _context(w, unit)
    scale = UNITS[unit]
    root, root_shape = _product(w, name, app)
    axes = [w.axis((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), (1.0, 0.0, 0.0))]
    for _, _, matrix in children:
        m = np.asarray(matrix, dtype=np.float64)
        axes.append(w.axis(m[:3, 3] / scale, m[:3, 2], m[:3, 0]))
    root_rep = w.add(f"SHAPE_REPRESENTATION('',({','.join(f'#{a}' for a in axes)}),#{context})")
    w.add(f"SHAPE_DEFINITION_REPRESENTATION(#{root_shape},#{root_rep})")
    for k, (child_name, solids, _) in enumerate(children, start=1):
        definition, shape = _product(w, child_name, app)
        rep, placement = _brep_representation(w, solids, scale=scale, context=context)
        w.add(f"SHAPE_DEFINITION_REPRESENTATION(#{shape},#{rep})")
        transform = w.add(f"ITEM_DEFINED_TRANSFORMATION('','',#{placement},#{axes[k]})")
        relation = w.add(
            f"( REPRESENTATION_RELATIONSHIP('','',#{rep},#{root_rep}) "
            f"REPRESENTATION_RELATIONSHIP_WITH_TRANSFORMATION(#{transform}) "
            "SHAPE_REPRESENTATION_RELATIONSHIP() )"
        )
        usage = w.add(
            f"NEXT_ASSEMBLY_USAGE_OCCURRENCE('{k}',{_name(child_name)},'',#{root},#{definition},$)"
        )
        placed = w.add(f"PRODUCT_DEFINITION_SHAPE('Placement','Placement of an item',#{usage})")
        w.add(f"CONTEXT_DEPENDENT_SHAPE_REPRESENTATION(#{relation},#{placed})")
    return w.text(name=name)

