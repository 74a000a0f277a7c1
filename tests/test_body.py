"""The gripper's body ([[body]]): reading, rasterising, and the clearance check on a view."""

from __future__ import annotations

import math

import numpy as np
import pytest

from o3dgrasp import InvalidInputError, generate_grasps
from o3dgrasp.clearance import body_collisions
from o3dgrasp.gripper import Gripper, Pad, angle_plan, gripper_from_dict, load_gripper
from o3dgrasp.gripper.body import body_footprints, body_plan
from o3dgrasp.part import make_part
from o3dgrasp.projection import project_part
from o3dgrasp.settings import Settings
from o3dgrasp.testing import shapes

from .conftest import write_mesh

WORLD = Settings(view_axes="world")


def _cup(holder_mm: float, *, z_min: float = 5.0, compliance: float = 1.0, **extra) -> Gripper:
    """A Ø50 pad on a holder of *holder_mm* (the example in docs/formats.md)."""
    return gripper_from_dict(
        {
            "name": f"cup_on_{holder_mm:g}",
            "compliance": compliance,
            "pads": [{"shape": "circle", "diameter": 50.0}],
            "body": [{"shape": "cylinder", "diameter": holder_mm, "z_min": z_min, "z_max": 60.0}],
            **extra,
        }
    )


# ------------------------------------------------------------------------------ reading


def test_body_tables_are_read_in_the_gripper_frame():
    g = gripper_from_dict(
        {
            "pads": [{"shape": "circle", "diameter": 20.0}],
            "body": [
                {"shape": "cylinder", "diameter": 30.0, "z_min": 4.0, "z_max": 40.0},
                {"shape": "box", "width": 20, "height": 10, "angle": 30, "x": 25, "y": -3,
                 "z_min": 10, "z_max": 25},
            ],
        }
    )
    cyl, box = g.body
    assert (cyl.shape, cyl.diameter_mm, cyl.z_min_mm, cyl.z_max_mm) == ("cylinder", 30, 4, 40)
    assert (box.shape, box.width_mm, box.height_mm, box.angle_deg) == ("box", 20, 10, 30)
    assert (box.x_mm, box.y_mm) == (25, -3)
    assert box.radius_mm == pytest.approx(math.hypot(25, 3) + math.hypot(10, 5))
    # no body: the gripper is built exactly as before
    assert gripper_from_dict({"pads": [{"shape": "circle", "diameter": 20.0}]}).body == ()


@pytest.mark.parametrize(
    ("body", "words"),
    [
        ({"shape": "cone", "z_min": 0, "z_max": 1}, "unknown body shape 'cone'"),
        ({"shape": "cylinder", "z_min": 0, "z_max": 5}, "a cylinder needs `diameter`"),
        ({"shape": "box", "width": 5, "z_min": 0, "z_max": 5}, "a box needs `width`, `height`"),
        ({"shape": "cylinder", "diameter": 5, "z_min": -1, "z_max": 5}, "z_min` must be finite and >= 0"),
        ({"shape": "cylinder", "diameter": 5, "z_min": 5, "z_max": 5}, "z_max` must be finite and > 5"),
        ({"shape": "cylinder", "diameter": 0, "z_min": 0, "z_max": 5}, "diameter` must be finite and > 0"),
        ({"shape": "cylinder", "diameter": 5, "z_min": 0, "z_max": 5, "hight": 3}, "unknown key 'hight'"),
        ({"shape": "mesh", "mesh": "holder.stl", "z_min": 3}, "unknown key 'z_min'"),
    ],
)
def test_bad_body_tables_name_the_table_and_the_key(body, words):
    with pytest.raises(InvalidInputError, match="grip.toml") as info:
        gripper_from_dict(
            {"pads": [{"shape": "circle", "diameter": 20.0}], "body": [body]}, path="grip.toml"
        )
    assert words in str(info.value) and "[[body]] #1" in str(info.value)


def test_body_must_be_a_list_of_tables():
    with pytest.raises(InvalidInputError, match="non-empty list of \\[\\[body\\]\\] tables"):
        gripper_from_dict({"pads": [{"shape": "circle", "diameter": 20.0}], "body": {"x": 1}})


