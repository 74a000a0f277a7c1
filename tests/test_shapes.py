"""Tests of o3dgrasp.testing.shapes: closed, outward, exact test geometry (and the sample writer)."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

from o3dgrasp.part import is_closed
from o3dgrasp.testing import shapes

pytest.importorskip("mapbox_earcut")

REPO = Path(__file__).resolve().parents[1]


def _open3d():
    from o3dgrasp._open3d import import_open3d

    return import_open3d()


def _shoelace(points) -> float:
    p = np.asarray(points, dtype=np.float64)
    return abs(
        0.5 * float(np.dot(p[:, 0], np.roll(p[:, 1], -1)) - np.dot(np.roll(p[:, 0], -1), p[:, 1]))
    )


def _signed_volume(vertices, triangles) -> float:
    """Sum of the signed tetrahedra (origin, a, b, c): > 0 for a closed, outward mesh."""
    v = np.asarray(vertices, dtype=np.float64)
    a, b, c = (v[np.asarray(triangles)[:, k]] for k in range(3))
    return float(np.sum(a * np.cross(b, c)) / 6.0)


def _ngon_area(diameter, n=64) -> float:
    r = 0.5 * diameter
    return 0.5 * n * r * r * math.sin(2 * math.pi / n)


def _check_mesh(vertices, triangles, *, volume, bbox_min, bbox_max):
    v, t = vertices, triangles
    assert v.dtype == np.float64 and v.ndim == 2 and v.shape[1] == 3
    assert t.dtype == np.int64 and t.ndim == 2 and t.shape[1] == 3
    assert t.min() >= 0 and t.max() < len(v)
    assert len(np.unique(t)) == len(v), "unused vertices"
    assert len(np.unique(v, axis=0)) == len(v), "duplicate vertices"
    assert is_closed(t)
    cross = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
    area = 0.5 * np.linalg.norm(cross, axis=1)
    assert area.min() > 1e-6, "degenerate triangle"
    vol = _signed_volume(v, t)
    assert vol > 0
    assert vol == pytest.approx(volume, rel=1e-6)
    np.testing.assert_allclose(v.min(axis=0), bbox_min, atol=1e-9)
    np.testing.assert_allclose(v.max(axis=0), bbox_max, atol=1e-9)


# --------------------------------------------------------------------------- outlines


def test_circle_and_rectangle():
    c = shapes.circle((10.0, -5.0), 20.0, segments=64)
    assert c.shape == (64, 2)
    np.testing.assert_allclose(np.linalg.norm(c - [10.0, -5.0], axis=1), 10.0)
    assert _shoelace(c) == pytest.approx(_ngon_area(20.0))
    r = shapes.rectangle((1.0, 2.0), (4.0, 6.0))
    assert r.shape == (4, 2)
    np.testing.assert_allclose(r.min(axis=0), [-1.0, -1.0])
    np.testing.assert_allclose(r.max(axis=0), [3.0, 5.0])
    with pytest.raises(ValueError, match="segments"):
        shapes.circle((0, 0), 10.0, segments=2)
    with pytest.raises(ValueError, match="diameter_mm"):
        shapes.circle((0, 0), -1.0)


# --------------------------------------------------------------------------- builders


def test_box():
    v, t = shapes.box((10.0, 20.0, 30.0), center=(1.0, 2.0, 3.0))
    assert v.shape == (8, 3) and t.shape == (12, 3)
    _check_mesh(v, t, volume=6000.0, bbox_min=[-4, -8, -12], bbox_max=[6, 12, 18])


def test_extrude_polygon_any_winding_and_z0():
    outer = shapes.rectangle((0, 0), (40, 30))[::-1]  # clockwise on purpose
    hole_ccw = shapes.circle((-8, 0), 10, segments=32)
    hole_cw = shapes.rectangle((10, 5), (6, 4))[::-1]
    v, t = shapes.extrude_polygon(outer, [hole_ccw, hole_cw], thickness_mm=3.0, z0_mm=-1.5)
    area = 40 * 30 - _shoelace(hole_ccw) - 24
    _check_mesh(v, t, volume=3.0 * area, bbox_min=[-20, -15, -1.5], bbox_max=[20, 15, 1.5])
    # The top cap faces +z, the bottom cap -z.
    cross = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
    z = v[t].mean(axis=1)[:, 2]
    assert np.all(cross[np.isclose(z, 1.5), 2] > 0)
    assert np.all(cross[np.isclose(z, -1.5), 2] < 0)


def test_extrude_polygon_drops_closing_and_collinear_points():
    outer = [(0, 0), (5, 0), (10, 0), (10, 10), (10, 10), (0, 10), (0, 0)]
    v, t = shapes.extrude_polygon(outer, thickness_mm=1.0)
    assert len(v) == 8
    _check_mesh(v, t, volume=100.0, bbox_min=[0, 0, 0], bbox_max=[10, 10, 1])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"outer": [(0, 0), (1, 0)], "thickness_mm": 1.0}, "outer"),
        ({"outer": [(0, 0), (1, 0), (float("nan"), 1)], "thickness_mm": 1.0}, "outer"),
        ({"outer": [(0, 0), (1, 0), (2, 0)], "thickness_mm": 1.0}, "outer"),
        ({"outer": [(0, 0), (1, 0), (0, 1)], "thickness_mm": 0.0}, "thickness_mm"),
        ({"outer": [(0, 0), (1, 0), (0, 1)], "thickness_mm": -2.0}, "thickness_mm"),
        ({"outer": [(0, 0), (1, 0), (0, 1)], "thickness_mm": float("nan")}, "thickness_mm"),
        ({"outer": [(0, 0), (1, 0), (0, 1)], "thickness_mm": 1.0, "z0_mm": float("nan")}, "z0_mm"),
        ({"outer": np.zeros((4, 3)), "thickness_mm": 1.0}, "outer"),
        (
            {"outer": [(0, 0), (9, 0), (0, 9)], "holes": [[(1, 1), (2, 1)]], "thickness_mm": 1.0},
            r"holes\[0\]",
        ),
        (
            {
                "outer": [(0, 0), (9, 0), (0, 9)],
                "holes": [[(1, 1), (2, np.nan), (1, 2)]],
                "thickness_mm": 1.0,
            },
            r"holes\[0\]",
        ),
        (
            {
                "outer": [(0, 0), (9, 0), (0, 9)],
                "holes": [[(8, 8), (9, 8), (8, 9)]],
                "thickness_mm": 1.0,
            },
            r"holes\[0\]",
        ),
        (
            {
                "outer": [(0, 0), (9, 0), (9, 9), (0, 9)],
                "holes": [shapes.rectangle((4, 4), (4, 4)), shapes.rectangle((5, 5), (1, 1))],
                "thickness_mm": 1.0,
            },
            "holes",
        ),
    ],
)
def test_extrude_polygon_validation(kwargs, match):
    outer = kwargs.pop("outer")
    with pytest.raises(ValueError, match=match):
        shapes.extrude_polygon(outer, **kwargs)


def test_extrude_profile_validation():
    with pytest.raises(ValueError, match="profile"):
        shapes.extrude_profile([(0, 0), (1, 1)], length_mm=5.0)
    with pytest.raises(ValueError, match="length_mm"):
        shapes.extrude_profile([(0, 0), (1, 0), (0, 1)], length_mm=0.0)


def test_extrude_profile_axes():
    # A right triangle in x-z (legs 4 along x, 3 along z), extruded 10 mm along +y.
    v, t = shapes.extrude_profile([(0, 0), (4, 0), (0, 3)], length_mm=10.0)
    _check_mesh(v, t, volume=60.0, bbox_min=[0, 0, 0], bbox_max=[4, 10, 3])


def test_plate_with_holes_default():
    v, t = shapes.plate_with_holes()
    holes = shapes.DEFAULT_PLATE_HOLES
    assert 5 <= len(holes) <= 7
    assert all(10 <= d <= 40 for _, _, d in holes)
    area = 300 * 200 - sum(_shoelace(shapes.circle((x, y), d)) for x, y, d in holes)
    _check_mesh(v, t, volume=area * 2.0, bbox_min=[0, 0, 0], bbox_max=[300, 200, 2])
    # Asymmetric on purpose: no mirror image about the plate's centre lines matches.
    centres = np.array([(x, y, d) for x, y, d in holes])
    for axis in (0, 1):
        mirrored = centres.copy()
        mirrored[:, axis] = (300, 200)[axis] - mirrored[:, axis]
        assert {tuple(c) for c in mirrored} != {tuple(c) for c in centres}


def test_plate_with_holes_custom():
    v, t = shapes.plate_with_holes(
        (100, 50), thickness_mm=1.5, holes=[(20, 25, 10), (70, 20, 8)], segments=16
    )
    area = (
        5000
        - _shoelace(shapes.circle((0, 0), 10, segments=16))
        - _shoelace(shapes.circle((0, 0), 8, segments=16))
    )
    _check_mesh(v, t, volume=1.5 * area, bbox_min=[0, 0, 0], bbox_max=[100, 50, 1.5])
    v, t = shapes.plate_with_holes((10, 20), holes=())
    _check_mesh(v, t, volume=400.0, bbox_min=[0, 0, 0], bbox_max=[10, 20, 2])
    with pytest.raises(ValueError, match="holes"):
        shapes.plate_with_holes((100, 50), holes=[(95, 25, 20)])


def test_hexagon_plate():
    v, t = shapes.hexagon_plate()
    af = 120.0
    hex_area = math.sqrt(3) / 2 * af * af
    holes = sum(_shoelace(shapes.circle((x, y), d)) for x, y, d in shapes.DEFAULT_HEXAGON_HOLES)
    half_x = af / math.sqrt(3)
    _check_mesh(
        v,
        t,
        volume=(hex_area - holes) * 2.0,
        bbox_min=[-half_x, -60, 0],
        bbox_max=[half_x, 60, 2],
    )


@pytest.mark.parametrize("rounded", [True, False])
def test_rect_plate_with_slots(rounded):
    v, t = shapes.rect_plate_with_slots(rounded=rounded)
    slot_area = 0.0
    for _, _, length, width in shapes.DEFAULT_SLOTS:
        if rounded:  # a rectangle plus a 64-gon (two half 64-gons)
            slot_area += (length - width) * width + _ngon_area(width)
        else:
            slot_area += length * width
    _check_mesh(
        v, t, volume=(200 * 120 - slot_area) * 2.0, bbox_min=[0, 0, 0], bbox_max=[200, 120, 2]
    )
    assert len(shapes.DEFAULT_SLOTS) == 2


def test_l_bracket():
    v, t = shapes.l_bracket()
    volume = (80 * 3 + (50 - 3) * 3) * 150
    _check_mesh(v, t, volume=volume, bbox_min=[0, 0, 0], bbox_max=[80, 150, 50])
    with pytest.raises(ValueError, match="thickness_mm"):
        shapes.l_bracket(thickness_mm=60)


def test_ribbed_plate():
    v, t = shapes.ribbed_plate()
    volume = (200 * 2 + 3 * 4 * 6) * 150
    _check_mesh(v, t, volume=volume, bbox_min=[0, 0, 0], bbox_max=[200, 150, 8])
    # Ribs flush with the plate edges are fine (collinear corners are merged).
    v, t = shapes.ribbed_plate(size_xy=(40, 10), rib_positions_mm=(2, 38))
    _check_mesh(v, t, volume=(40 * 2 + 2 * 4 * 6) * 10, bbox_min=[0, 0, 0], bbox_max=[40, 10, 8])
    with pytest.raises(ValueError, match="rib_positions_mm"):
        shapes.ribbed_plate(rib_positions_mm=(50, 52))
    with pytest.raises(ValueError, match="rib_positions_mm"):
        shapes.ribbed_plate(rib_positions_mm=(199,))


def test_card_guide():
    v, t = shapes.card_guide()
    w, h, th, length = 55.0, 18.0, 1.5, 256.0
    volume = th * (w + 2 * h - 2 * th) * length  # base + 2 walls + 2 lips, unfolded
    _check_mesh(v, t, volume=volume, bbox_min=[0, 0, 0], bbox_max=[55, 256, 18])


def test_narrow_strip():
    v, t = shapes.narrow_strip()
    _check_mesh(v, t, volume=300 * 25 * 2, bbox_min=[0, 0, 0], bbox_max=[300, 25, 2])


def test_revolve_profile_cup():
    profile = [(0, -50), (15, -50), (15, -10), (12.5, -10), (12.5, 0), (0, 0)]
    v, t = shapes.revolve_profile(profile, segments=64)
    volume = _ngon_area(30) * 40 + _ngon_area(25) * 10
    _check_mesh(v, t, volume=volume, bbox_min=[-15, -15, -50], bbox_max=[15, 15, 0])


# --------------------------------------------------------------------------- transforms


def test_random_rigid_transform():
    rng = np.random.default_rng(7)
    for _ in range(50):
        m = shapes.random_rigid_transform(rng)
        assert m.shape == (4, 4)
        r = m[:3, :3]
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(r) == pytest.approx(1.0)
        assert np.all(np.abs(m[:3, 3]) <= 500.0)
        np.testing.assert_array_equal(m[3], [0, 0, 0, 1])
    np.testing.assert_array_equal(
        shapes.random_rigid_transform(3), shapes.random_rigid_transform(3)
    )


def test_transform_round_trip_keeps_volume():
    rng = np.random.default_rng(1)
    v, t = shapes.plate_with_holes()
    m = shapes.random_rigid_transform(rng)
    moved = shapes.transform_vertices(v, m)
    assert not np.allclose(moved, v)
    back = shapes.transform_vertices(moved, np.linalg.inv(m))
    np.testing.assert_allclose(back, v, atol=1e-9)
    assert _signed_volume(moved, t) == pytest.approx(_signed_volume(v, t), rel=1e-9)
    with pytest.raises(ValueError, match="matrix"):
        shapes.transform_vertices(v, np.eye(3))
    with pytest.raises(ValueError, match="vertices"):
        shapes.transform_vertices(v[:, :2], np.eye(4))


# --------------------------------------------------------------------------- mesh checks


def test_is_closed_rejects_open_and_flipped():
    # The builders guard their meshes with the core's check (o3dgrasp.part.is_closed).
    v, t = shapes.box((1, 1, 1))
    assert is_closed(t)
    assert not is_closed(t[:-1])  # a hole
    flipped = t.copy()
    flipped[0] = flipped[0, ::-1]
    assert not is_closed(flipped)  # inconsistent orientation
    assert not is_closed(np.vstack([t, t]))  # every edge used twice
    assert _signed_volume(v, t) == pytest.approx(1.0)
    assert _signed_volume(v, t[:, ::-1]) == pytest.approx(-1.0)


# --------------------------------------------------------------------------- open3d


def test_stl_round_trip(tmp_path):
    o3d = _open3d()
    v, t = shapes.card_guide()
    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(v), o3d.utility.Vector3iVector(t))
    mesh.compute_triangle_normals()
    path = tmp_path / "part.stl"
    assert o3d.io.write_triangle_mesh(str(path), mesh, write_ascii=False)
    assert path.read_bytes()[:5] != b"solid"  # binary STL
    back = o3d.io.read_triangle_mesh(str(path))
    assert len(back.triangles) == len(t)
    bv = np.asarray(back.vertices)
    np.testing.assert_allclose(bv.min(axis=0), v.min(axis=0), atol=1e-4)  # float32 in STL
    np.testing.assert_allclose(bv.max(axis=0), v.max(axis=0), atol=1e-4)
    back.merge_close_vertices(1e-6)
    assert back.is_watertight()


def test_make_samples_writes_every_file(tmp_path, capsys):
    spec = importlib.util.spec_from_file_location(
        "make_samples", REPO / "tools" / "make_samples.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)  # nothing runs at import
    assert capsys.readouterr().out == ""
    assert module.main(["--out-dir", str(tmp_path)]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    expected = [tmp_path / "parts" / n for n in module.PARTS] + [
        tmp_path / "grippers" / "cup_mesh.stl"
    ]
    assert len(lines) == len(expected) == 8
    o3d = _open3d()
    for path in expected:
        assert path.is_file() and 0 < path.stat().st_size < 1_000_000
        mesh = o3d.io.read_triangle_mesh(str(path))
        assert path.stat().st_size == 84 + 50 * len(mesh.triangles)  # binary STL
    cup = np.asarray(o3d.io.read_triangle_mesh(str(expected[-1])).vertices)
    np.testing.assert_allclose(cup.min(axis=0), [-15, -15, -50], atol=1e-4)
    np.testing.assert_allclose(cup.max(axis=0), [15, 15, 0], atol=1e-4)
    plate = np.asarray(o3d.io.read_triangle_mesh(str(tmp_path / "parts/plate_holes.stl")).vertices)
    np.testing.assert_allclose(plate.max(axis=0) - plate.min(axis=0), [300, 200, 2], atol=1e-4)
