"""The principal frame: a true top view for parts exported in any orientation."""

from __future__ import annotations

import numpy as np
import pytest

from o3dgrasp.frames import principal_frame
from o3dgrasp.part import make_part
from o3dgrasp.testing import shapes


def _frame(v, t):
    part = make_part(v, t)
    return principal_frame(part.vertices_mm, part.triangles, part.center_of_gravity_mm)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_plate_in_any_orientation_gets_its_normal_and_long_side(seed):
    rng = np.random.default_rng(seed)
    move = shapes.random_rigid_transform(rng)
    v, t = shapes.plate_with_holes()
    frame = _frame(shapes.transform_vertices(v, move), t)
    r = frame[:3, :3]
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    # The plate's normal is the moved z axis, its long side the moved x axis.
    assert abs(r[:, 2] @ move[:3, 2]) == pytest.approx(1.0, abs=1e-12)
    assert abs(r[:, 0] @ move[:3, 0]) == pytest.approx(1.0, abs=1e-12)


def test_plate_frame_moves_with_the_part():
    """The plate's holes are asymmetric, so the signs are fixed by the geometry alone."""
    v, t = shapes.plate_with_holes()
    base = _frame(v, t)
    for seed in range(4):
        move = shapes.random_rigid_transform(seed)
        moved = _frame(shapes.transform_vertices(v, move), t)
        # z may only differ by the symmetric-thickness tie rule; x is fixed by the COG.
        np.testing.assert_allclose(moved[:3, 0], move[:3, :3] @ base[:3, 0], atol=1e-9)
        np.testing.assert_allclose(
            moved[:3, 3], shapes.transform_vertices(base[:3, 3][None], move)[0], atol=1e-6
        )


@pytest.mark.parametrize("seed", [0, 7, 11])
def test_bent_card_guide_top_axis_is_the_base_normal(seed):
    # A 256 x 55 x 18 U-channel: the base and lips (normal z) carry the most area.
    v, t = shapes.card_guide()
    move = shapes.random_rigid_transform(seed)
    vm = shapes.transform_vertices(v, move)
    frame = _frame(vm, t)
    angle = np.degrees(np.arccos(min(1.0, abs(frame[:3, 2] @ move[:3, 2]))))
    assert angle < 1e-4  # degrees
    # x along the 256 mm length (the y axis of the builder).
    assert abs(frame[:3, 0] @ move[:3, 1]) == pytest.approx(1.0, abs=1e-9)
    # Deterministic: the same call gives the same axes, signs included.
    np.testing.assert_array_equal(frame, _frame(vm, t))
    # The channel's walls stand up from its base: +z points from the base to the opening.
    assert frame[:3, 2] @ move[:3, 2] > 0


def test_l_bracket_top_axis_points_towards_the_flange():
    v, t = shapes.l_bracket(length_mm=150, base_mm=120, flange_mm=40, thickness_mm=3)
    frame = _frame(v, t)
    np.testing.assert_allclose(frame[:3, 2], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(abs(frame[:3, 0] @ [0, 1, 0]), 1.0, atol=1e-12)


def test_a_square_plate_gets_the_same_in_plane_axes_in_any_pose():
    # Both sides of a square outline are minimum-area rectangles: the tie is broken by the
    # major axis of the part's area (asymmetric holes), not by the file's axes.
    v, t = shapes.plate_with_holes(
        size_xy=(200, 200), holes=[(50, 60, 30), (140, 130, 20), (160, 40, 12)]
    )
    base = _frame(v, t)
    for seed in range(8):
        move = shapes.random_rigid_transform(seed)
        moved = _frame(shapes.transform_vertices(v, move), t)
        np.testing.assert_allclose(moved[:3, 0], move[:3, :3] @ base[:3, 0], atol=1e-9)