# ------------------------------------------------------------------------------ rasterising


@pytest.mark.parametrize("angle", [0.0, 15.0, 90.0, 203.0])
@pytest.mark.parametrize("pixel", [1.0, 0.5])
def test_cylinders_and_boxes_rasterise_like_pads(angle, pixel):
    """The body and the pads use one raster rule (mirrored frame, half-open edges)."""
    pads = (
        Pad("circle", 12.0, -7.0, diameter_mm=9.0),
        Pad("rect", -6.0, 4.0, width_mm=14.0, height_mm=6.0, angle_deg=35.0),
    )
    g = gripper_from_dict(
        {
            "pads": [{"shape": "circle", "diameter": 1.0, "x": 40.0}],
            "body": [
                {"shape": "cylinder", "diameter": 9, "x": 12, "y": -7, "z_min": 0, "z_max": 1},
                {"shape": "box", "width": 14, "height": 6, "angle": 35, "x": -6, "y": 4,
                 "z_min": 0, "z_max": 1},
            ],
        }
    )
    body = body_footprints(g.body, pixel, angle)
    expected = Gripper("p", "vacuum", 1.0, pads).pad_footprints(pixel, angle)
    assert body.shape == expected.shape  # both hold the farthest point, and no more
    assert np.array_equal(body, expected)


def test_a_body_breaks_the_symmetry_of_its_pads():
    round_holder = _cup(62.0)
    assert round_holder.symmetry_deg() == 0.0  # a circle on a circle: any angle
    hose = gripper_from_dict(
        {
            "pads": [{"shape": "circle", "diameter": 50.0}],
            "body": [{"shape": "box", "width": 10, "height": 10, "x": 40, "z_min": 5, "z_max": 20}],
        }
    )
    assert hose.symmetry_deg() == 360.0
    assert len(angle_plan(hose, pixel_size_mm=1.0, angle_step_deg=30).angles_deg) == 12


def test_elements_above_lose_the_pixels_of_the_ones_below():
    g = gripper_from_dict(
        {
            "compliance": 2.0,
            "pads": [{"shape": "circle", "diameter": 20.0}],
            "body": [
                {"shape": "cylinder", "diameter": 60, "z_min": 30, "z_max": 50},
                {"shape": "cylinder", "diameter": 40, "z_min": 0.5, "z_max": 30},
            ],
        }
    )
    plan = angle_plan(g, pixel_size_mm=1.0)
    # sorted by lower face, which the pads' compliance raises to 2 mm
    assert plan.body_lower_mm.tolist() == [2.0, 30.0]
    inner, outer = plan.body_footprints[0]
    full = body_footprints(g.body, 1.0)
    assert np.array_equal(inner, full[1]) and not (inner & outer).any()
    assert np.array_equal(inner | outer, full[0] | full[1])


# ------------------------------------------------------------------------------ the check


def _brute_collisions(mask, height, footprints, lower):
    """Every anchor, angle, element and kernel pixel in Python loops."""
    a_count, e_count, kk, _ = footprints.shape
    k = kk // 2
    h, w = mask.shape
    out = np.zeros((a_count, h, w), bool)
    for a in range(a_count):
        for r in range(h):
            for c in range(w):
                if not mask[r, c]:
                    continue
                for e in range(e_count):
                    for i, j in zip(*np.nonzero(footprints[a, e]), strict=True):
                        rr, cc = r + i - k, c + j - k
                        inside = 0 <= rr < h and 0 <= cc < w and mask[rr, cc]
                        if inside and height[rr, cc] > height[r, c] + lower[e] + 1e-4:
                            out[a, r, c] = True
    return out


@pytest.mark.parametrize("seed", range(4))
def test_body_collisions_match_a_brute_force(seed):
    rng = np.random.default_rng(seed)
    mask = rng.random((14, 17)) < 0.8
    height = np.where(mask, rng.integers(0, 8, mask.shape) * 1.5, np.nan).astype(np.float32)
    footprints = rng.random((2, 3, 7, 7)) < 0.3
    footprints[1, 2] = False  # an element that vanished (below another one) at one angle
    footprints[0, 0, 1:, :] = False  # a kernel that keeps away from its centre
    lower = np.array([0.0, 1.5, 4.0])
    got = body_collisions(mask, height, footprints, lower_mm=lower)
    assert np.array_equal(got, _brute_collisions(mask, height, footprints, lower))
    assert got.any() and not got.all()


