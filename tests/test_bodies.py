"""Bodies in any part file: connected pieces, nested ones joined, and the --body choice."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from o3dgrasp.cli import main
from o3dgrasp.errors import InvalidInputError
from o3dgrasp.part import _bodies, load_bodies, load_part, make_part
from o3dgrasp.sources import Geometry
from o3dgrasp.sources.bodies import split_bodies
from o3dgrasp.testing import shapes

from .conftest import write_mesh

SMALL = str(Path(__file__).resolve().parents[1] / "samples/grippers/pad_small.toml")


def _join(*meshes):
    vertices, triangles, offset = [], [], 0
    for v, t in meshes:
        vertices.append(np.asarray(v, float))
        triangles.append(np.asarray(t) + offset)
        offset += len(v)
    return np.concatenate(vertices), np.concatenate(triangles)


def _inward(mesh):
    v, t = mesh
    return v, t[:, ::-1]


BIG = shapes.box((100.0, 100.0, 100.0), center=(50.0, 50.0, 50.0))


def test_two_plates_apart_are_two_bodies_listed_largest_first(tmp_path, capsys):
    a = shapes.plate_with_holes((200.0, 100.0), holes=((50.0, 50.0, 20.0),))
    b = shapes.box((80.0, 60.0, 2.0), center=(40.0, 430.0, 1.0))  # 300 mm beyond a's edge
    path = write_mesh(tmp_path / "two_plates.stl", *_join(b, a))
    assert main(["grasp", path, "-g", SMALL]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err
    assert "holds 2 bodies: 1 (200 x 100 x 2 mm, closed), 2 (80 x 60 x 2 mm, closed)" in err

    bodies = load_bodies(path)
    assert [b.index for b in bodies] == [1, 2] and all(not b.name for b in bodies)
    small = load_part(path, body=2)
    assert small.body == "2" and small.volume_mm3 == pytest.approx(80 * 60 * 2)
    assert np.allclose(small.center_of_gravity_mm, [40.0, 430.0, 1.0])
    big = load_part(path, body="1")
    assert big.volume_mm3 == pytest.approx(200 * 100 * 2 - np.pi * 100 * 2, rel=2e-3)
    with pytest.raises(InvalidInputError, match="no body '3'"):
        load_part(path, body=3)
    assert main(["-q", "grasp", path, "-g", SMALL, "--body", "2", "--max-grasps", "1"]) == 0


def test_a_box_inside_a_box_is_one_body_without_double_mass(tmp_path):
    inner = shapes.box((10.0, 10.0, 10.0), center=(50.0, 50.0, 50.0))
    path = write_mesh(tmp_path / "nested.stl", *_join(BIG, inner))
    (body,) = load_bodies(path)
    part = body.part
    assert part.closed and part.volume_mm3 == pytest.approx(1e6)
    assert len(part.triangles) == 12  # the inner box adds no material: set aside
    assert np.allclose(part.center_of_gravity_mm, [50.0, 50.0, 50.0])


def test_a_void_is_kept_and_a_loose_body_in_it_is_its_own():
    void = _inward(shapes.box((40.0, 40.0, 40.0), center=(50.0, 50.0, 50.0)))
    loose = shapes.box((10.0, 10.0, 10.0), center=(50.0, 50.0, 50.0))
    v, t = _join(BIG, void, loose)
    found = split_bodies(v, t)
    assert [len(b.triangles) for b in found] == [24, 12]
    hollow = make_part(v, t[found[0].triangles])
    assert hollow.closed and hollow.volume_mm3 == pytest.approx(1e6 - 40**3)


def test_a_body_that_pokes_out_of_another_is_separate():
    crossing = shapes.box((10.0, 10.0, 10.0), center=(100.0, 50.0, 50.0))
    assert len(split_bodies(*_join(BIG, crossing))) == 2


def test_a_scan_is_never_split():
    v, t = _join(shapes.box((10.0, 10.0, 1.0)), shapes.box((10.0, 10.0, 1.0), center=(50, 0, 0)))
    (body,) = _bodies(Geometry(v, t, "mm", seen_from=(0.0, 0.0, 1.0)), path="scan")
    assert len(body.part.triangles) == len(t) and body.part.seen_from is not None


def test_one_body_loads_exactly_as_before(tmp_path):
    v, t = shapes.plate_with_holes()
    path = write_mesh(tmp_path / "plate.stl", v, t)
    direct = make_part(*_read_back(path), path=path)
    loaded = load_part(path)
    assert np.array_equal(loaded.vertices_mm, direct.vertices_mm)
    assert np.array_equal(loaded.triangles, direct.triangles)
    assert loaded.body == "" and loaded.plane_normals is None


def _read_back(path):
    from o3dgrasp.sources.mesh import read_mesh

    return read_mesh(path)


def _reference_pieces(vertices, triangles) -> list[set[int]]:
    """Slow and obvious: union-find over vertices with equal coordinates and triangles."""
    parent = list(range(len(vertices)))

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    by_point: dict[tuple, int] = {}
    for i, p in enumerate(map(tuple, vertices)):
        parent[find(i)] = find(by_point.setdefault(p, i))
    for a, b, c in triangles:
        parent[find(a)] = find(b)
        parent[find(b)] = find(c)
    groups: dict[int, set[int]] = {}
    for k, tri in enumerate(triangles):
        groups.setdefault(find(int(tri[0])), set()).add(k)
    return sorted(groups.values(), key=min)


@pytest.mark.parametrize("seed", range(5))
def test_pieces_match_a_union_find_reference(seed):
    """Random scattered triangles on a coarse grid (so many share corners by coordinate),
    spread far apart so that no piece lies inside another."""
    rng = np.random.default_rng(seed)
    vertices = rng.integers(0, 6, size=(60, 3)).astype(float) * 100.0
    triangles = np.array([rng.choice(60, 3, replace=False) for _ in range(25)])
    found = split_bodies(vertices, triangles)
    assert sorted((set(b.triangles.tolist()) for b in found), key=min) == _reference_pieces(
        vertices, triangles
    )
    areas = [b.area for b in found]
    assert areas == sorted(areas, reverse=True)


def test_named_groups_are_split_on_their_own():
    a = shapes.box((10.0, 10.0, 1.0))
    b = shapes.box((10.0, 10.0, 1.0), center=(50.0, 0.0, 0.0))
    c = shapes.box((30.0, 10.0, 1.0), center=(0.0, 80.0, 0.0))
    v, t = _join(a, b, c)
    found = split_bodies(v, t, groups=[("pair", np.arange(24)), ("single", np.arange(24, 36))])
    assert [b.name for b in found] == ["single", "pair#1", "pair#2"]
