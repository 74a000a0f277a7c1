"""Gripper files and their rasterised footprints."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from o3dgrasp import InvalidInputError, SourceError, load_gripper
from o3dgrasp.gripper import Gripper, Pad

SAMPLES = Path(__file__).resolve().parents[1] / "samples" / "grippers"


def _centroid_mm(footprint, pixel):
    k = footprint.shape[0] // 2
    rows, cols = np.nonzero(footprint)
    return (cols - k).mean() * pixel, (rows - k).mean() * pixel


@pytest.mark.parametrize("pixel", [1.0, 0.5, 0.25])
def test_circle_footprint_area_and_centre(pixel):
    g = Gripper("p", "vacuum", 1.0, (Pad("circle", 0, 0, diameter_mm=20.0),))
    fp = g.footprint(pixel)
    assert fp.shape[0] % 2 == 1 and fp.shape[0] == fp.shape[1]
    area = fp.sum() * pixel**2
    # Pixel-centre sampling: the error is bounded by the perimeter times half a pixel.
    assert abs(area - math.pi * 100) < 2 * math.pi * 10 * pixel / 2
    cx, cy = _centroid_mm(fp, pixel)
    assert abs(cx) < pixel / 2 and abs(cy) < pixel / 2


@pytest.mark.parametrize("pixel", [1.0, 0.5])
def test_rectangle_footprint_is_area_exact(pixel):
    g = Gripper("m", "magnetic", 0.3, (Pad("rect", 0, 0, width_mm=40.0, height_mm=20.0),))
    fp = g.footprint(pixel)
    assert fp.sum() == round(800 / pixel**2)
    rows, cols = np.nonzero(fp)
    assert (np.ptp(cols) + 1) * pixel == 40 and (np.ptp(rows) + 1) * pixel == 20  # x along columns


@pytest.mark.parametrize("angle", [0.0, 30.0, 90.0, 217.0])
def test_offset_pad_lands_where_the_tcp_frame_puts_it(angle):
    # Seen from the viewer the TCP frame is mirrored (z points away): gripper x is the image
    # direction at `angle`, gripper y the image direction at `angle - 90`.
    g = Gripper("o", "vacuum", 1.0, (Pad("circle", 12.0, -5.0, diameter_mm=8.0),))
    cx, cy = _centroid_mm(g.footprint(0.25, angle), 0.25)
    a = np.radians(angle)
    x_axis, y_axis = np.array([np.cos(a), np.sin(a)]), np.array([np.sin(a), -np.cos(a)])
    expected = 12.0 * x_axis - 5.0 * y_axis
    assert cx == pytest.approx(expected[0], abs=0.15) and cy == pytest.approx(expected[1], abs=0.15)


def test_rotated_rectangle_pad():
    g = Gripper(
        "r", "magnetic", 0.3, (Pad("rect", 0, 0, width_mm=40.0, height_mm=10.0, angle_deg=90),)
    )
    rows, cols = np.nonzero(g.footprint(1.0))
    assert np.ptp(rows) + 1 == 40 and np.ptp(cols) + 1 == 10


def test_sample_grippers_load():
    cups = load_gripper(SAMPLES / "cups_4.toml")
    assert cups.kind.name == "vacuum" and len(cups.pads) == 4
    fp = cups.footprint(1.0)
    np.testing.assert_array_equal(fp, fp[::-1, ::-1])  # the 2 x 2 array is point-symmetric
    magnet = load_gripper(SAMPLES / "magnet_rect.toml")
    assert magnet.kind.name == "magnetic" and magnet.footprint(1.0).sum() == 800
    assert load_gripper(SAMPLES / "pad_small.toml").name == "pad_small"


def test_mesh_gripper_contact_surface_is_the_cup_rim_face():
    cup = load_gripper(SAMPLES / "cup_mesh.toml")
    fp = cup.footprint(0.5)
    # The contact face is the 25 mm disc at z = 0 (the tip along +z), not the 30 mm body.
    area = fp.sum() * 0.25
    assert area == pytest.approx(math.pi * 12.5**2, rel=0.03)
    assert cup.radius_mm == pytest.approx(12.5, abs=1e-6)


def _write(tmp_path, text):
    path = tmp_path / "g.toml"
    path.write_text(text)
    return path


CIRCLE = '[[pads]]\nshape = "circle"\ndiameter = 20\n'


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ('nmae = "x"\n' + CIRCLE, "unknown key 'nmae' in the gripper"),
        ('[[pads]]\nshape = "circle"\ndiamter = 20\n', "unknown key 'diamter' in [[pads]] #1"),
        ('[[pads]]\nshape = "hexagon"\ndiameter = 20\n', "unknown pad shape 'hexagon'"),
        (
            '[[pads]]\nshape = "circle"\ndiameter = -5\n',
            "`[[pads]] #1 diameter` must be finite and > 0 and <= 10000, got -5",
        ),
        ('[[pads]]\nshape = "rect"\nwidth = 0\nheight = 3\n', "width` must be finite and > 0"),
        ('[[pads]]\nshape = "rect"\nwidth = 5\n', "needs `width` and `height`"),
        ('[[pads]]\nshape = "circle"\n', "needs `diameter`"),
        ('kind = "suction"\n' + CIRCLE, "`kind` must be one of vacuum, magnetic"),
        ("compliance = 0\n" + CIRCLE, "`compliance` must be finite and > 0"),
        ('compliance = "soft"\n' + CIRCLE, "`compliance` must be a number"),
        ('name = "x"\n', "give either [[pads]] or `mesh`, not neither"),
        ('mesh = "cup.stl"\n' + CIRCLE, "not both"),
        ("pads = [\n", "not a valid TOML file"),
        ('mesh = "missing.stl"\n', "missing.stl: no such file"),
    ],
)
def test_bad_gripper_files(tmp_path, text, words):
    path = _write(tmp_path, text)
    with pytest.raises((InvalidInputError, SourceError)) as info:
        load_gripper(path)
    assert words in str(info.value)
    assert "\n" not in str(info.value)


def test_missing_gripper_file(tmp_path):
    with pytest.raises(SourceError, match="no such gripper file"):
        load_gripper(tmp_path / "nope.toml")


def test_quarter_turns_of_the_gripper_turn_its_footprint_exactly():
    # The half-open tie rule is attached to the gripper frame, so turning the gripper by
    # 90 degrees turns its raster exactly: the same placement covers the same pixels
    # whichever way a view's image axes point.
    g = Gripper(
        "L",
        "vacuum",
        1.0,
        (
            Pad("circle", 0, 0, diameter_mm=10.0),
            Pad("rect", 20, 0, width_mm=10.0, height_mm=6.0),
            Pad("circle", 0, 30, diameter_mm=10.0),
        ),
    )
    base = g.footprint(1.0, 0.0)
    np.testing.assert_array_equal(g.footprint(1.0, 90.0), np.rot90(base, -1))
    np.testing.assert_array_equal(g.footprint(1.0, 180.0), np.rot90(base, 2))
    np.testing.assert_array_equal(g.footprint(1.0, 270.0), np.rot90(base, 1))
