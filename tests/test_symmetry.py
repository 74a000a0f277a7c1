"""The symmetry group of a part mesh: known groups, a brute-force reference, invariance."""

from __future__ import annotations

import functools
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from o3dgrasp._open3d import import_open3d
from o3dgrasp.errors import InvalidInputError
from o3dgrasp.locating.symmetry import Symmetry, symmetry_group
from o3dgrasp.part import load_part
from o3dgrasp.testing import meshes, parts

ROOT = Path(__file__).resolve().parents[1]
#: Each sample part's group size at the default tolerance: the hexagon's three small holes
#: lie within 0.1 mm of mirror symmetry (test_hex_plate_sample_...); the strip and the
#: slotted plate have the three half turns; the ribs (on top) and the channel (open at
#: the top) keep only the half turn about the vertical; the rest have none.
SAMPLE_PARTS = {
    "hex_plate": 2,
    "narrow_strip": 4,
    "rect_plate_slots": 4,
    "ribbed_plate": 2,
    "l_bracket": 1,
    "plate_holes": 1,
    "card_guide": 2,
}


# --------------------------------------------------------------------------- helpers


def _ring_holes(count: int, *, radius_mm: float, turn_rad: float = 0.0, diameter_mm=8.0):
    """A central 30 mm hole and *count* holes evenly round it, the first at *turn_rad*."""
    angle = turn_rad + 2.0 * np.pi * np.arange(count) / count
    ring = [(radius_mm * math.cos(a), radius_mm * math.sin(a), diameter_mm) for a in angle]
    return [(0.0, 0.0, 30.0), *ring]


def _pinwheel(*, thickness_mm: float = 3.0):
    """A plate with a 3-fold, chiral outline: turns by 120 degrees, no in-plane mirror."""
    angle = np.radians([0.0, 40.0, 120.0, 160.0, 240.0, 280.0])
    radius = np.array([50.0, 30.0, 50.0, 30.0, 50.0, 30.0])
    outline = np.column_stack([radius * np.cos(angle), radius * np.sin(angle)])
    return meshes.extrude_polygon(outline, thickness_mm=thickness_mm)


def _gear(teeth: int):
    """A plate whose outline alternates between two radii: *teeth*-fold with mirrors."""
    k = np.arange(2 * teeth)
    radius = np.where(k % 2 == 0, 50.0, 45.0)
    angle = np.pi * k / teeth
    outline = np.column_stack([radius * np.cos(angle), radius * np.sin(angle)])
    return meshes.extrude_polygon(outline, thickness_mm=3.0)


def _disc():
    return meshes.extrude_polygon(meshes.circle((0.0, 0.0), 100.0), thickness_mm=2.0)


def _sample_part(name: str):
    part = load_part(ROOT / "samples" / "parts" / f"{name}.stl")
    return part.vertices_mm, part.triangles


def _random_surface_points(v, t, count: int = 200, *, most_vertices: int = 200, seed: int = 2024):
    """(N, 3) points uniform on the surface (random triangles by area, uniform inside),
    then up to *most_vertices* vertices, evenly by index: a sampler independent of the
    module's."""
    rng = np.random.default_rng(seed)
    a, b, c = (v[t[:, k]] for k in range(3))
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    pick = rng.choice(len(t), size=count, p=area / area.sum())
    r1, r2 = np.sqrt(rng.random(count))[:, None], rng.random(count)[:, None]
    inside = (1 - r1) * a[pick] + r1 * (1 - r2) * b[pick] + r1 * r2 * c[pick]
    corners = np.unique(t)
    corners = corners[np.unique(np.linspace(0, len(corners) - 1, most_vertices).astype(int))]
    return np.vstack([inside, v[corners]])