def test_body_collisions_check_their_inputs():
    mask, height = np.ones((4, 4), bool), np.zeros((4, 4), np.float32)
    with pytest.raises(InvalidInputError, match="E = len\\(lower_mm\\)"):
        body_collisions(mask, height, np.ones((1, 2, 3, 3), bool), lower_mm=np.zeros(3))
    with pytest.raises(InvalidInputError, match="lower_mm must be finite and >= 0"):
        body_collisions(mask, height, np.ones((1, 1, 3, 3), bool), lower_mm=np.array([-1.0]))


# An exact reference: a plate with boxes standing on it is a height field from +z, so a body
# element hits it exactly when its outline meets a box's rectangle whose top is above the
# element's lower face (every box reaches down to the plate, through the whole column the
# element sweeps on its way in along the approach).


def _boxes_part(rng):
    plate = shapes.box((120.0, 90.0, 2.0), center=(60.0, 45.0, 1.0))
    meshes, rects = [plate], []
    for _ in range(6):
        w, d = rng.uniform(3, 20, 2)
        x, y = rng.uniform(10, 110), rng.uniform(10, 80)
        top = rng.uniform(3, 40)
        meshes.append(shapes.box((w, d, top - 1.0), center=(x, y, (top + 1.0) / 2)))
        rects.append((x - w / 2, x + w / 2, y - d / 2, y + d / 2, top))
    vertices = np.concatenate([m[0] for m in meshes])
    offsets = np.cumsum([0] + [len(m[0]) for m in meshes[:-1]])
    triangles = np.concatenate([m[1] + o for m, o in zip(meshes, offsets, strict=True)])
    return make_part(vertices, triangles, path="boxes"), np.array(rects)


def _outline_in_image(element, tcp_xy, angle_deg, grow_mm):
    """The element's outline (grown by *grow_mm*, shrunk if negative) in the view's image
    plane, with the TCP at *tcp_xy*: (kind, data)."""
    a = math.radians(angle_deg)

    def to_image(gx, gy):  # the mirrored map of Gripper.pad_footprints
        return (
            tcp_xy[0] + gx * math.cos(a) + gy * math.sin(a),
            tcp_xy[1] + gx * math.sin(a) - gy * math.cos(a),
        )

    if element.shape == "cylinder":
        return "disc", (*to_image(element.x_mm, element.y_mm), element.diameter_mm / 2 + grow_mm)
    hw, hh = element.width_mm / 2 + grow_mm, element.height_mm / 2 + grow_mm
    t = math.radians(element.angle_deg)
    corners = []
    for u, v in ((-hw, -hh), (hw, -hh), (hw, hh), (-hw, hh)):
        gx = element.x_mm + u * math.cos(t) - v * math.sin(t)
        gy = element.y_mm + u * math.sin(t) + v * math.cos(t)
        corners.append(to_image(gx, gy))
    return "polygon", np.array(corners)


def _meets(outline, rect) -> bool:
    x0, x1, y0, y1 = rect
    kind, data = outline
    if kind == "disc":
        cx, cy, r = data
        if r <= 0:
            return False
        dx, dy = max(x0 - cx, 0, cx - x1), max(y0 - cy, 0, cy - y1)
        return dx * dx + dy * dy < r * r
    # separating axes of two convex polygons: the rectangle's axes and the outline's edges
    square = np.array([(x0, y0), (x1, y0), (x1, y1), (x0, y1)])
    edges = np.diff(np.vstack([data, data[:1]]), axis=0)
    for axis in (np.array([1.0, 0.0]), np.array([0.0, 1.0]), *(np.array([-e[1], e[0]]) for e in edges)):
        p, q = data @ axis, square @ axis
        if p.max() <= q.min() or q.max() <= p.min():
            return False
    return True


