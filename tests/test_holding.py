"""Seal, peel and the unknown mass, on parts whose answer is known before the run."""

from __future__ import annotations

import math

import numpy as np
import pytest

from o3dgrasp import Settings, generate_grasps
from o3dgrasp.contact import contact_at
from o3dgrasp.gripper import Gripper, Pad
from o3dgrasp.holding import GRAVITY_M_S2
from o3dgrasp.part import make_part
from o3dgrasp.testing import shapes

HOLE = (150.0, 100.0, 40.0)  # x, y, diameter (mm)


def _cup(diameter_mm: float = 20.0, **kwargs) -> Gripper:
    return Gripper(
        "cup", "vacuum", 1.0, (Pad("circle", 0.0, 0.0, diameter_mm=diameter_mm),), **kwargs
    )


@pytest.mark.parametrize("max_open", [0.0, 0.5])
def test_a_cup_over_a_holes_edge_never_seals_and_never_holds(max_open):
    # Even a cup allowed half its area open seals only with its whole rim on material.
    part = make_part(*shapes.plate_with_holes(holes=[HOLE], segments=256))
    cup = _cup(max_open_fraction=max_open)
    grasps = generate_grasps(part, cup, Settings(mass_kg=0.5)).selected.grasps
    hx, hy, _ = HOLE
    across = []
    for g in grasps:
        d = math.hypot(g.position_mm[0] - hx, g.position_mm[1] - hy)
        # The pad's disc (r = 10) meets the hole's edge (r = 20) when 10 < d < 30; one
        # pixel of margin either side for the raster.
        if 10.0 + 1.5 < d < 30.0 - 1.5:
            across.append(g)
    assert across
    assert all(g.sealed == (False,) and g.holds is False for g in across)
    assert all(g.holding_force_n == 0.0 for g in across)
    # The same cup clear of the hole and the plate's edges seals.
    clear = [g for g in grasps if math.hypot(g.position_mm[0] - hx, g.position_mm[1] - hy) > 32]
    inside = [g for g in clear if 12 < g.position_mm[0] < 288 and 12 < g.position_mm[1] < 188]
    assert inside and all(g.sealed == (True,) for g in inside)


def test_a_foam_pad_seals_up_to_its_open_fraction_with_derated_force():
    part = make_part(*shapes.plate_with_holes(holes=[HOLE], segments=256))
    foam = _cup(seal="foam", max_open_fraction=0.3, open_derating=1.0)
    grasps = generate_grasps(part, foam, Settings(mass_kg=0.5)).selected.grasps
    area_mm2 = foam.footprint(1.0).sum()  # 1 mm pixels
    for g in grasps:
        covered = g.pad_overlaps[0]
        assert g.sealed[0] == (1.0 - covered <= 0.3 + 1e-9)
        expected = 60e3 * covered * area_mm2 * 1e-6 * (1.0 - (1.0 - covered))
        assert g.holding_force_n == pytest.approx(expected if g.sealed[0] else 0.0, rel=1e-9)
    assert any(g.sealed[0] and g.pad_overlaps[0] < 1.0 for g in grasps)  # seals over a hole
    assert any(not g.sealed[0] for g in grasps)


def test_peel_safety_falls_with_the_lever_arm_as_the_formula_says():
    """A plain 300 x 200 x 2 mm steel plate (0.942 kg) on one fully covered Ø20 cup.

    The cup pulls F = 60 kPa x its area; the weight W acts at the plate's centre, d from
    the cup; the part turns about the cup's edge, r = 10 mm from its centre:
    peel_safety = F r / (W d).
    """
    part = make_part(*shapes.plate_with_holes(holes=[]))
    cup = _cup()
    settings = Settings(min_safety=2.0)
    grasps = generate_grasps(part, cup, settings).selected.grasps
    weight = part.volume_mm3 * 7.85e-6 * GRAVITY_M_S2
    force = 60e3 * cup.footprint(1.0).sum() * 1e-6
    rows = []
    for g in grasps:
        if g.pad_overlaps != (1.0,):
            continue
        d = float(np.hypot(*(g.position_mm[:2] - part.center_of_gravity_mm[:2])))
        assert g.holding_force_n == pytest.approx(force)
        assert g.safety_factor == pytest.approx(force / weight)
        if d > 20.0:
            # r and d on the 1 mm raster: within half a pixel of the exact 10 mm and d
            assert g.peel_safety == pytest.approx(force * 10.0 / (weight * d), rel=0.06)
            rows.append((d, g.peel_safety, g.holds))
    assert len(rows) > 50
    # Falls as 1 / d: five times the lever, a fifth of the safety.
    near_peel = [p for d, p, _ in rows if d < 30]
    far_peel = [p for d, p, _ in rows if d > 150]
    assert max(far_peel) < min(near_peel) / 4
    # At the centre the grasp holds; in a corner, 150 mm off, the same cup peels off.
    near = min(grasps, key=lambda g: np.hypot(*(g.position_mm[:2] - part.center_of_gravity_mm[:2])))
    assert near.holds is True
    corner = [h for d, _, h in rows if d > 150]
    assert corner and not any(corner)


def test_contact_reach_and_centroid_against_a_direct_loop(rng):
    mask = rng.random((40, 50)) > 0.3
    height = rng.normal(0.0, 1.0, mask.shape).astype(np.float32)
    pads = rng.random((2, 9, 9)) > 0.4
    rims = pads & (rng.random(pads.shape) > 0.5)
    rows = rng.integers(0, 40, 30)
    cols = rng.integers(0, 50, 30)
    towards = rng.normal(size=(30, 2))
    towards /= np.linalg.norm(towards, axis=1, keepdims=True)
    got = contact_at(
        mask,
        pads,
        rows=rows,
        cols=cols,
        height_mm=height,
        tolerance_mm=0.8,
        rims=rims,
        towards=towards,
    )
    for i, (r, c) in enumerate(zip(rows, cols, strict=True)):
        for p in range(2):
            pix, rim, total, reach = 0, 0, np.zeros(2), -np.inf
            for a in range(9):
                for b in range(9):
                    rr, cc = r + a - 4, c + b - 4
                    if not pads[p, a, b] or not (0 <= rr < 40 and 0 <= cc < 50):
                        continue
                    if mask[rr, cc] and abs(height[rr, cc] - height[r, c]) <= 0.8:
                        pix += 1
                        rim += bool(rims[p, a, b])
                        total += (a - 4, b - 4)
                        reach = max(reach, (a - 4) * towards[i, 0] + (b - 4) * towards[i, 1])
            assert got.pixels[i, p] == pix and got.rim_pixels[i, p] == rim
            np.testing.assert_allclose(got.offset_sum[i, p], total)
            assert got.reach[i, p] == pytest.approx(reach)