def _distance(v, t, points) -> np.ndarray:
    """Open3D's distance of each point to the mesh, computed about the vertices' mean.

    Open3D 0.20 measures in float32 and overstates the distance beside long, thin
    triangles (by up to 0.2 mm for points on the sample plate's caps): use it through
    :func:`_within`, which re-measures what it puts beyond a limit.
    """
    o3d = import_open3d()
    ref = v.mean(axis=0)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles((v - ref).astype(np.float32), t.astype(np.uint32))
    query = np.ascontiguousarray(points - ref, dtype=np.float32)
    return scene.compute_distance(o3d.core.Tensor(query)).numpy()


def _exact_distance(v, t, points, limit: float) -> np.ndarray:
    """Float64 distance of each point to the triangles within *limit* of it (inf if none):
    the foot on the plane if its barycentric coordinates are all >= 0, else the nearest
    edge point.  Triangles are first picked by their plane and bounding sphere."""
    corners = v[t]
    centre = corners.mean(axis=1)
    reach = np.linalg.norm(corners - centre[:, None], axis=2).max(axis=1) + limit
    gap2 = (points**2).sum(1)[:, None] + (centre**2).sum(1)[None] - 2.0 * points @ centre.T
    normal = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    normal /= np.maximum(np.linalg.norm(normal, axis=1), 1e-300)[:, None]
    height = np.abs(points @ normal.T - np.einsum("ij,ij->i", normal, centre)[None])
    which, tri = np.nonzero((gap2 <= reach[None] ** 2 + 1e-9) & (height <= limit + 1e-9))
    p, (a, b, c) = points[which], (corners[tri, k] for k in range(3))
    e1, e2, w = b - a, c - a, p - a
    g11, g12, g22 = (np.einsum("ij,ij->i", x, y) for x, y in ((e1, e1), (e1, e2), (e2, e2)))
    r1, r2 = np.einsum("ij,ij->i", w, e1), np.einsum("ij,ij->i", w, e2)
    det = g11 * g22 - g12 * g12
    ok = det > 0
    det = np.where(ok, det, 1.0)
    s, u = (g22 * r1 - g12 * r2) / det, (g11 * r2 - g12 * r1) / det  # w ~ s e1 + u e2
    foot = a + s[:, None] * e1 + u[:, None] * e2
    d = np.where(ok & (s >= 0) & (u >= 0) & (s + u <= 1), np.linalg.norm(p - foot, axis=1), np.inf)
    for x, y in ((a, b), (b, c), (c, a)):
        along = np.clip(
            np.einsum("ij,ij->i", p - x, y - x) / np.einsum("ij,ij->i", y - x, y - x), 0, 1
        )
        d = np.minimum(d, np.linalg.norm(p - x - along[:, None] * (y - x), axis=1))
    best = np.full(len(points), np.inf)
    np.minimum.at(best, which, d)
    return best


def _within(v, t, points, limit: float) -> np.ndarray:
    """(K,) bool: does every point of each set in (K, N, 3) lie within *limit* of the mesh?

    Open3D's distances first; the points it puts beyond the limit are measured again
    exactly (:func:`_exact_distance`), the farthest of each set first.
    """
    k, n = points.shape[:2]
    d = _distance(v, t, points.reshape(-1, 3)).reshape(k, n)
    farthest = np.argmax(d, axis=1)
    ok = d <= limit
    rows = np.flatnonzero(~ok.all(axis=1))
    ok[rows, farthest[rows]] = _exact_distance(v, t, points[rows, farthest[rows]], limit) <= limit
    rows = rows[ok[rows, farthest[rows]]]
    r, c = np.nonzero(~ok[rows])
    ok[rows[r], c] = _exact_distance(v, t, points[rows[r], c], limit) <= limit
    return ok.all(axis=1)


def _moved(points, motions) -> np.ndarray:
    """(K, N, 3): every point moved by every 4 x 4 motion."""
    return points @ motions[:, :3, :3].transpose(0, 2, 1) + motions[:, None, :3, 3]