@pytest.mark.parametrize("seed", range(3))
def test_body_check_agrees_with_exact_geometry_on_random_parts(seed):
    rng = np.random.default_rng(100 + seed)
    part, rects = _boxes_part(rng)
    gripper = gripper_from_dict(
        {
            "compliance": 1.0,
            "pads": [{"shape": "circle", "diameter": 8.0}],
            "body": [
                {"shape": "cylinder", "diameter": float(rng.uniform(12, 30)),
                 "x": float(rng.uniform(-6, 6)), "y": float(rng.uniform(-6, 6)),
                 "z_min": float(rng.uniform(2, 12)), "z_max": 60.0},
                {"shape": "box", "width": float(rng.uniform(5, 15)),
                 "height": float(rng.uniform(5, 15)), "angle": float(rng.uniform(0, 90)),
                 "x": float(rng.uniform(15, 25)), "y": float(rng.uniform(-10, 10)),
                 "z_min": float(rng.uniform(0, 6)), "z_max": 30.0},
            ],
        }
    )
    px = 1.0
    plan = angle_plan(gripper, pixel_size_mm=px, angle_step_deg=45.0)
    view = next(v for v in project_part(part, pixel_size_mm=px, view_axes="world") if v.name == "+z")
    hits = body_collisions(view.mask, view.height_mm, plan.body_footprints, lower_mm=plan.body_lower_mm)
    # the boxes in the view's pixel frame (x, y along columns and rows); heights are z, as
    # the part's lowest point is at z = 0
    lo = view.object_to_pixel_xy(np.c_[rects[:, [0, 2]], np.zeros(len(rects))])
    hi = view.object_to_pixel_xy(np.c_[rects[:, [1, 3]], np.zeros(len(rects))])
    seen = [
        (min(a[0], b[0]), max(a[0], b[0]), min(a[1], b[1]), max(a[1], b[1]), top)
        for a, b, top in zip(lo, hi, rects[:, 4], strict=True)
    ]
    rows, cols = np.nonzero(view.mask)
    pick = rng.choice(len(rows), 250, replace=False)
    counted = {True: 0, False: 0}
    for r, c in zip(rows[pick], cols[pick], strict=True):
        tcp = ((c + 0.5) * px, (r + 0.5) * px)
        h0 = float(view.height_mm[r, c])
        for a, angle in enumerate(plan.angles_deg):
            def exact(grow, tcp=tcp, h0=h0, angle=angle):
                return any(
                    top > h0 + max(e.z_min_mm, gripper.compliance_mm)
                    and _meets(_outline_in_image(e, tcp, angle, grow), (x0, x1, y0, y1))
                    for e in gripper.body
                    for x0, x1, y0, y1, top in seen
                )
            got = bool(hits[a, r, c])
            counted[got] += 1
            # a pixel's centre decides (a height step within a quarter pixel of it):
            # shrunk by 1.5 px, the outline surely covers a centre on the box; grown by
            # 0.75 px it surely reaches every centre the raster saw on one
            if exact(-1.5 * px):
                assert got, (r, c, angle)
            if got:
                assert exact(0.75 * px), (r, c, angle)
    assert min(counted.values()) > 50  # both answers are well represented


# ------------------------------------------------------------------------------ mesh bodies


def _holder_mesh(tmp_path, *, units="mm"):
    """A cup holder as a solid of revolution in the gripper frame (z towards the part):
    Ø30 from 2 to 12 mm above the contact plane, Ø62 from 12 to 40 mm."""
    scale = 1000.0 if units == "m" else 1.0
    profile = [(0.0, -40.0), (31.0, -40.0), (31.0, -12.0), (15.0, -12.0), (15.0, -2.0), (0.0, -2.0)]
    v, t = shapes.revolve_profile(profile, segments=96)
    return write_mesh(tmp_path / "holder.stl", v / scale, t)


