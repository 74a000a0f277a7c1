"""Pose tolerance: the TCP offset and rotation a grasp survives."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from o3dgrasp import generate_grasps
from o3dgrasp.cli import main
from o3dgrasp.contact import pad_overlaps_at
from o3dgrasp.gripper import angle_plan, gripper_from_dict, load_gripper
from o3dgrasp.part import make_part
from o3dgrasp.settings import Settings
from o3dgrasp.testing import shapes
from o3dgrasp.tolerance import (
    FULL_TURN_TOLERANCE_DEG,
    offset_tolerance_mm,
    rotation_tolerance_deg,
)

from .test_body import _cup, _u_channel

ROOT = Path(__file__).resolve().parents[1]
PLATE = str(ROOT / "samples/parts/plate_holes.stl")
SMALL = str(ROOT / "samples/grippers/pad_small.toml")

WORLD = Settings(view_axes="world")


def _pad(diameter_mm: float, **extra):
    return gripper_from_dict(
        {"compliance": 1.0, "pads": [{"shape": "circle", "diameter": diameter_mm}], **extra}
    )


# ------------------------------------------------------------------------------ pure functions


@pytest.mark.parametrize("seed", range(5))
def test_offset_tolerance_is_the_distance_to_the_nearest_bad_centre_less_a_pixel(seed):
    rng = np.random.default_rng(seed)
    good = rng.random((23, 31)) < 0.93
    rows, cols = np.nonzero(np.ones_like(good))
    got = offset_tolerance_mm(good, rows, cols, pixel_size_mm=0.5)
    # every pixel outside the image is bad too: a ring of them around it
    bad_r, bad_c = np.nonzero(np.pad(~good, 1, constant_values=True))
    bad_r, bad_c = bad_r - 1, bad_c - 1
    d = np.sqrt((rows[:, None] - bad_r) ** 2 + (cols[:, None] - bad_c) ** 2).min(axis=1)
    assert got == pytest.approx(np.maximum(d - 1, 0) * 0.5, abs=1e-5)
    assert (got[~good[rows, cols]] == 0).all()


def _rotation_brute(good, own, angles, period):
    """Walk the angles one by one from the grasp's, each way, until one is not good."""
    n, count = good.shape
    out = np.zeros(n)
    for i in range(n):
        if not good[i, own[i]]:
            continue
        if good[i].all() and count > 1:
            out[i] = FULL_TURN_TOLERANCE_DEG
            continue
        reach = []
        for sign in (1, -1):
            turned, j = 0.0, own[i]
            for _ in range(count - 1):
                nxt = (j + sign) % count
                step = (sign * (angles[nxt] - angles[j])) % period
                if not good[i, nxt]:
                    break
                turned, j = turned + step, nxt
            reach.append(turned)
        out[i] = min(reach)
    return out


@pytest.mark.parametrize(
    ("angles", "period"),
    [
        (tuple(range(0, 360, 15)), 360.0),
        ((0.0, 25.0, 50.0, 75.0), 90.0),  # the last step wraps after 15 degrees
        ((0.0, 90.0), 180.0),
        ((0.0,), 360.0),
    ],
)
def test_rotation_tolerance_walks_the_angles_either_way(angles, period):
    rng = np.random.default_rng(7)
    good = rng.random((300, len(angles))) < 0.8
    good[:5] = True  # good at every angle
    own = rng.integers(0, len(angles), 300)
    got = rotation_tolerance_deg(good, own, angles_deg=angles, period_deg=period)
    assert got == pytest.approx(_rotation_brute(good, own, np.asarray(angles), period))
    if len(angles) > 1:
        assert (got[:5] == FULL_TURN_TOLERANCE_DEG).all()
    else:  # one angle evaluated: nothing is known about turning
        assert (got == 0).all()


def test_a_circle_about_the_tcp_has_no_rotation_tolerance_to_speak_of():
    got = rotation_tolerance_deg(np.ones((3, 1), bool), np.zeros(3, int), angles_deg=(0.0,), period_deg=0.0)
    assert np.isnan(got).all()


# ------------------------------------------------------------------------------ exact geometry


