"""Figures: views drawn as the viewer sees them, outlines, and deterministic PNG bytes."""

from __future__ import annotations

import numpy as np
import pytest

from o3dgrasp import figures
from o3dgrasp.figures._draw import display_for, mask_outlines
from o3dgrasp.part import make_part
from o3dgrasp.projection import project_part
from o3dgrasp.testing import shapes

from .conftest import circle_gripper


@pytest.mark.parametrize(("turn", "view_axes"), [(0, "principal"), (1, "world"), (1, "principal")])
def test_every_view_is_drawn_unmirrored_with_the_part_axes(turn, view_axes):
    v, t = shapes.l_bracket()
    if turn:
        move = shapes.random_rigid_transform(4)
        v = v @ move[:3, :3].T + move[:3, 3]
    # A turned part's principal views are no part axes: drawn in the pixel frame then.
    aligned = not (turn and view_axes == "principal")
    part = make_part(v, t, path="bracket")
    for view in project_part(part, view_axes=view_axes):
        d = display_for(view, 1000.0, "m")  # drawn in the part file's units, say metres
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
    a, b = (figures.grid_png(view, grid, part_name="p", gripper=circle_gripper(12.0)) for _ in "ab")
    assert a == b and a.startswith(b"\x89PNG")
    assert b"matplotlib" not in a  # no software stamp in the metadata


def test_outlines_run_between_pixel_centres_with_holes_and_cut_corners():
    mask = np.zeros((6, 8), dtype=bool)
    mask[1:5, 1:6] = True  # rows 1-4, cols 1-5
    mask[2:4, 3] = False  # a hole of two pixels
    lines = mask_outlines(mask)
    assert len(lines) == 2
    assert all(np.array_equal(line[0], line[-1]) for line in lines)  # closed
    outer = max(lines, key=len)
    # (col, row): half-way between the pixels on and off the mask, corners cut diagonally.
    expected = {(0.5, 1), (1, 0.5), (5, 0.5), (5.5, 1), (5.5, 4), (5, 4.5), (1, 4.5), (0.5, 4)}
    assert {tuple(p) for p in outer[:-1]} == expected
    x, y = outer[:, 0], outer[:, 1]
    area = 0.5 * abs(np.sum(x[:-1] * y[1:] - x[1:] * y[:-1]))
    assert area == 20 - 4 * 0.125
    # A mask touching the image's edge is closed along it.
    [edge] = mask_outlines(np.ones((2, 3), dtype=bool))
    assert edge[:, 0].min() == -0.5 and edge[:, 1].max() == 1.5


def test_importing_figures_does_not_import_matplotlib():
    import subprocess
    import sys

    code = "import sys, o3dgrasp.figures; print('matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