def test_a_mesh_body_is_sliced_into_the_bands_that_widen_it(tmp_path):
    _holder_mesh(tmp_path)
    toml = tmp_path / "cup.toml"
    toml.write_text(
        'compliance = 1.0\n[[pads]]\nshape = "circle"\ndiameter = 25.0\n'
        '[[body]]\nshape = "mesh"\nmesh = "holder.stl"\nband = 2.0\n',
        encoding="utf-8",
    )
    g = load_gripper(toml)
    assert [(e.z_min_mm, e.z_max_mm) for e in g.body] == [
        pytest.approx((2.0, 4.0)),
        pytest.approx((12.0, 14.0)),
    ]
    assert str(tmp_path / "holder.stl") in g.files
    cylinders = gripper_from_dict(
        {
            "pads": [{"shape": "circle", "diameter": 25.0}],
            "body": [
                {"shape": "cylinder", "diameter": 30, "z_min": 2, "z_max": 12},
                {"shape": "cylinder", "diameter": 62, "z_min": 12, "z_max": 40},
            ],
        }
    )
    for angle in (0.0, 33.0):
        mesh_fp = body_plan(g.body, (angle,), pixel_size_mm=1.0, floor_mm=1.0)["body_footprints"][0]
        exact = body_plan(cylinders.body, (angle,), pixel_size_mm=1.0, floor_mm=1.0)
        exact = exact["body_footprints"][0]
        d = (mesh_fp.shape[-1] - exact.shape[-1]) // 2  # the mesh's cells reach a bit farther
        assert d >= 0 and not mesh_fp[:, :d].any() and not mesh_fp[:, :, :d].any()
        mesh_fp = mesh_fp[:, d : d + exact.shape[-1], d : d + exact.shape[-1]]
        # the same outlines up to a few pixels on their rims (a 96-gon sampled on a grid
        # of 0.16 mm), of about 100 and 290 rim pixels
        for m, e in zip(mesh_fp, exact, strict=True):
            assert np.count_nonzero(m ^ e) <= 25, angle
        assert angle_plan(g, pixel_size_mm=1.0).body_lower_mm == pytest.approx([2.0, 12.0])


def test_a_mesh_body_may_not_reach_past_the_contact_plane(tmp_path):
    v, t = shapes.box((20.0, 20.0, 10.0), center=(0.0, 0.0, -3.0))  # z up to +2: into the part
    write_mesh(tmp_path / "bad.stl", v, t)
    with pytest.raises(InvalidInputError, match="below the contact plane"):
        gripper_from_dict(
            {
                "pads": [{"shape": "circle", "diameter": 20.0}],
                "body": [{"shape": "mesh", "mesh": "bad.stl"}],
            },
            path=str(tmp_path / "g.toml"),
        )


# ------------------------------------------------------------------------------ known answers


def _u_channel(length_mm: float = 200.0):
    """A U-channel: 55 mm inside, 2 mm sheet, walls 30 mm high, 200 mm long."""
    t, inner, wall = 2.0, 55.0, 30.0
    w = inner + 2 * t
    profile = [(0, 0), (w, 0), (w, wall), (w - t, wall), (w - t, t), (t, t), (t, wall), (0, wall)]
    return make_part(*shapes.extrude_profile(profile, length_mm=length_mm), path="u_channel")


def _floor_grasps(result, floor_mm=2.0):
    return [
        g for g in result.selected.grasps
        if g.view == "+z" and abs(g.position_mm[2] - floor_mm) < 1e-4
    ]


def test_a_holder_wider_than_the_channel_gets_no_grasp_on_its_floor():
    channel = _u_channel()
    pad_only = gripper_from_dict({"compliance": 1.0, "pads": [{"shape": "circle", "diameter": 50.0}]})
    assert _floor_grasps(generate_grasps(channel, pad_only, WORLD))  # the Ø50 pad fits in 55
    assert not _floor_grasps(generate_grasps(channel, _cup(62.0), WORLD))
    narrow = _floor_grasps(generate_grasps(channel, _cup(45.0), WORLD))
    assert narrow
    # the floor's grasps lie in the middle of the channel, where the Ø50 pad fits
    assert all(abs(g.position_mm[0] - 29.5) <= 3.0 for g in narrow)