def _rotation_gap_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(K, L) angle in degrees of the rotation between each of a (K, 3, 3) and b (L, 3, 3).

    ``|A - B| = 2 sqrt(2) sin(angle / 2)`` (Frobenius), accurate for small angles too.
    """
    diff = np.linalg.norm(a[:, None] - b[None], axis=(2, 3)) / (2.0 * np.sqrt(2.0))
    return np.degrees(2.0 * np.arcsin(np.clip(diff, 0.0, 1.0)))


def _solid_principal_frame(v, t):
    """Centre of mass and principal axes (columns) of the enclosed solid, from signed
    tetrahedra: a second, independent route to the axes a symmetry must keep."""
    ref = v.mean(axis=0)
    a, b, c = (v[t[:, k]] - ref for k in range(3))
    vol = np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0
    s = a + b + c
    centre = (vol @ s) / (4.0 * vol.sum())
    second = sum(np.einsum("m,mi,mj->ij", vol, q, q) for q in (a, b, c, s)) / 20.0
    cov = second / vol.sum() - np.outer(centre, centre)
    return ref + centre, np.linalg.eigh(cov)[1]


#: The reference's grid: steps of 0.02 degrees, searched at 1, 0.1 and 0.02 degrees.
FINE_DEG = 0.02
LEVEL_STEPS = (50, 5, 1)
TURN_STEPS, FLIP_STEPS = round(360 / FINE_DEG), round(180 / FINE_DEG)


def _grid_rotations(axes, family, index) -> np.ndarray:
    """(K, 3, 3) grid rotations: family 0, 1, 2 turns by ``index`` fine steps about
    principal axis 0, 1, 2; family 3, 4, 5 half turns about the axis at ``index`` fine
    steps in the principal plane of axes (0, 1), (1, 2), (2, 0)."""
    angle = np.radians(index * FINE_DEG)
    turn = family < 3
    rotvec = np.empty((len(index), 3))
    rotvec[turn] = angle[turn, None] * axes[:, family[turn]].T
    i = family[~turn] - 3
    a, b = axes[:, i].T, axes[:, (i + 1) % 3].T
    rotvec[~turn] = np.pi * (np.cos(angle[~turn])[:, None] * a + np.sin(angle[~turn])[:, None] * b)
    return Rotation.from_rotvec(rotvec).as_matrix()


def _brute_force_group(v, t, tolerance_mm: float) -> np.ndarray:
    """(K, 3, 3) every rotation of a fine grid that fits the surface (slow reference).

    A symmetry keeps the solid's centre of mass and maps its principal axes onto
    principal axes; for parts without three equal moments it is therefore a turn about a
    principal axis or a half turn about an axis perpendicular to one.  The grid holds
    these in steps of 0.02 degrees (turn angle or flip-axis angle): 81 000 rotations
    about the centre of mass, searched coarse to fine (branch and bound).  At grid
    spacing ``h`` every symmetry lies within ``h`` of rotation of a grid rotation, which
    therefore moves no point more than ``reach x h`` farther from the surface (reach: the
    farthest surface point from the centre).  So at 1 and then 0.1 degree spacing the
    grid rotations are tried on 8, then 64 random surface points with the tolerance
    widened by that much, and only the neighbourhoods of those kept are refined; at 0.02
    degrees they are tried on 8, 64, then all of 200 points and 200 vertices (in random
    order) with the tolerance itself.  A symmetry that fits with less than
    ``reach x 0.02 degrees`` to spare (0.05 mm at 150 mm) may be missed.
    """
    centre, axes = _solid_principal_frame(v, t)
    points = _random_surface_points(v, t)
    points = points[np.random.default_rng(1).permutation(len(points))]  # vertices early too
    reach = float(np.linalg.norm(points - centre, axis=1).max())

    def fits(family, index, count, slack):
        rotations = _grid_rotations(axes, family, index)
        motions = np.tile(np.eye(4), (len(rotations), 1, 1))
        motions[:, :3, :3] = rotations
        motions[:, :3, 3] = centre - rotations @ centre
        keep = _within(v, t, _moved(points[:count], motions), tolerance_mm + slack)
        return family[keep], index[keep]

    coarse = np.arange(0, TURN_STEPS, LEVEL_STEPS[0])
    family = np.repeat(np.arange(6), [len(coarse)] * 3 + [len(coarse) // 2] * 3)
    index = np.concatenate([coarse] * 3 + [coarse[: len(coarse) // 2]] * 3)
    for level, step in enumerate(LEVEL_STEPS):
        if level:  # the finer grid points that may be nearest to a symmetry
            wider = LEVEL_STEPS[level - 1]
            reach_steps = -(-(wider + step) // (2 * step))
            near = index[:, None] + step * np.arange(-reach_steps, reach_steps + 1)
            period = np.where(family < 3, TURN_STEPS, FLIP_STEPS)[:, None]
            key = np.unique(family[:, None] * TURN_STEPS + near % period)
            family, index = key // TURN_STEPS, key % TURN_STEPS
        last = level == len(LEVEL_STEPS) - 1
        slack = 0.0 if last else reach * np.radians(step * FINE_DEG)
        for count in (8, 64, len(points)) if last else (8, 64):
            family, index = fits(family, index, count, slack)
    found = _grid_rotations(axes, family, index)
    # The identity and the half turns about principal axes are in several families.
    first = np.argmax(_rotation_gap_deg(found, found) < 1e-3, axis=1)
    return found[first == np.arange(len(found))]


def _clusters(linked: np.ndarray) -> np.ndarray:
    """Connected components of a symmetric (K, K) bool adjacency: a label per node."""
    label = np.arange(len(linked))
    while True:  # every node takes the smallest label among its neighbours
        smaller = np.where(linked, label[None], len(label)).min(axis=1)
        if np.array_equal(smaller, label):
            return label
        label = smaller


def _assert_same_motions(expected: np.ndarray, got: np.ndarray, *, atol: float):
    assert len(expected) == len(got)
    gap = np.abs(expected[:, None] - got[None]).max(axis=(2, 3))
    assert gap.min(axis=1).max() <= atol  # each expected motion is one of ours
    assert gap.min(axis=0).max() <= atol  # and each of ours is expected


# --------------------------------------------------------------------------- known groups


@pytest.mark.parametrize(
    ("name", "build", "count"),
    [
        ("plain strip", lambda: meshes.box((100.0, 30.0, 4.0)), 4),
        ("square plate", lambda: meshes.box((100.0, 100.0, 2.0)), 8),
        ("cube", lambda: meshes.box((50.0, 50.0, 50.0)), 24),
        ("regular hexagon", lambda: parts.hexagon_plate(holes=()), 12),
        (
            "hexagon, six holes on its corners' rays",
            lambda: parts.hexagon_plate(holes=_ring_holes(6, radius_mm=38.0)),
            12,
        ),
        (
            "hexagon, six holes turned off its mirror lines",
            lambda: parts.hexagon_plate(holes=_ring_holes(6, radius_mm=38.0, turn_rad=0.3)),
            6,
        ),
        (
            "hexagon, three holes",
            lambda: parts.hexagon_plate(holes=_ring_holes(3, radius_mm=38.0)),
            6,
        ),
        (
            "pentagon",
            lambda: meshes.extrude_polygon(
                meshes.circle((0, 0), 100.0, segments=5), thickness_mm=3.0
            ),
            10,
        ),
        ("chiral 3-fold outline", _pinwheel, 3),
        ("30-tooth gear (an order above 24)", lambda: _gear(30), 60),
        ("plate, one off-centre hole", lambda: parts.plate_with_holes(holes=((40, 50, 20),)), 1),
        (
            "plate, two holes in point symmetry",
            lambda: parts.plate_with_holes(holes=((100, 60, 20), (200, 140, 20))),
            2,
        ),
        ("L-bracket, equal flanges", lambda: parts.l_bracket(base_mm=60.0, flange_mm=60.0), 2),
        ("L-bracket, unequal flanges", parts.l_bracket, 1),
    ],
)
def test_known_groups(name, build, count):
    v, t = build()
    group = symmetry_group(v, t)
    assert group.count == count, name
    assert group.continuous_axis is None
    np.testing.assert_array_equal(group.motions[0], np.eye(4))


def test_plain_strip_turns_half_about_each_of_its_axes():
    v, t = meshes.box((100.0, 30.0, 4.0), center=(10.0, -5.0, 3.0))
    group = symmetry_group(v, t)
    np.testing.assert_allclose(group.centre_mm, [10.0, -5.0, 3.0], atol=1e-12)
    # Identity, then the three half turns, sorted by axis: z, y, x (x, y, z of the axis).
    expected = [
        np.eye(3),
        np.diag([-1.0, -1.0, 1.0]),
        np.diag([-1.0, 1.0, -1.0]),
        np.diag([1.0, -1.0, -1.0]),
    ]
    np.testing.assert_allclose(group.motions[:, :3, :3], expected, atol=1e-12)


def test_regular_hexagon_flips_lie_on_its_mirror_lines():
    """The flips' axes are found: through the corners (0, 60, 120 degrees) and the
    edge midpoints (30, 90, 150 degrees), also when the hexagon is turned in its plane."""
    turn = np.eye(4)
    turn[:3, :3] = Rotation.from_euler("z", 17.3, degrees=True).as_matrix()
    v, t = parts.hexagon_plate(holes=())
    group = symmetry_group(meshes.transform_vertices(v, turn), t)
    r = group.motions[:, :3, :3]
    flips = r[r[:, 2, 2] < 0]  # z -> -z
    assert len(flips) == 6
    twice_uu = flips + np.eye(3)  # R + I = 2 u u^T for a half turn about u
    column = np.argmax(np.linalg.norm(twice_uu, axis=1), axis=1)
    axis = twice_uu[np.arange(len(flips)), :, column]
    axis_deg = np.degrees(np.arctan2(axis[:, 1], axis[:, 0]))
    found = np.sort(np.round((axis_deg - 17.3) % 180.0, 6) % 180.0)
    np.testing.assert_allclose(found, [0.0, 30.0, 60.0, 90.0, 120.0, 150.0], atol=1e-9)


def test_disc_is_a_continuous_axis_listed_in_ten_degree_steps():
    v, t = _disc()
    group = symmetry_group(v, t)
    assert group.continuous_axis is not None
    np.testing.assert_allclose(np.abs(group.continuous_axis), [0.0, 0.0, 1.0], atol=1e-12)
    assert group.count == 72
    r = group.motions[:, :3, :3]
    turns = r[r[:, 2, 2] > 0]
    assert len(turns) == 36
    angle_deg = np.degrees(np.arctan2(turns[:, 1, 0], turns[:, 0, 0])) % 360.0
    np.testing.assert_allclose(np.sort(angle_deg), 10.0 * np.arange(36), atol=1e-9)


def test_hex_plate_sample_is_a_near_mirror_within_its_default_tolerance():
    """Its holes at (38, 0), (-19, 33) (both 8 mm) and (-19, -33) (12 mm) are mirror
    images about the corner axis at 60 degrees to within 0.1 mm (38 mm at 120 degrees is
    (-19, 32.91)): a flip the default 0.14 mm tolerance admits and 0.05 mm does not."""
    v, t = _sample_part("hex_plate")
    group = symmetry_group(v, t)
    assert group.tolerance_mm == pytest.approx(0.139, abs=1e-3)
    assert group.count == 2
    flip = group.motions[1, :3, :3]
    axis = np.linalg.eigh(flip)[1][:, -1]  # eigenvalue +1
    assert abs(axis @ [np.cos(np.pi / 3), np.sin(np.pi / 3), 0.0]) == pytest.approx(1.0, abs=1e-4)
    assert symmetry_group(v, t, tolerance_mm=0.05).count == 1


# --------------------------------------------------------------------------- the reference


@pytest.mark.parametrize("name", SAMPLE_PARTS)
def test_sample_parts_match_the_brute_force_reference(name):
    v, t = _sample_part(name)
    group = symmetry_group(v, t)
    assert group.count == SAMPLE_PARTS[name]
    reference = _brute_force_group(v, t, group.tolerance_mm)
    # Within the tolerance a symmetry has neighbours on the grid (a 300 x 25 mm strip
    # tilted by 1 degree about its length moves its edges by 0.22 mm < 0.30 mm): the
    # grid rotations that fit form one cluster, a fine step or two apart, per symmetry.
    clusters = _clusters(_rotation_gap_deg(reference, reference) < 3 * FINE_DEG)
    assert len(np.unique(clusters)) == group.count, name
    gap = _rotation_gap_deg(reference, group.motions[:, :3, :3])
    nearest = np.argmin(gap, axis=1)
    assert gap.min(axis=1).max() < 5.0  # every fitting grid rotation is near one of ours,
    for c in np.unique(clusters):  # each cluster near a single one of ours,
        assert len(np.unique(nearest[clusters == c])) == 1
    assert len(np.unique(nearest)) == group.count  # and each of ours near a cluster
    assert np.all(gap.min(axis=0) < 2 * FINE_DEG)


# --------------------------------------------------------------------------- properties


PROPERTY_CASES = {
    "hexagon, six holes": lambda: parts.hexagon_plate(holes=_ring_holes(6, radius_mm=38.0)),
    "strip": lambda: meshes.box((100.0, 30.0, 4.0)),
    "L-bracket, equal flanges": lambda: parts.l_bracket(base_mm=60.0, flange_mm=60.0),
    "chiral 3-fold outline": _pinwheel,
    "disc": _disc,
    "hex_plate sample, a near-mirror": lambda: _sample_part("hex_plate"),
}


@functools.cache
def _property_case(name: str):
    """The case's mesh and its group, computed once for the tests below."""
    v, t = PROPERTY_CASES[name]()
    return v, t, symmetry_group(v, t)


