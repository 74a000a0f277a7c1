"""Orthographic projections: pixel-exact masks, heights, normals, frames and the view rule."""

from __future__ import annotations

import numpy as np
import pytest

from o3dgrasp import shapes
from o3dgrasp.part import make_part
from o3dgrasp.projection import project_part


def _views(v, t, **kwargs):
    return {view.name: view for view in project_part(make_part(v, t), **kwargs)}


@pytest.mark.parametrize("pixel", [1.0, 0.5, 0.25])
def test_face_area_in_pixels(pixel):
    views = _views(*shapes.box((15.0, 10.0, 2.0)), pixel_size_mm=pixel, views="world")
    assert views["+z"].valid_pixels == round(150 / pixel**2)
    assert views["+z"].shape == (round(10 / pixel), round(15 / pixel))


def test_rectangular_hole_is_pixel_exact_and_heights_are_exact():
    outer = shapes.rectangle((50, 30), (100, 60))
    hole = shapes.rectangle((30.25, 20.75), (17.5, 12.5))
    v, t = shapes.extrude_polygon(outer, [hole], thickness_mm=3.0, z0_mm=-7.0)
    views = _views(v, t, pixel_size_mm=0.5, views="world")
    top = views["+z"]
    assert top.valid_pixels == round((100 * 60 - 17.5 * 12.5) / 0.25)
    # The same count, pixel by pixel, from the pixel centres: row -> y, col -> x.
    rows, cols = np.indices(top.shape)
    x, y = (cols + 0.5) * 0.5, (rows + 0.5) * 0.5
    in_hole = (np.abs(x - 30.25) < 8.75) & (np.abs(y - 20.75) < 6.25)
    np.testing.assert_array_equal(top.mask, ~in_hole)
    np.testing.assert_allclose(top.height_mm[top.mask], 3.0, atol=1e-5)
    assert np.isnan(top.height_mm[~top.mask]).all()
    np.testing.assert_allclose(top.normals[top.mask], [[0, 0, 1]] * top.valid_pixels, atol=1e-6)
    bottom = views["-z"]
    np.testing.assert_allclose(bottom.normals[bottom.mask][0], [0, 0, -1], atol=1e-6)
    # object_from_pixel maps each hit back onto the surface.
    r, c = np.nonzero(top.mask)
    p = top.pixel_to_object(r, c)
    np.testing.assert_allclose(p[:, 2], -4.0, atol=1e-5)
    np.testing.assert_allclose(p[:, 0], x[r, c], atol=1e-9)
    pb = bottom.pixel_to_object(*np.nonzero(bottom.mask))
    np.testing.assert_allclose(pb[:, 2], -7.0, atol=1e-5)
    assert abs(np.linalg.det(top.object_from_pixel[:3, :3]) - 1) < 1e-12
    assert abs(np.linalg.det(bottom.object_from_pixel[:3, :3]) - 1) < 1e-12


def test_view_directions_and_normals_face_the_viewer():
    views = _views(*shapes.box((20, 20, 20)), views="world")
    for name, view in views.items():
        axis = np.zeros(3)
        axis["xyz".index(name[1])] = 1 if name[0] == "+" else -1
        np.testing.assert_allclose(view.direction, -axis, atol=1e-12)
        np.testing.assert_allclose(view.normals[view.mask] @ axis, 1.0, atol=1e-6)
        assert view.kept


@pytest.mark.parametrize(("height", "kept"), [(13.0, True), (12.0, True), (11.0, False)])
def test_sixty_percent_view_rule(height, kept):
    # Top 20 x 20 = 400 px; the sides have 20 x height px against the 60 % limit of 240
    # (exactly 240 is kept).
    views = _views(*shapes.box((20, 20, height)), views="world")
    assert views["+z"].kept and views["-z"].kept
    for side in ("+x", "-x", "+y", "-y"):
        assert views[side].valid_pixels == round(20 * height)
        assert views[side].kept is kept
        assert (views[side].reason != "") is not kept


def test_view_rule_threshold_is_configurable():
    views = _views(*shapes.box((20, 20, 11)), views="world", min_view_fraction=0.5)
    assert all(v.kept for v in views.values())


def test_principal_views_of_a_rotated_plate_match_the_unrotated_ones():
    v, t = shapes.plate_with_holes()
    base = _views(v, t)
    move = shapes.random_rigid_transform(3)
    moved = _views(shapes.transform_vertices(v, move), t)
    for name in ("+z", "-z"):
        a, b = base[name], moved[name]
        assert a.shape == b.shape
        differ = np.count_nonzero(a.mask != b.mask)
        assert differ <= 2, f"{differ} pixels differ"  # only exact-tie pixels on hole edges
        # The pixel frame moves with the part.
        np.testing.assert_allclose(b.object_from_pixel, move @ a.object_from_pixel, atol=1e-6)