@pytest.mark.parametrize("pixel", [1.0, 0.5])
def test_a_round_pads_tolerance_is_its_rims_distance_to_the_nearest_edge_or_hole(pixel):
    """A Ø20 pad fully on the holed plate may move until its rim meets an edge or a hole."""
    plate = make_part(*shapes.plate_with_holes(segments=256), path="plate")
    holes = np.array(shapes.DEFAULT_PLATE_HOLES)
    result = generate_grasps(
        plate, _pad(20.0), Settings(view_axes="world", pixel_size_mm=pixel, grid_mm=(5.0, 5.0))
    )
    grasps = result.selected.grasps
    assert len(grasps) > 3000
    errors = []
    for g in grasps:
        x, y = g.position_mm[:2]
        to_hole = np.hypot(x - holes[:, 0], y - holes[:, 1]) - holes[:, 2] / 2
        exact = min(x, 300 - x, y, 200 - y, to_hole.min()) - 10.0
        assert g.tolerance_deg is None  # a circle about the TCP
        if exact > pixel:
            errors.append(g.tolerance_mm - exact)
        elif exact < -pixel:  # partly off the plate: no margin at all
            assert g.tolerance_mm == 0.0
    errors = np.array(errors) / pixel
    assert len(errors) > 2500
    assert np.abs(errors).max() <= 1.0  # within a pixel
    assert abs(np.median(errors)) <= 0.5


def test_a_rectangles_rotation_tolerance_on_a_strip():
    """A 40 x 20 magnet along a 25 mm strip turns until a corner reaches the strip's edge:
    at t from the strip's axis, 10 cos(t) + 20 |sin(t)| = 12.5 - |offset from the middle|."""
    strip = make_part(*shapes.narrow_strip(size_xy=(300.0, 25.0)), path="strip")
    magnet = gripper_from_dict(
        {
            "kind": "magnetic",
            "compliance": 0.3,
            "holding_n_per_cm2": 12.0,
            "pads": [{"shape": "rect", "width": 40.0, "height": 20.0}],
        }
    )
    result = generate_grasps(
        strip, magnet, Settings(view_axes="world", pixel_size_mm=0.5, angle_step_deg=1.0)
    )
    checked = 0
    for g in result.selected.grasps:
        x, y = g.position_mm[:2]
        if not 40 < x < 260:
            continue
        margin = 12.5 - abs(y - 12.5)
        turned = abs((g.angle_deg + 90.0) % 180.0 - 90.0)  # from the strip's axis
        limit = math.degrees(math.asin(min(margin / math.hypot(10, 20), 1.0)) - math.atan2(10, 20))
        exact = limit - turned
        # a lower bound at 1 degree, off by the raster: 0.25 mm moves a corner by ~0.8 deg
        assert exact - 2.5 <= g.tolerance_deg <= max(exact, 0.0) + 1.0, (y, g.angle_deg, exact)
        checked += exact > 1
    assert checked >= 5


def test_a_grasp_good_at_every_angle_tolerates_any_turn():
    plate = make_part(*shapes.plate_with_holes(holes=()), path="plate")
    square = gripper_from_dict(
        {"compliance": 1.0, "pads": [{"shape": "rect", "width": 12.0, "height": 12.0}]}
    )
    result = generate_grasps(plate, square, Settings(view_axes="world", angle_step_deg=15.0))
    assert result.selected.symmetry_deg == 90.0
    far = [g for g in result.selected.grasps if g.tolerance_mm > 10]
    assert far and all(g.tolerance_deg == FULL_TURN_TOLERANCE_DEG for g in far)


def test_the_body_limits_the_tolerance():
    """On the U-channel's floor (55 mm) a Ø50 pad may move 2.5 mm either way; on a Ø53
    holder, whose lower face is below the walls' tops, only 1 mm."""
    channel = _u_channel()
    for gripper, exact in ((_pad(50.0), 2.5), (_cup(45.0), 2.5), (_cup(53.0), 1.0)):
        floor = [
            g for g in generate_grasps(channel, gripper, WORLD).selected.grasps
            if g.view == "+z" and abs(g.position_mm[2] - 2.0) < 1e-4
        ]
        assert floor
        for g in floor:
            x, y = g.position_mm[:2]
            # across the channel, and along it to its open ends (the pad's radius is 25)
            limit = min(exact - abs(x - 29.5), y - 25.0, 175.0 - y)
            assert abs(g.tolerance_mm - max(limit, 0.0)) <= 1.0, (gripper.name, g.position_mm)