@pytest.mark.parametrize("name", PROPERTY_CASES)
def test_group_of_a_moved_part_is_the_conjugated_group(name):
    v, t, group = _property_case(name)
    move = meshes.random_rigid_transform(len(name))
    moved = symmetry_group(meshes.transform_vertices(v, move), t)
    assert moved.tolerance_mm == pytest.approx(group.tolerance_mm, rel=1e-12)
    _assert_same_motions(move @ group.motions @ np.linalg.inv(move), moved.motions, atol=1e-6)
    np.testing.assert_allclose(
        moved.centre_mm, meshes.transform_vertices(group.centre_mm[None], move)[0], atol=1e-9
    )
    if group.continuous_axis is not None:
        assert abs(moved.continuous_axis @ (move[:3, :3] @ group.continuous_axis)) == (
            pytest.approx(1.0, abs=1e-12)
        )


@pytest.mark.parametrize("name", PROPERTY_CASES)
def test_motions_are_exact_closed_deterministic_and_fit_the_surface(name):
    v, t, group = _property_case(name)
    m = group.motions
    # Rigid, exactly: orthonormal, det +1, last row 0 0 0 1, the centre fixed.
    r = m[:, :3, :3]
    np.testing.assert_allclose(
        r @ r.transpose(0, 2, 1), np.broadcast_to(np.eye(3), r.shape), atol=1e-9
    )
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-9)
    assert np.all(m[:, 3] == [0.0, 0.0, 0.0, 1.0])
    np.testing.assert_allclose(
        _moved(group.centre_mm[None], m)[:, 0],
        np.broadcast_to(group.centre_mm, (len(m), 3)),
        atol=1e-9,
    )
    assert np.array_equal(m[0], np.eye(4))
    # Sorted by angle after the identity.
    skew = r - r.transpose(0, 2, 1)
    angle = np.arctan2(
        np.linalg.norm(skew, axis=(1, 2)) / np.sqrt(8.0),
        (np.trace(r, axis1=1, axis2=2) - 1.0) / 2.0,
    )
    assert np.all(np.diff(angle[1:]) >= -1e-9)
    # Closed under composition: every product is in the group.
    products = (m[:, None] @ m[None]).reshape(-1, 4, 4)
    assert np.abs(products[:, None] - m[None]).max(axis=(2, 3)).min(axis=1).max() < 1e-9
    # Every motion maps the surface onto itself (points of an independent sampler).
    points = _random_surface_points(v, t)
    assert _within(v, t, _moved(points, m), group.tolerance_mm).all()
    # Deterministic: the same mesh gives the same bytes.
    again = symmetry_group(v, t)
    assert again.motions.tobytes() == m.tobytes()
    assert again.tolerance_mm == group.tolerance_mm


