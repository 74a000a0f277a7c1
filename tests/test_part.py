"""Loading parts: formats, units, centre of gravity, and every bad input."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from o3dgrasp import InvalidInputError, SourceError, load_part
from o3dgrasp.part import make_part, mesh_properties
from o3dgrasp.testing import shapes

from .conftest import write_mesh


def test_box_volume_and_centre_of_mass():
    v, t = shapes.box((30.0, 20.0, 4.0), center=(5.0, -7.0, 100.0))
    closed, volume, area, cog = mesh_properties(v, t)
    assert closed
    assert volume == pytest.approx(30 * 20 * 4, rel=1e-12)
    assert area == pytest.approx(2 * (30 * 20 + 30 * 4 + 20 * 4), rel=1e-12)
    np.testing.assert_allclose(cog, [5.0, -7.0, 100.0], atol=1e-9)


def test_solid_cog_differs_from_surface_centroid_on_an_l_bracket():
    # Base 80 x 3 and flange 3 x 50 (x-z profile), extruded 150 along y.
    v, t = shapes.l_bracket(length_mm=150, base_mm=80, flange_mm=50, thickness_mm=3)
    part = make_part(v, t)
    base, flange = 80 * 3, 3 * (50 - 3)
    x = (base * 40 + flange * 1.5) / (base + flange)
    z = (base * 1.5 + flange * (3 + 47 / 2)) / (base + flange)
    assert part.closed
    assert part.volume_mm3 == pytest.approx((base + flange) * 150, rel=1e-12)
    np.testing.assert_allclose(part.center_of_gravity_mm, [x, 75.0, z], atol=1e-9)


def test_open_mesh_uses_area_weighted_surface_centroid():
    v, t = shapes.box((10.0, 10.0, 10.0), center=(5.0, 5.0, 5.0))
    top = np.all(v[t][:, :, 2] == 10.0, axis=1)
    part = make_part(v, t[~top])  # an open box: five faces of area 100 each
    assert not part.closed and part.volume_mm3 is None
    np.testing.assert_allclose(
        part.center_of_gravity_mm, [5.0, 5.0, (0 * 100 + 4 * 100 * 5) / 500], atol=1e-12
    )


@pytest.mark.parametrize("suffix", [".stl", ".obj", ".ply", ".off", ".glb", ".gltf", ".STL"])
def test_formats_round_trip(tmp_path, suffix):
    v, t = shapes.plate_with_holes()
    path = write_mesh(tmp_path / f"plate{suffix}", v, t)
    part = load_part(path)
    lo, hi = part.bbox_mm
    np.testing.assert_allclose(lo, [0, 0, 0], atol=1e-4)
    np.testing.assert_allclose(hi, [300, 200, 2], atol=1e-4)
    assert part.closed, "duplicate STL corners must be merged"
    assert part.volume_mm3 == pytest.approx(make_part(v, t).volume_mm3, rel=1e-5)


def test_obj_quads_are_triangulated(tmp_path):
    path = tmp_path / "quad.obj"
    path.write_text("v 0 0 0\nv 15 0 0\nv 15 10 0\nv 0 10 0\nf 1 2 3 4\n")
    part = load_part(path)
    assert len(part.triangles) == 2
    assert part.area_mm2 == pytest.approx(150.0)


@pytest.mark.parametrize(("units", "scale"), [("m", 1000.0), ("in", 25.4), ("mm", 1.0)])
def test_units_scale_to_mm(tmp_path, units, scale):
    v, t = shapes.box((0.3, 0.2, 0.002), center=(0.15, 0.1, 0.001))
    path = write_mesh(tmp_path / "tiny.stl", v, t)
    part = load_part(path, units=units)
    np.testing.assert_allclose(
        np.ptp(part.vertices_mm, axis=0), np.array([0.3, 0.2, 0.002]) * scale, rtol=1e-6
    )
    assert part.units == units and part.mm_per_unit == scale


def test_tiny_part_read_as_mm_warns(tmp_path, caplog):
    path = write_mesh(tmp_path / "tiny.stl", *shapes.box((0.3, 0.2, 0.002)))
    with caplog.at_level(logging.WARNING, logger="o3dgrasp"):
        load_part(path)
    assert any("--units m" in r.getMessage() for r in caplog.records)
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="o3dgrasp"):
        load_part(path, units="m")
    assert not caplog.records


PLY_POINTS = (
    "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
    "property float z\nend_header\n0 0 0\n1 0 0\n0 1 0\n"
)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_vertices_in_a_binary_file(tmp_path, bad):
    v, t = shapes.box((10, 10, 10))
    v[3, 1] = bad
    path = write_mesh(tmp_path / "bad.ply", v, t)
    with pytest.raises(InvalidInputError, match="bad.ply: 1 vertices have NaN or infinite"):
        load_part(path)


def _bad(tmp_path, name, content: bytes | str):
    path = tmp_path / name
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    return path


@pytest.mark.parametrize(
    ("name", "content", "error", "words"),
    [
        ("empty.stl", b"", SourceError, "empty"),
        ("garbage.stl", b"this is not an stl file at all\n" * 3, SourceError, "cannot read"),
        ("garbage.ply", b"ply\nformat nonsense\n", SourceError, "cannot read"),
        ("garbage.obj", b"\x00\x01\x02 binary junk", SourceError, "cannot read"),
        ("points.ply", PLY_POINTS, InvalidInputError, "a PLY without faces is read as a point"),
        ("nan.obj", "v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n", InvalidInputError, "NaN or infinite"),
        ("flat.obj", "v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n", InvalidInputError, "zero area"),
        ("part.step", "ISO-10303-21;", SourceError, "truncated"),
        ("part.igs", "IGES file\n", SourceError, "unsupported format"),
    ],
)
def test_bad_meshes_raise_clear_errors_and_print_nothing(
    tmp_path, capfd, name, content, error, words
):
    path = _bad(tmp_path, name, content)
    with pytest.raises(error) as info:
        load_part(path)
    message = str(info.value)
    assert str(path) in message and words in message
    assert "\n" not in message
    out, err = capfd.readouterr()
    assert out == "" and err == "", "Open3D's console warnings must be captured"


def test_missing_and_directory(tmp_path):
    with pytest.raises(SourceError, match="no such file"):
        load_part(tmp_path / "missing.stl")
    with pytest.raises(SourceError, match="not a regular file"):
        load_part(tmp_path)


def test_unknown_units():
    with pytest.raises(InvalidInputError, match="units"):
        make_part(*shapes.box((1, 1, 1)), units="furlong")


def test_zero_area_slivers_keep_a_closed_mesh_closed():
    """A box whose top edge is split by a collinear vertex: two slivers close the seam.

    The top face's edge from (0, 0, 1) to (2, 0, 1) has a vertex in its middle on the
    front face's side; the front face's two triangles use it, the top face does not, so a
    zero-area triangle (the three collinear corners) joins them.  Dropping it first would
    leave the seam open and call the box open.
    """
    v, t = shapes.box((2.0, 2.0, 1.0), center=(1.0, 1.0, 0.5))
    v = np.asarray(v, float)
    t = np.asarray(t, np.int64)
    # Find the front face (y = 0) triangles and the edge (0,0,1)-(2,0,1).
    a = int(np.flatnonzero((v == [0.0, 0.0, 1.0]).all(1))[0])
    b = int(np.flatnonzero((v == [2.0, 0.0, 1.0]).all(1))[0])
    m = len(v)
    v = np.vstack([v, [[1.0, 0.0, 1.0]]])
    front = [i for i, tri in enumerate(t) if set(tri) >= {a, b} and (v[tri][:, 1] == 0).all()]
    assert len(front) == 1  # the front triangle along that edge
    tri = t[front[0]]
    c = int(next(x for x in tri if x not in (a, b)))
    # Replace it by two triangles through the midpoint m, same winding as (a, b, c) ordered.
    order = list(tri)
    ia, ib = order.index(a), order.index(b)
    if (ib - ia) % 3 == 1:  # the triangle runs a -> b
        new = [[a, m, c], [m, b, c]]
        sliver = [b, m, a]  # the other side of the edge a->b, reversed: b -> m -> a
    else:  # it runs b -> a
        new = [[b, m, c], [m, a, c]]
        sliver = [a, m, b]
    t = np.vstack([np.delete(t, front[0], axis=0), new, [sliver]])
    part = make_part(v, t)
    assert part.closed
    assert part.volume_mm3 == pytest.approx(4.0)
