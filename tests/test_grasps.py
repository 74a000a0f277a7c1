"""Grid maxima, the spacing filter and poses against brute-force references."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest

from o3dgrasp.grasps import (
    bbox_center_mm,
    cell_maxima,
    quaternion_xyzw,
    spacing_filter,
    tcp_rotation,
)


def _cell_maxima_reference(score, candidates, pixel, grid, center, tolerance):
    """One cell at a time, in exact arithmetic: the near-best pixel nearest their centroid."""
    cells = {}
    for r in range(score.shape[0]):
        for c in range(score.shape[1]):
            if candidates[r, c]:
                x, y = (c + 0.5) * pixel - center[0], (r + 0.5) * pixel - center[1]
                cell = (math.floor(y / grid[1] + 0.5), math.floor(x / grid[0] + 0.5))
                cells.setdefault(cell, []).append((r, c))
    picks = set()
    for pixels in cells.values():
        best = max(Fraction(score[p]) for p in pixels)
        if tolerance > 0:
            tol = Fraction(tolerance)
            near = [(p, 1 - (best - Fraction(score[p])) / tol) for p in pixels]
        else:
            near = [(p, Fraction(1)) for p in pixels if Fraction(score[p]) == best]
        near = [(p, w) for p, w in near if w > 0]
        total = sum(w for _, w in near)
        mid_r = sum(w * p[0] for p, w in near) / total
        mid_c = sum(w * p[1] for p, w in near) / total
        # distances to 1e-9 px², like the implementation: equidistant pixels tie exactly
        d2 = {p: round(float((p[0] - mid_r) ** 2 + (p[1] - mid_c) ** 2), 9) for p, _ in near}
        picks.add(min(d2, key=lambda p: (d2[p], -score[p], p)))
    return picks


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize(
    ("pixel", "grid", "center"),
    [
        (1.0, (10.0, 10.0), (26.5, 18.5)),
        (0.5, (7.0, 3.0), (13.0, 9.25)),
        (1.0, (2.5, 4.0), (0.0, 0.0)),
    ],
)
@pytest.mark.parametrize(("levels", "tolerance"), [(5, 0.0), (5, 1.5), (None, 0.3)])
def test_cell_maxima_matches_brute_force(seed, pixel, grid, center, levels, tolerance):
    rng = np.random.default_rng(seed)
    if levels:  # many ties on purpose
        score = rng.integers(0, levels, size=(37, 53)).astype(float)
    else:
        score = rng.random((37, 53))
    candidates = rng.random(score.shape) < 0.6
    rows, cols = cell_maxima(
        score, candidates, pixel_size_mm=pixel, grid_mm=grid, center_mm=center, tolerance=tolerance
    )
    expected = _cell_maxima_reference(score, candidates, pixel, grid, center, tolerance)
    assert set(zip(rows.tolist(), cols.tolist(), strict=True)) == expected
    assert len(rows) == len(expected)


def _one_cell(score, tolerance):
    rows, cols = cell_maxima(
        np.asarray(score, float),
        np.ones(np.shape(score), bool),
        pixel_size_mm=1.0,
        grid_mm=(100.0, 100.0),
        center_mm=(0.5, 0.5),
        tolerance=tolerance,
    )
    assert len(rows) == 1
    return int(rows[0]), int(cols[0])


def test_a_plateau_is_picked_in_its_middle():
    score = np.zeros((7, 9))
    score[1:4, 2:7] = 1.0  # a 3 x 5 plateau of equal best scores
    assert _one_cell(score, 0.0) == (2, 4)
    score[2, 4] = 0.999  # its middle a hair lower: near-best only with a tolerance
    assert _one_cell(score, 0.01) == (2, 4)
    assert _one_cell(score, 0.0) == (1, 4)  # of the four ties around it, the first


def test_an_arc_is_picked_at_its_middle_not_its_first_pixel():
    rr, cc = np.mgrid[0:21, 0:21]
    radius = np.hypot(rr - 10, cc - 10)
    score = np.where((np.abs(radius - 8) < 0.7) & (rr >= 10), 1.0, 0.0)  # lower half-ring
    assert _one_cell(score, 0.0) == (18, 10)


def test_near_best_weights_lean_towards_the_best():
    # weights 1, 0.6, 0.2 (tolerance 0.25): centroid at col 0.56, nearest pixel col 1
    assert _one_cell([[1.0, 0.9, 0.8, 0.7, 0.0]], 0.25) == (0, 1)
    assert _one_cell([[1.0, 0.9, 0.8, 0.7, 0.0]], 0.0) == (0, 0)


def test_a_mirrored_view_picks_the_mirrored_pixel():
    # Weights 0.5, 1, 0.5, 2/3 (tolerance 0.06) put the centroid at col 1.5, as far from
    # col 1 as from col 2: the higher score wins, in either image direction.
    row = [0.97, 1.0, 0.97, 0.98]
    assert _one_cell([row], 0.06) == (0, 1)
    assert _one_cell([row[::-1]], 0.06) == (0, 2)


def test_the_grid_is_centred_on_the_part():
    # A 25 x 15 px part: its centre pixel is a cell's centre, so mirrored views share cells.
    mask = np.zeros((15, 25), bool)
    mask[:, :] = True
    assert bbox_center_mm(mask, 1.0) == (12.5, 7.5)
    score = np.zeros(mask.shape)
    rows, cols = cell_maxima(
        score, mask, pixel_size_mm=1.0, grid_mm=(5.0, 5.0), center_mm=(12.5, 7.5)
    )
    # cells [0, 5), [5, 10), [10, 15) (centred on 12.5), …: a cell of equal scores is
    # picked in its middle
    assert sorted(set(cols.tolist())) == [2, 7, 12, 17, 22]
    assert sorted(set(rows.tolist())) == [2, 7, 12]


def test_cell_maxima_empty():
    rows, cols = cell_maxima(
        np.zeros((4, 4)), np.zeros((4, 4), bool), pixel_size_mm=1, grid_mm=(2, 2), center_mm=(2, 2)
    )
    assert len(rows) == len(cols) == 0


def _spacing_reference(xy, scores, d):
    order = sorted(range(len(scores)), key=lambda i: (-scores[i], i))
    kept = []
    for i in order:
        if all(np.hypot(*(xy[i] - xy[j])) >= d for j in kept):
            kept.append(i)
    return kept


@pytest.mark.parametrize("seed", range(6))
def test_spacing_filter_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    xy = rng.integers(0, 60, size=(80, 2)).astype(float)
    scores = rng.integers(0, 10, size=80).astype(float)
    kept = spacing_filter(xy, scores, min_distance_mm=5.0)
    assert kept.tolist() == _spacing_reference(xy, scores, 5.0)
    # Every kept pair is at least the distance apart; every dropped point has a better,
    # kept neighbour closer than it.
    d = np.linalg.norm(xy[kept][:, None] - xy[kept][None], axis=-1)
    assert (d[~np.eye(len(kept), dtype=bool)] >= 5.0).all()
    for i in set(range(80)) - set(kept.tolist()):
        near = [j for j in kept if np.linalg.norm(xy[i] - xy[j]) < 5.0]
        assert any((scores[j], -j) > (scores[i], -i) for j in near)


def _random_rotation(rng):
    q = rng.normal(size=4)
    x, y, z, w = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    ), np.array([x, y, z, w]) * (1 if w >= 0 else -1)


@pytest.mark.parametrize("seed", range(20))
def test_quaternion_of_random_rotations(seed):
    rotation, expected = _random_rotation(np.random.default_rng(seed))
    np.testing.assert_allclose(quaternion_xyzw(rotation), expected, atol=1e-12)


@pytest.mark.parametrize("angle", [0.0, np.pi / 2, np.pi, 3 * np.pi / 2])
def test_quaternion_half_turns(angle):
    c, s = np.cos(angle), np.sin(angle)
    rotation = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    q = quaternion_xyzw(rotation)
    expected = np.array([np.sin(angle / 2), 0, 0, np.cos(angle / 2)])
    expected = -expected if expected[3] < 0 else expected
    assert q[3] >= 0
    # At exactly half a turn w = 0 and q, -q are the same rotation.
    assert np.allclose(q, expected, atol=1e-12) or (
        abs(q[3]) < 1e-12 and np.allclose(q, -expected, atol=1e-12)
    )


def test_tcp_rotation_axes():
    approach = np.array([0.0, 0.6, -0.8])
    r = tcp_rotation(approach, np.array([1.0, 0, 0]))
    np.testing.assert_allclose(r[:, 2], approach, atol=1e-12)
    np.testing.assert_allclose(r[:, 0], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