def test_every_symmetric_pose_places_the_same_surface():
    """What users rely on: world_from_object @ S puts the part's surface where
    world_from_object does, for every S in the group; a motion outside it does not."""
    v, t = parts.hexagon_plate(holes=_ring_holes(3, radius_mm=38.0))
    group = symmetry_group(v, t)
    world_from_object = meshes.random_rigid_transform(5)
    posed = meshes.transform_vertices(v, world_from_object)
    points = _random_surface_points(v, t)
    for s in group.motions:
        placed = meshes.transform_vertices(points, world_from_object @ s)
        assert _within(posed, t, placed[None], group.tolerance_mm)[0]
    # A turn by 60 degrees keeps the outline but not the three holes.
    turn = np.eye(4)
    turn[:3, :3] = Rotation.from_euler("z", 60.0, degrees=True).as_matrix()
    dense = _random_surface_points(v, t, 4000)
    placed = meshes.transform_vertices(dense, world_from_object @ turn)
    assert not _within(posed, t, placed[None], group.tolerance_mm)[0]


# --------------------------------------------------------------------------- tolerance, input


def test_default_tolerance_is_a_thousandth_of_the_diameter_or_fifty_microns():
    v, t = meshes.box((300.0, 25.0, 2.0))
    diameter = 2.0 * np.linalg.norm([150.0, 12.5, 1.0])
    assert symmetry_group(v, t).tolerance_mm == pytest.approx(1e-3 * diameter)
    small = meshes.box((20.0, 5.0, 1.0))
    assert symmetry_group(*small).tolerance_mm == 0.05
    assert symmetry_group(v, t, tolerance_mm=0.5).tolerance_mm == 0.5