def test_switchable_pads_keep_the_pads_they_switched_on(holed_plate):
    """cups_4: the offset under which every cup that is on at the grasp stays on, brute
    force over every pixel of the view that can decide it: those out to two pixels beyond
    the grasp's tolerance (if it is right, the nearest bad pixel is among them; if none
    is, the tolerance is wrong)."""
    gripper = load_gripper(ROOT / "samples/grippers/cups_4.toml")
    settings = Settings(angle_step_deg=45.0)
    result = generate_grasps(holed_plate, gripper, settings)
    plan = angle_plan(gripper, pixel_size_mm=1.0, angle_step_deg=45.0)
    view = result.view("+z")
    rows, cols = np.nonzero(view.mask)
    grasps = [g for g in result.selected.grasps if g.view == "+z"]
    partial = [g for g in grasps if not all(g.pads_on)]
    assert partial  # grasps with some cups off are among the checked ones
    for g in partial[:6] + grasps[:6]:
        a = plan.angles_deg.index(g.angle_deg)
        r, c = g.pixel
        reach2 = (g.tolerance_mm / 1.0 + 2.0) ** 2  # squared, in 1 mm pixels
        near = (rows - r) ** 2 + (cols - c) ** 2 <= reach2
        counts = pad_overlaps_at(
            view.mask, plan.pad_footprints[a], rows=rows[near], cols=cols[near],
            height_mm=view.height_mm, tolerance_mm=gripper.compliance_mm,
        )
        meets = counts >= gripper.pad_min_overlap * plan.pad_pixels[a] - 1e-9
        on = np.asarray(g.pads_on)
        good = np.zeros(view.shape, bool)
        good[rows[near], cols[near]] = meets[:, on].all(axis=1)
        bad_r, bad_c = np.nonzero(np.pad(~good, 1, constant_values=True))
        d2 = ((bad_r - 1 - r) ** 2 + (bad_c - 1 - c) ** 2).astype(float)
        d = np.sqrt(d2[d2 <= reach2].min(initial=np.inf))  # every pixel within is decided
        assert g.tolerance_mm == pytest.approx(max(d - 1, 0.0), abs=1e-5)


# ------------------------------------------------------------------------------ settings, CLI, JSON


def test_min_tolerance_drops_the_grasps_below_it(holed_plate):
    gripper = load_gripper(SMALL)
    every = generate_grasps(holed_plate, gripper).selected.grasps
    kept = generate_grasps(holed_plate, gripper, Settings(min_tolerance_mm=5.0)).selected.grasps
    expected = [g for g in every if g.tolerance_mm >= 5.0]
    assert 0 < len(kept) == len(expected) < len(every)
    assert [g.pixel for g in kept] == [g.pixel for g in expected]
    assert [g.rank for g in kept] == list(range(1, len(kept) + 1))


def test_the_cli_drops_grasps_and_prints_the_tolerance(tmp_path, capsys):
    out = tmp_path / "g.json"
    code = main(
        ["grasp", PLATE, "-g", SMALL,
         "--min-tolerance", "3", "--out", str(out), "--show", "3"]
    )
    assert code == 0
    table = capsys.readouterr().out
    assert "tol mm" in table.splitlines()[next(i for i, l in enumerate(table.splitlines()) if l.lstrip().startswith("rank"))]
    doc = json.loads(out.read_text())
    assert doc["settings"]["min_tolerance_mm"] == 3.0
    grasps = doc["grippers"][0]["grasps"]
    assert grasps and all(g["tolerance_mm"] >= 3.0 for g in grasps)
    # the new keys come last: every key before them is where it was
    assert list(grasps[0])[-3:] == ["holds", "tolerance_mm", "tolerance_deg"]
    assert grasps[0]["tolerance_deg"] is None  # a round pad


def test_a_negative_min_tolerance_is_a_one_line_error(capsys):
    code = main(
        ["grasp", PLATE, "-g", SMALL,
         "--min-tolerance", "-1"]
    )
    assert code == 2
    assert "`--min-tolerance` must be finite and >= 0" in capsys.readouterr().err
