"""Gripper orientation, multi-pad grippers and holding force, on parts with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from o3dgrasp import InvalidInputError, Settings, generate_grasps
from o3dgrasp.contact import pad_overlaps_at
from o3dgrasp.gripper import Gripper, Pad, gripper_from_dict
from o3dgrasp.part import make_part
from o3dgrasp.projection import project_part
from o3dgrasp.testing import shapes

MAGNET = Gripper(
    "magnet",
    "magnetic",
    0.3,
    (Pad("rect", 0, 0, width_mm=40.0, height_mm=20.0),),
    holding_n_per_cm2=12.0,
)
CUPS = tuple(
    Pad("circle", x, y, diameter_mm=15.0) for x, y in [(-20, -20), (20, -20), (-20, 20), (20, 20)]
)


def _rotation_z(deg):
    a = math.radians(deg)
    m = np.eye(4)
    m[:2, :2] = [[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]
    return m


def test_magnet_lies_along_a_narrow_strip():
    strip = make_part(*shapes.narrow_strip(size_xy=(300, 25)))
    result = generate_grasps(strip, MAGNET, Settings(angle_step_deg=15.0))
    best = result.selected.grasps[0]
    x_axis = best.object_from_tcp[:3, 0]
    along = math.degrees(math.acos(min(1.0, abs(x_axis @ [1.0, 0, 0]))))
    assert along <= 15.0 and best.overlap_gripper == pytest.approx(1.0)
    assert result.selected.symmetry_deg == 180.0
    assert result.selected.angles_deg == tuple(float(a) for a in range(0, 180, 15))
    # The same magnet turned by 90 degrees at that spot hangs over the strip's edges.
    view = next(v for v in result.views if v.name == best.view)
    r, c = np.array([best.pixel[0]]), np.array([best.pixel[1]])
    across = MAGNET.pad_footprints(1.0, best.angle_deg + 90.0)
    assert pad_overlaps_at(view.mask, across, rows=r, cols=c)[0, 0] / across.sum() < 0.7


def test_rotating_the_part_rotates_the_best_angle():
    v, t = shapes.narrow_strip(size_xy=(300, 25))
    settings = Settings(angle_step_deg=15.0, view_axes="world", max_grasps=1)
    base = generate_grasps(make_part(v, t), MAGNET, settings).selected.grasps[0]
    turned = make_part(shapes.transform_vertices(v, _rotation_z(37.0)), t)
    grasp = generate_grasps(turned, MAGNET, settings).selected.grasps[0]
    # In the file's axes the best angle turns with the part (within the angle step),
    # modulo the magnet's 180 degree symmetry.
    diff = (grasp.angle_deg - base.angle_deg - 37.0 + 90.0) % 180.0 - 90.0
    assert abs(diff) <= 15.0
    # In the part's principal frame the grasp's TCP x axis turns by exactly 37 degrees.
    principal = Settings(angle_step_deg=15.0, max_grasps=1)
    a = generate_grasps(make_part(v, t), MAGNET, principal).selected.grasps[0]
    b = generate_grasps(turned, MAGNET, principal).selected.grasps[0]
    xa, xb = _rotation_z(37.0)[:3, :3] @ a.object_from_tcp[:3, 0], b.object_from_tcp[:3, 0]
    assert abs(xa @ xb) == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize(
    ("pads", "expected"),
    [
        ((Pad("circle", 0, 0, diameter_mm=30.0),), 0.0),
        (CUPS, 90.0),
        ((Pad("rect", 0, 0, width_mm=40.0, height_mm=20.0),), 180.0),
        ((Pad("rect", 0, 0, width_mm=30.0, height_mm=30.0),), 90.0),
        (
            tuple(Pad("circle", x, y, diameter_mm=10.0) for x, y in [(0, 0), (30, 0), (0, 30)]),
            360.0,
        ),
        (
            tuple(
                Pad("circle", 30 * math.cos(a), 30 * math.sin(a), diameter_mm=10.0)
                for a in np.radians([90, 210, 330])
            ),
            120.0,
        ),
    ],
    ids=["circle", "2x2 array", "rectangle", "square", "L of 3 cups", "triangle of 3 cups"],
)
def test_symmetry_detection(pads, expected):
    assert Gripper("g", "vacuum", 1.0, pads).symmetry_deg() == expected


def _pad_centres_in_object(grasp, pads):
    pts = np.array([[p.x_mm, p.y_mm, 0.0, 1.0] for p in pads])
    return (grasp.object_from_tcp @ pts.T).T[:, :3]


def _fraction_over_material(center_xy, diameter, hole_xy, hole_d, size):
    step = 0.1
    g = np.arange(-diameter / 2 + step / 2, diameter / 2, step)
    x, y = np.meshgrid(g, g)
    inside = x * x + y * y < (diameter / 2) ** 2
    px, py = x[inside] + center_xy[0], y[inside] + center_xy[1]
    on = (px >= 0) & (px <= size[0]) & (py >= 0) & (py <= size[1])
    on &= (px - hole_xy[0]) ** 2 + (py - hole_xy[1]) ** 2 >= (hole_d / 2) ** 2
    return on.mean()


def test_per_pad_flags_over_a_hole_under_one_cup():
    size, hole, hole_d = (200.0, 160.0), (100.0, 80.0), 16.0
    part = make_part(*shapes.plate_with_holes(size_xy=size, holes=[(*hole, hole_d)]))
    cups = Gripper("cups", "vacuum", 1.5, CUPS, switchable=True, pad_min_overlap=0.9)
    # One angle (step = the 90 degree period), so the array cannot turn a cup off the hole.
    settings = Settings(grid_mm=(5.0, 5.0), angle_step_deg=90.0)
    grasps = generate_grasps(part, cups, settings).selected.grasps
    one_off = 0
    near_hole = [
        g
        for g in grasps
        if np.linalg.norm(_pad_centres_in_object(g, CUPS)[:, :2] - hole, axis=1).min() < 20
    ]
    assert len(near_hole) > 10
    for g in near_hole + list(grasps[:20]):
        centres = _pad_centres_in_object(g, CUPS)
        expected = [_fraction_over_material(c[:2], 15.0, hole, hole_d, size) for c in centres]
        # The pad placed by the pose covers what the footprint said (pixel error only):
        # this also pins down the mirrored gripper frame seen from the viewer.
        np.testing.assert_allclose(g.pad_overlaps, expected, atol=0.06)
        for frac, on in zip(expected, g.pads_on, strict=True):
            if abs(frac - 0.9) > 0.06:
                assert on == (frac >= 0.9)
        one_off += sum(g.pads_on) == 3
        # Switchable: the gripper-level overlap counts the switched-on cups only.
        on_share = sum(f for f, on in zip(g.pad_overlaps, g.pads_on, strict=True) if on) / 4
        assert g.overlap_gripper == pytest.approx(on_share, abs=0.01)
    assert one_off > 0, "some grasps must have exactly one cup over the hole switched off"


def test_holding_force_on_a_plain_plate_matches_a_hand_calculation():
    plate = make_part(*shapes.box((100.0, 50.0, 2.0), center=(50, 25, 1)))
    weight = 100 * 50 * 2 * 1e-3 * 7.85 * 1e-3 * 9.80665  # 10 cm3 of steel: 0.77 N
    pad = Gripper("pad", "vacuum", 1.0, (Pad("circle", 0, 0, diameter_mm=20.0),), vacuum_kpa=60.0)
    settings = Settings(pixel_size_mm=0.25, accel_m_s2=4.903325, max_grasps=1)
    result = generate_grasps(plate, pad, settings)
    g = result.selected.grasps[0]
    force = 60e3 * math.pi * 0.01**2  # 18.85 N over a fully covered 20 mm pad
    assert result.part_weight_n == pytest.approx(weight, rel=1e-9)
    assert g.holding_force_n == pytest.approx(force, rel=0.01)
    assert g.safety_factor == pytest.approx(force / (weight * 1.5), rel=0.01)
    assert g.holds
    magnet = generate_grasps(plate, MAGNET, settings).selected.grasps[0]
    assert magnet.holding_force_n == pytest.approx(12.0 * 8.0, rel=0.01)  # 12 N/cm2 x 8 cm2


def test_grasps_that_do_not_hold_are_flagged_and_ranked_last(holed_plate):
    pad = Gripper("pad", "vacuum", 3.0, (Pad("circle", 0, 0, diameter_mm=20.0),))
    grasps = generate_grasps(
        holed_plate, pad, Settings(mass_kg=0.9, min_safety=2.1)
    ).selected.grasps
    holds = [g.holds for g in grasps]
    assert any(holds) and not all(holds)
    assert holds == sorted(holds, reverse=True)
    assert all(
        (g.safety_factor >= 2.1 and g.peel_safety >= 2.1 and any(g.sealed)) == g.holds
        for g in grasps
    )
    assert min(g.overlap_gripper for g in grasps if g.holds) > 0.99  # 18.85 N x 0.99 / 8.83 N


def test_open_mesh_without_a_mass_still_grasps_and_judges_no_safety(caplog):
    v, t = shapes.box((50, 50, 2), center=(25, 25, 1))
    top = v[t][:, :, 2].min(axis=1) == 2.0
    open_part = make_part(v, t[~top], path="open.stl")
    pad = Gripper("pad", "vacuum", 1.0, (Pad("circle", 0, 0, diameter_mm=20.0),))
    with caplog.at_level("WARNING", logger="o3dgrasp"):
        result = generate_grasps(open_part, pad)
    assert "open.stl: the mesh is not closed, so the part's mass is unknown" in caplog.text
    assert "--mass KG" in caplog.text
    assert result.part_mass_kg is None and result.part_weight_n is None
    grasps = result.selected.grasps
    assert grasps and all(g.safety_factor is None and g.peel_safety is None for g in grasps)
    # A cup that seals cannot be judged; one that does not seal never holds.
    assert all(g.holds is (None if any(g.sealed) else False) for g in grasps)
    assert all(g.holding_force_n > 0 for g in grasps if g.holds is None)
    # Ranked by score alone, those known not to hold last.
    unknown = [g.score for g in grasps if g.holds is None]
    assert unknown == sorted(unknown, reverse=True)
    assert [g.holds for g in grasps] == sorted((g.holds for g in grasps), key=lambda h: h is False)
    with_mass = generate_grasps(open_part, pad, Settings(mass_kg=0.04))
    assert with_mass.part_mass_kg == 0.04
    assert all(g.holds is not None for g in with_mass.selected.grasps)


def test_switchable_maps_agree_with_a_direct_gather(rng):
    part = make_part(
        *shapes.plate_with_holes(size_xy=(120, 90), holes=[(40, 40, 20), (85, 55, 14)])
    )
    cups = Gripper("cups", "vacuum", 1.5, CUPS, switchable=True)
    result = generate_grasps(part, cups, Settings(angle_step_deg=30.0))
    view = result.views[0]
    m = result.selected.heatmaps[0]
    rows, cols = np.nonzero(view.mask)
    pick = rng.choice(len(rows), 300, replace=False)
    rows, cols = rows[pick], cols[pick]
    for a, angle in enumerate(result.selected.angles_deg):
        here = m.angle_index[rows, cols] == a
        if not here.any():
            continue
        pads = cups.pad_footprints(1.0, angle)
        counts = pad_overlaps_at(view.mask, pads, rows=rows[here], cols=cols[here])
        on = counts >= 0.9 * pads.sum(axis=(1, 2))
        np.testing.assert_array_equal(m.H_o[rows[here], cols[here]], (counts * on).sum(axis=1))


@pytest.mark.parametrize(
    ("extra", "words"),
    [
        ({"kind": "magnetic"}, "needs `holding_n_per_cm2`"),
        ({"holding_n_per_cm2": 10.0}, "is for magnetic grippers"),
        (
            {"kind": "magnetic", "holding_n_per_cm2": 10.0, "vacuum_kpa": 50.0},
            "is for vacuum grippers",
        ),
        ({"pad_min_overlap": 1.5}, "`pad_min_overlap` must be in (0, 1]"),
        ({"switchable": "yes"}, "`switchable` must be true or false"),
        ({"angle_step": 0}, "`angle_step` must be finite and > 0"),
        ({"vacuum_kpa": -60}, "`vacuum_kpa` must be finite and > 0"),
        ({"vacuum_kpa": 500}, "`vacuum_kpa` must be finite and > 0 and <= 101.325"),
    ],
)
def test_bad_holding_keys(extra, words):
    data = {"pads": [{"shape": "circle", "diameter": 10.0}], **extra}
    with pytest.raises(InvalidInputError) as info:
        gripper_from_dict(data, path="g.toml")
    assert words in str(info.value)


def test_overlapping_pads_are_rejected():
    data = {
        "pads": [
            {"shape": "circle", "diameter": 10.0},
            {"shape": "circle", "diameter": 10.0, "x": 6.0},
        ]
    }
    with pytest.raises(InvalidInputError, match="pads #1 and #2 overlap"):
        gripper_from_dict(data, path="g.toml")


def test_views_are_projected_once_for_every_gripper_and_angle(holed_plate, monkeypatch):
    from o3dgrasp import heatmaps

    calls = {"part_spectra": 0}
    original = heatmaps.part_spectra

    def counting(*args, **kwargs):
        calls["part_spectra"] += 1
        return original(*args, **kwargs)

    monkeypatch.setattr(heatmaps, "part_spectra", counting)
    views = project_part(holed_plate)
    result = generate_grasps(
        holed_plate, [MAGNET, Gripper("cups", "vacuum", 1.5, CUPS)], views=views
    )
    assert calls["part_spectra"] == sum(v.kept for v in views) == 2
    assert len(result.grippers[0].angles_deg) + len(result.grippers[1].angles_deg) == 12 + 6


def test_material_far_below_the_contact_point_is_no_contact():
    # 4 mm wide ribs stand 6 mm above the plate: a 50 mm pad on a rib top covers the plate
    # in projection (H_og ~ 1), but only the rib within its 5 mm compliance touches it.
    part = make_part(*shapes.ribbed_plate(size_xy=(200, 150), rib_height_mm=6, rib_width_mm=4))
    # A foam pad that seals however little of it is covered, without derating: its force
    # is then the vacuum times the contact area alone.
    pad = Gripper(
        "pad",
        "vacuum",
        5.0,
        (Pad("circle", 0, 0, diameter_mm=50.0),),
        seal="foam",
        max_open_fraction=0.99,
        open_derating=0.0,
    )
    paper = generate_grasps(part, pad, Settings(overlap_mode="paper")).selected.grasps
    on_ribs = [g for g in paper if abs(g.position_mm[2] - 8.0) < 1e-3]
    assert on_ribs and max(g.overlap_gripper for g in on_ribs) > 0.9  # the paper's H_og
    grasps = generate_grasps(part, pad).selected.grasps
    on_ribs = [g for g in grasps if abs(g.position_mm[2] - 8.0) < 1e-3]
    # contact-true H_og (the default) is the pad's contact fraction
    assert on_ribs and all(g.overlap_gripper == pytest.approx(g.pad_overlaps[0]) for g in on_ribs)
    rib_share = 4 * 50 / (math.pi * 25**2)  # at most a 4 x 50 mm strip of the disc
    assert all(g.pad_overlaps[0] <= rib_share + 0.03 for g in on_ribs)
    # The holding force uses that contact area, not the projected overlap.
    footprint_mm2 = pad.footprint(1.0).sum()
    for g in on_ribs:
        assert g.holding_force_n == pytest.approx(60e3 * g.pad_overlaps[0] * footprint_mm2 * 1e-6)