def test_a_looser_tolerance_admits_near_symmetries():
    # A 100 x 100.5 plate: a quarter turn misses by 0.25 mm at the edges.
    v, t = meshes.box((100.0, 100.5, 2.0))
    assert symmetry_group(v, t, tolerance_mm=0.1).count == 4
    assert symmetry_group(v, t, tolerance_mm=0.5).count == 8


@pytest.mark.parametrize(
    ("vertices", "triangles", "match"),
    [
        (np.zeros((3, 2)), [[0, 1, 2]], "vertices_mm"),
        ([[0, 0, 0], [1, 0, 0], [np.nan, 1, 0]], [[0, 1, 2]], "NaN"),
        ([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 3]], "out of range"),
        ([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0.0, 1.0, 2.0]], "integer"),
        ([[0, 0, 0], [1, 0, 0], [2, 0, 0]], [[0, 1, 2]], "no area"),
    ],
)
def test_bad_meshes_are_refused(vertices, triangles, match):
    with pytest.raises(InvalidInputError, match=match):
        symmetry_group(np.asarray(vertices, dtype=float), np.asarray(triangles))


def test_bad_tolerance_is_refused():
    v, t = meshes.box((10.0, 10.0, 1.0))
    with pytest.raises(InvalidInputError, match="tolerance_mm"):
        symmetry_group(v, t, tolerance_mm=0.0)


def test_symmetry_is_read_only():
    group = symmetry_group(*meshes.box((10.0, 20.0, 1.0)))
    assert isinstance(group, Symmetry)
    with pytest.raises(ValueError, match="read-only"):
        group.motions[0, 0, 0] = 2.0