def test_an_l_brackets_flange_blocks_the_grasps_whose_holder_would_hit_it():
    bracket = make_part(*shapes.l_bracket(), path="l_bracket")  # flange at x in [0, 3], 50 high

    def base_x(gripper):
        result = generate_grasps(bracket, gripper, WORLD)
        return np.array([g.position_mm[0] for g in result.selected.grasps
                         if g.view == "+z" and abs(g.position_mm[2] - 3.0) < 1e-4])

    pad_only = gripper_from_dict({"compliance": 1.0, "pads": [{"shape": "circle", "diameter": 50.0}]})
    free, held = base_x(pad_only), base_x(_cup(62.0))
    # the pad alone stays clear of the flange's pixels (x < 3) by its radius ...
    assert free.min() >= 3.0 + 25.0 - 0.5 and (free < 33.5).any()
    # ... the holder by its own: no TCP within 31 mm of the flange's last pixel centre
    assert held.min() >= 2.5 + 31.0 and len(held) < len(free)
    # a holder that starts above the flange's top clears it
    high = base_x(_cup(62.0, z_min=48.0))
    assert (high < 33.5).any()


def test_the_cup_of_the_formats_page_loads_and_clears_what_it_should(tmp_path):
    """docs/formats.md's example, a Ø50 pad on a Ø62 holder with a connector beside it."""
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "formats.md").read_text(encoding="utf-8")
    section = text[text.index("### The gripper's body") :]
    toml = section[section.index("```toml") + len("```toml") : section.index("```", section.index("```toml") + 7)]
    (tmp_path / "cup50.toml").write_text(toml, encoding="utf-8")
    cup = load_gripper(tmp_path / "cup50.toml")
    assert [(e.shape, e.z_min_mm) for e in cup.body] == [("cylinder", 8.0), ("box", 20.0)]
    assert cup.symmetry_deg() == 360.0  # the connector breaks the round cup's symmetry
    settings = Settings(view_axes="world", angle_step_deg=90.0)
    assert not _floor_grasps(generate_grasps(_u_channel(80.0), cup, settings))


def _surface_points(vertices, triangles, per_mm2, rng):
    """Points spread over a mesh's surface, about *per_mm2* per mm²."""
    a, b, c = (vertices[triangles[:, i]] for i in range(3))
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    counts = rng.poisson(area * per_mm2)
    tri = np.repeat(np.arange(len(triangles)), counts)
    u, v = rng.random((2, len(tri)))
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    return a[tri] + u[:, None] * (b - a)[tri] + v[:, None] * (c - a)[tri]


def test_no_reported_grasp_puts_its_body_into_the_part():
    """Pose every element by each grasp's own object_from_tcp and look for part surface
    points inside what it sweeps on the way in: its outline (less 1.5 px of raster) from
    its lower face up its height and the approach distance."""
    rng = np.random.default_rng(5)
    v, t = shapes.l_bracket()
    bracket = make_part(v, t, path="l_bracket")
    gripper = gripper_from_dict(
        {
            "compliance": 1.0,
            "pads": [{"shape": "circle", "diameter": 30.0}],
            "body": [
                {"shape": "cylinder", "diameter": 40.0, "z_min": 4.0, "z_max": 30.0},
                {"shape": "box", "width": 10.0, "height": 16.0, "x": 30.0, "y": 14.0,
                 "z_min": 2.0, "z_max": 12.0},
            ],
        }
    )
    grasps = generate_grasps(bracket, gripper, Settings(angle_step_deg=30.0)).selected.grasps
    assert len(grasps) > 100
    points = _surface_points(v, t, 1.0, rng)
    margin = 1.5
    reach = gripper.approach_distance_mm
    for g in grasps:
        tcp_from_object = np.linalg.inv(g.object_from_tcp)
        q = points @ tcp_from_object[:3, :3].T + tcp_from_object[:3, 3]
        height = -q[:, 2]  # above the contact plane, away from the part
        for e in gripper.body:
            band = (height > max(e.z_min_mm, gripper.compliance_mm) + 1e-3) & (
                height < e.z_max_mm + reach
            )
            dx, dy = q[band, 0] - e.x_mm, q[band, 1] - e.y_mm
            if e.shape == "cylinder":
                inside = np.hypot(dx, dy) < e.diameter_mm / 2 - margin
            else:
                inside = (np.abs(dx) < e.width_mm / 2 - margin) & (
                    np.abs(dy) < e.height_mm / 2 - margin
                )
            assert not inside.any(), (g.rank, g.view, g.pixel, e.source)
