"""Figures: views drawn as the viewer sees them, and deterministic PNG bytes."""

from __future__ import annotations

import numpy as np
import pytest

from o3dgrasp import report, shapes
from o3dgrasp.part import make_part
from o3dgrasp.projection import project_part

from .conftest import circle_gripper


@pytest.mark.parametrize(("turn", "views"), [(0, "principal"), (1, "world"), (1, "principal")])
def test_every_view_is_drawn_unmirrored_with_the_part_axes(turn, views):
    v, t = shapes.l_bracket()
    if turn:
        move = shapes.random_rigid_transform(4)
        v = v @ move[:3, :3].T + move[:3, 3]
    # A turned part's principal views are no part axes: drawn in the pixel frame then.
    aligned = not (turn and views == "principal")
    part = make_part(v, t, path="bracket")
    for view in project_part(part, views=views):
        d = report._display(view, 1000.0, "m")  # drawn in the part file's units, say metres
        toward = -view.direction
        # right x up = towards the viewer: a proper view, never a mirror image.
        np.testing.assert_allclose(np.cross(d.right, d.up), toward, atol=1e-9)
        # Drawing coordinates of a pixel are its part coordinates along right/up (in m).
        xy = np.array([[3.5, 7.5], [40.0, 12.0]])
        obj = np.c_[xy, np.zeros(2)] @ view.object_from_pixel[:3, :3].T
        obj += view.object_from_pixel[:3, 3]
        drawn = d.points(xy)
        if not aligned:
            assert d.xlabel.startswith(f"view {view.name}: image x")
            np.testing.assert_allclose(drawn, xy / 1000.0)
        else:
            axes = [int(np.argmax(np.abs(d.right))), int(np.argmax(np.abs(d.up)))]
            np.testing.assert_allclose(drawn, obj[:, axes] / 1000.0, atol=1e-12)
            assert d.xlabel == f"part {'XYZ'[axes[0]]} (m)"
            assert (d.invert_x, d.invert_y) == (d.right.sum() < 0, d.up.sum() < 0)
            if abs(toward[2]) == 1:  # the top and bottom views keep the part's X to the right
                assert d.right[0] == 1.0


def test_figures_are_byte_identical_between_runs():
    from o3dgrasp import lab

    part = make_part(*shapes.plate_with_holes((60, 40), holes=((20, 20, 10),)), path="p.stl")
    view = next(v for v in project_part(part) if v.name == "+z")
    grid = lab.grid_points(view, spacing_mm=10.0)
    a, b = (report.grid_png(view, grid, part_name="p", gripper=circle_gripper(12.0)) for _ in "ab")
    assert a == b and a.startswith(b"\x89PNG")
    assert b"matplotlib" not in a  # no software stamp in the metadata


def test_view_slug():
    assert [report.view_slug(n) for n in ("+z", "-x")] == ["plus_z", "minus_x"]
