"""``o3dgrasp pick``: the free grasps of the parts in a filled bin, checked against the meshes.

The scene is the demo bin of o3dgrasp.testing.bins (a hexagon fully covered by an
upside-down ribbed plate, a slotted plate partly under a strip, a hexagon leaning on the
wall, a free L-bracket), scanned from above with noise and outliers; its grasps are made
at 2 mm pixels for pad_small and cups_4.  The reference verdicts come from the meshes
themselves: a pad point is seen when a ray from the sensor first hits the scene there,
and the gripper's cylinder collides when points sampled on the meshes lie inside it.
"""

from __future__ import annotations

import json
import re
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from o3dgrasp._open3d import import_open3d
from o3dgrasp.bin import BinScene, PickSettings, check_picks, load_scene
from o3dgrasp.bin.checks import _placed, _stack, approach_distance_mm
from o3dgrasp.bin.sensor import RangeImage, SensorView
from o3dgrasp.bin.volumes import disc_points, pad_samples, sweep_rays
from o3dgrasp.cli import main
from o3dgrasp.errors import InvalidInputError
from o3dgrasp.settings import Settings
from o3dgrasp.testing import bins

ROOT = Path(__file__).resolve().parents[1]
BOX = "0,0,0,450,330,150"
#: Reference cases closer than this to the decision (mm of the cylinder, or seen fraction)
#: are left out: the scan resolves surfaces to about a point spacing.
BAND_MM = 3.0
SEEN_BAND = (0.8, 0.97)


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    folder = tmp_path_factory.mktemp("bin")
    parts = bins.demo_layout(seed=0)
    scan = bins.scan_bin(parts, points_per_mm2=0.5)
    written = bins.write_scene(
        folder, parts, scan, settings=Settings(pixel_size_mm=2.0), grippers=("pad_small", "cups_4")
    )
    scene = load_scene(written["scan"], written["poses"], bin=BOX)
    return parts, scene, check_picks(scene), folder


def _by_id(result, ident: str):
    return next(p for p in result.instances if p.id == ident)


def _reference(parts, scene: BinScene, *, settings: PickSettings, check: np.ndarray):
    """Per grasp: the seen fraction of its worst pad, the least share of a working pad on
    material, a sure collision, an unclear one."""
    o3d = import_open3d()
    tol = settings.surface_tolerance_mm
    up = np.asarray(settings.up)
    v, t = bins.scene_mesh(parts)
    world = o3d.t.geometry.RaycastingScene()
    world.add_triangles(v.astype(np.float32), t.astype(np.uint32))
    g = _stack(scene)
    G = len(g.instance)
    seen_fraction, material_share = np.full(G, np.nan), np.full(G, np.nan)
    for k, gripper in enumerate(g.grippers):
        s = pad_samples(gripper)
        back = gripper.compliance_mm + tol + 2.0
        for i, inst in enumerate(scene.instances):
            sel = np.flatnonzero((g.gripper == k) & (g.instance == i) & check)
            if not len(sel):
                continue
            own = o3d.t.geometry.RaycastingScene()
            m = inst.world_from_object
            own.add_triangles(
                (inst.part.vertices_mm @ m[:3, :3].T + m[:3, 3]).astype(np.float32),
                inst.part.triangles.astype(np.uint32),
            )
            poses = g.world_from_tcp[sel]
            o = _placed(poses, np.column_stack([s.xy, np.full(len(s.pad), -back)]))
            d = np.broadcast_to(poses[:, None, :3, 2], o.shape)
            rays = np.concatenate([o, d], -1).reshape(-1, 6).astype(np.float32)
            hit = own.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy().reshape(o.shape[:2])
            material = np.abs(hit - back) <= gripper.compliance_mm + tol
            e = o + np.where(material, hit, 0.0)[..., None] * d
            # From the sensor (far above) down to the point: is it the first surface?
            down = np.concatenate([e + 1000.0 * up, np.broadcast_to(-up, e.shape)], -1)
            first = world.cast_rays(o3d.core.Tensor(down.reshape(-1, 6).astype(np.float32)))
            seen = material & (first["t_hit"].numpy().reshape(o.shape[:2]) >= 1000.0 - 0.05)
            on = g.pads_on[sel][:, s.pad]
            worst, least = np.full(len(sel), np.inf), np.full(len(sel), np.inf)
            for pad in range(gripper.pad_count):
                m_ = (s.pad == pad)[None] & on & material
                pad_on = on[:, s.pad == pad].any(axis=1)
                frac = (seen & m_).sum(axis=1) / np.maximum(m_.sum(axis=1), 1)
                worst = np.where(pad_on, np.minimum(worst, frac), worst)
                share = m_.sum(axis=1) / max(int((s.pad == pad).sum()), 1)
                least = np.where(pad_on, np.minimum(least, share), least)
            seen_fraction[sel] = np.where(np.isfinite(worst), worst, 0.0)  # no pad on
            material_share[sel] = least
    points = bins._surface_points(v, t, 0.5)  # every mesh: the bin, the other parts, its own
    tree = cKDTree(points)
    sure, unclear = np.zeros(G, bool), np.zeros(G, bool)
    for k, gripper in enumerate(g.grippers):
        radius, clear = gripper.radius_mm, gripper.compliance_mm + tol
        reach = approach_distance_mm(gripper, settings)
        idx = np.flatnonzero((g.gripper == k) & check)
        poses = g.world_from_tcp[idx]
        centre = poses[:, :3, 3] - poses[:, :3, 2] * (reach + clear) / 2
        ball = np.hypot(radius + BAND_MM, (reach - clear) / 2 + BAND_MM)
        for j, near in enumerate(tree.query_ball_point(centre, ball, return_sorted=False)):
            if not near:
                continue
            local = (points[near] - poses[j, :3, 3]) @ poses[j, :3, :3]
            r, away = np.hypot(local[:, 0], local[:, 1]), -local[:, 2]
            inside = (r < radius - BAND_MM) & (away > clear + BAND_MM) & (away < reach - BAND_MM)
            band = (r < radius + BAND_MM) & (away > clear - BAND_MM) & (away < reach + BAND_MM)
            sure[idx[j]] = inside.any()
            unclear[idx[j]] = band.any() and not inside.any()
    return seen_fraction, material_share, sure, unclear


def test_verdicts_agree_with_the_meshes(demo):
    parts, scene, result, _ = demo
    settings = result.settings
    failed = np.concatenate([p.failed for p in result.instances])
    seen = np.concatenate([p.seen_fraction for p in result.instances])
    steep = failed[:, 0]
    checked = ~steep & ~failed[:, 1]
    ref_seen, share, sure, unclear = _reference(parts, scene, settings=settings, check=~steep)
    # covered: on the grasps within the tilt whose pads lie mostly on material (a pad on a
    # flange's 3 mm edge is a sliver the scan's pixels do not resolve: it counts as unseen),
    # where the reference is not on the edge of the decision
    clear = ~steep & (share >= 0.5) & ((ref_seen >= SEEN_BAND[1]) | (ref_seen <= SEEN_BAND[0]))
    ours, theirs = (
        seen[clear] >= settings.min_seen_fraction,
        ref_seen[clear] >= settings.min_seen_fraction,
    )
    assert clear.sum() > 1000 and theirs.sum() > 300 and (~theirs).sum() > 300
    assert (ours == theirs).mean() >= 0.995, np.flatnonzero(ours != theirs)
    # collision: on the grasps it was checked on (within the tilt, covered)
    clear = checked & ~unclear
    assert clear.sum() > 400 and sure[clear].sum() > 50 and (~sure[clear]).sum() > 200
    assert (failed[clear, 2] == sure[clear]).mean() >= 0.995


def test_a_part_fully_covered_by_another_gets_no_pick(demo):
    _, scene, result, _ = demo
    covered = _by_id(result, "hex_covered")
    assert len(covered.free) == 0
    assert covered.exposure < 0.05
    within = ~covered.failed[:, 0]
    assert within.any() and covered.failed[within, 1].all()  # every grasp within the tilt
    assert "hex_covered" not in [scene.instances[i].id for i in result.order]
    # the part lying on it can be picked, from its (former) bottom face
    top = _by_id(result, "ribbed_upside_down")
    assert len(top.free) > 0
    assert np.allclose(top.world_from_tcp[top.free][:, :3, 2], [0, 0, -1], atol=1e-6)


def test_the_cases_of_the_demo_bin(demo):
    _, scene, result, _ = demo
    leaning = _by_id(result, "hex_leaning")
    assert len(leaning.free) == 0 and leaning.failed[:, 0].all()  # 60 degrees: all too steep
    under, over = _by_id(result, "slots_under"), _by_id(result, "strip_over")
    assert 0.7 < under.exposure < 0.95 and over.exposure > 0.95
    assert len(under.free) > 0 and under.rejected()["covered"] > 0
    order = [scene.instances[i].id for i in result.order]
    assert order == ["bracket", "ribbed_upside_down", "strip_over", "slots_under"]
    for p in result.instances:
        r = p.rejected()
        assert sum(r.values()) + len(p.free) == len(p.verdict)
        assert set(r) == {"tilt", "covered", "collision", "holds"}


def test_tilt_and_holds(demo):
    _, scene, result, _ = demo
    strict = check_picks(scene, PickSettings(max_tilt_deg=0.5))
    for a, b in zip(result.instances, strict.instances, strict=True):
        assert set(b.free) <= set(a.free)
        assert np.all(b.tilt_deg[b.free] <= 0.5)
        approach = a.world_from_tcp[:, :3, 2]
        assert np.allclose(a.tilt_deg, np.degrees(np.arccos(np.clip(-approach[:, 2], -1, 1))))
    # holds null: not free unless --allow-unknown-holds
    unknown = replace(
        scene,
        instances=tuple(replace(i, holds=np.full(i.count, -1, np.int8)) for i in scene.instances),
    )
    assert not any(len(p.free) for p in check_picks(unknown).instances)
    allowed = check_picks(unknown, PickSettings(allow_unknown_holds=True))
    for a, b in zip(result.instances, allowed.instances, strict=True):
        assert set(a.free) <= set(b.free)


def test_the_picks_json_and_its_units(demo, tmp_path, capsys):
    _, scene, result, folder = demo
    out = tmp_path / "picks.json"
    rc = main(["pick", "--scene", str(folder / "scan.npy"), "--poses", str(folder / "POSES.json"),
               "--bin", BOX, "--out", str(out)])  # fmt: skip
    assert rc == 0
    table = capsys.readouterr().out
    assert "bracket" in table and "no free grasp" in table and f"wrote {out}" in table
    doc = json.loads(out.read_text())
    assert set(doc) == {"units", "order", "instances"} and doc["units"] == "mm"
    assert doc["order"] == [scene.instances[i].id for i in result.order]
    for entry, inst, picks in zip(doc["instances"], scene.instances, result.instances, strict=True):
        assert set(entry) == {"id", "free", "rejected"} and entry["id"] == inst.id
        assert entry["rejected"] == picks.rejected()
        assert len(entry["free"]) == len(picks.free)
        for f in entry["free"][:5]:
            assert set(f) == {
                "grasp_rank",
                "gripper",
                "world_from_tcp",
                "pre_grasp",
                "tilt_deg",
                "score",
            }
            grasp, pre = np.array(f["world_from_tcp"]), np.array(f["pre_grasp"])
            assert grasp.shape == pre.shape == (4, 4)
            assert np.allclose(pre[:3, 3], grasp[:3, 3] - 50.0 * grasp[:3, 2], atol=1e-6)
    # The same scene in metres (poses and scan) gives the same picks in metres.
    poses = json.loads((folder / "POSES.json").read_text())
    poses["units"] = "m"
    for i in poses["instances"]:
        m = np.array(i["world_from_object"])
        m[:3, 3] /= 1000.0
        i["world_from_object"] = m.tolist()
        i["grasps"] = str(folder / i["grasps"])
    (tmp_path / "POSES.json").write_text(json.dumps(poses))
    np.save(tmp_path / "scan.npy", np.load(folder / "scan.npy").astype(np.float64) / 1000.0)
    rc = main(["-q", "pick", "--scene", str(tmp_path / "scan.npy"), "--poses", str(tmp_path / "POSES.json"),
               "--bin", "0,0,0,0.45,0.33,0.15", "--out", str(tmp_path / "m.json")])  # fmt: skip
    assert rc == 0
    metres = json.loads((tmp_path / "m.json").read_text())
    assert metres["units"] == "m" and metres["order"] == doc["order"]
    for a, b in zip(doc["instances"], metres["instances"], strict=True):
        assert [f["grasp_rank"] for f in a["free"]] == [f["grasp_rank"] for f in b["free"]]
        if a["free"]:
            mm, m = (
                np.array(a["free"][0]["world_from_tcp"]),
                np.array(b["free"][0]["world_from_tcp"]),
            )
            assert np.allclose(mm[:3, 3] / 1000.0, m[:3, 3], atol=1e-7)


def _poses(folder: Path, tmp_path: Path, edit) -> Path:
    doc = json.loads((folder / "POSES.json").read_text())
    for i in doc["instances"]:
        i["grasps"] = str(folder / i["grasps"])
    edit(doc)
    path = tmp_path / "POSES.json"
    path.write_text(json.dumps(doc))
    return path


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d.pop("units"), "`units` is missing"),
        (lambda d: d.update(units="cm"), "unknown units 'cm'"),
        (lambda d: d["instances"][1].pop("id"), "instances[1]: `id` is missing"),
        (lambda d: d["instances"][2].update(id=d["instances"][0]["id"]), "used twice"),
        (lambda d: d["instances"][1].update(pose=1), "unknown key 'pose'"),
        (
            lambda d: d["instances"][3]["world_from_object"][0].__setitem__(0, 2.0),
            "not a rigid transform",
        ),
        (lambda d: d["instances"][3].update(world_from_object=[[1, 0], [0, 1]]), "4 x 4"),
        (lambda d: d["instances"][0].update(grasps="missing.json"), "does not exist"),
    ],
)
def test_bad_poses_are_one_line_errors(demo, tmp_path, capsys, edit, message):
    folder = demo[3]
    poses = _poses(folder, tmp_path, edit)
    rc = main(["pick", "--scene", str(folder / "scan.npy"), "--poses", str(poses)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1
    assert message in err and str(poses) in err


def test_inconsistent_grasps_files_are_one_line_errors(demo, tmp_path, capsys):
    folder = demo[3]
    # beside the scene, at the same depth: the grasps files name their parts relatively
    copy = folder.with_name(f"{folder.name}-{tmp_path.name}")
    shutil.copytree(folder, copy)
    doc = json.loads((copy / "hex_plate.json").read_text())
    doc["part"]["bbox_max"][0] += 1.0  # the part file "changed"
    (copy / "hex_plate.json").write_text(json.dumps(doc))
    rc = main(["pick", "--scene", str(copy / "scan.npy"), "--poses", str(copy / "POSES.json")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "no longer matches its grasps" in err and "hex_plate.json" in err
    (copy / "hex_plate.json").write_text("{not json")
    rc = main(["pick", "--scene", str(copy / "scan.npy"), "--poses", str(copy / "POSES.json")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "invalid JSON" in err
    rc = main(["pick", "--scene", str(folder / "scan.npy"), "--poses", str(folder / "POSES.json"),
               "--bin", "1,2,3"])  # fmt: skip
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "--bin" in err
    rc = main(["pick", "--scene", str(folder / "scan.npy"), "--poses", str(folder / "POSES.json"),
               "--gripper", "nope"])  # fmt: skip
    assert rc == 2 and "no gripper named 'nope'" in capsys.readouterr().err


def test_the_recording(demo, tmp_path):
    from o3dgrasp.recording import read_recording
    from o3dgrasp.recording.pick import VERDICT_COLOURS

    _, scene, result, folder = demo
    rrd = tmp_path / "picks.rrd"
    rc = main(["-q", "pick", "--scene", str(folder / "scan.npy"), "--poses", str(folder / "POSES.json"),
               "--bin", BOX, "--rrd", str(rrd)])  # fmt: skip
    assert rc == 0
    entities = read_recording(rrd)
    # Exactly the entities docs/picking.md lists (blueprint paths aside).
    table = (ROOT / "docs/picking.md").read_text()
    rows = re.findall(r"^\| `(/[^`]*)` \|", table, re.MULTILINE)
    documented = {r.replace("{id}", i.id) for r in rows for i in scene.instances}
    documented -= {f"/world/instances/{p.id}/free" for p in result.instances if not len(p.free)}
    assert set(entities) - {"/__properties"} == documented
    for inst, picks in zip(scene.instances, result.instances, strict=True):
        base = f"/world/instances/{inst.id}"
        assert {f"{base}/part", f"{base}/grasps", f"{base}/label"} <= set(entities)
        colours = np.asarray(entities[f"{base}/grasps"].values["Points3D:colors"]).reshape(-1)
        want = [VERDICT_COLOURS[k] for k in VERDICT_COLOURS]
        rgba = [(c >> 24 & 255, c >> 16 & 255, c >> 8 & 255) for c in colours.tolist()]
        assert rgba == [want[v] for v in picks.verdict.tolist()]


def test_the_sample_bin_runs(tmp_path, capsys):
    sample = ROOT / "samples" / "bin"
    out = tmp_path / "picks.json"
    rc = main(["pick", "--scene", str(sample / "scan.npy"), "--poses", str(sample / "POSES.json"),
               "--bin", BOX, "--out", str(out)])  # fmt: skip
    assert rc == 0
    doc = json.loads(out.read_text())
    assert doc["order"][0] == "bracket" and "hex_covered" not in doc["order"]
    assert sum(p.stat().st_size for p in sample.iterdir()) < 2_000_000


def test_pose_errors_and_a_perspective_sensor(demo):
    _, scene, result, _ = demo
    rng = np.random.default_rng(3)
    moved = replace(
        scene,
        instances=tuple(
            replace(
                i,
                world_from_object=bins.perturbed(
                    i.world_from_object, error_mm=0.3, error_deg=0.2, rng=rng
                ),
            )
            for i in scene.instances
        ),
    )
    noisy = check_picks(moved)
    assert len(_by_id(noisy, "hex_covered").free) == 0
    for a, b in zip(result.instances, noisy.instances, strict=True):
        if len(a.free) > 20:
            assert len(b.free) >= 0.7 * len(a.free)
    seen = check_picks(scene, PickSettings(sensor_mm=(225.0, 165.0, 3000.0)))
    for a, b in zip(result.instances, seen.instances, strict=True):
        assert (a.verdict == b.verdict).mean() > 0.95
    assert len(_by_id(seen, "hex_covered").free) == 0


def test_range_image_sees_the_first_surface():
    """Two plates: the upper one (z = 2) covers x < 0 of the lower one (z = 0)."""
    rng = np.random.default_rng(0)
    lower = np.column_stack([rng.uniform(0, 100, 8000), rng.uniform(0, 100, 8000), np.zeros(8000)])
    lower = lower[lower[:, 0] > 50]
    upper = np.column_stack(
        [rng.uniform(0, 50, 4000), rng.uniform(0, 100, 4000), np.full(4000, 2.0)]
    )
    points = np.concatenate([lower, upper])
    view = SensorView.make(points, up=(0, 0, 1))
    image = RangeImage.build(points, view)
    assert 1.0 < image.pixel_mm < 2.5
    probe = np.array([[25.0, 50, 0], [75, 50, 0], [25, 50, 2], [75, 50, 2], [25, 50, -5]])
    seen = image.seen(probe, tolerance_mm=1.0, cos_to_ray=np.ones(5))
    assert seen.tolist() == [False, True, True, False, False]
    assert image.behind(probe, 1.0).tolist() == [True, False, False, False, True]
    vertices, triangles = image.surface()
    assert len(triangles) > 1.5 * len(vertices) and triangles.dtype == np.uint32


def test_the_swept_volume():
    disc = disc_points(25.0)
    r = np.hypot(disc[:, 0], disc[:, 1])
    assert abs(r.max() - 25.0) < 1e-9 and (r == 0).any()
    rim = disc[np.isclose(r, 25.0)]
    gaps = np.diff(np.sort(np.arctan2(rim[:, 1], rim[:, 0]))) * 25.0
    assert gaps.max() <= 2.5 + 1e-9
    from o3dgrasp.gripper import load_gripper

    cups = load_gripper(ROOT / "samples/grippers/cups_4.toml")
    s = pad_samples(cups)
    assert set(s.pad.tolist()) == {0, 1, 2, 3} and 15 <= np.bincount(s.pad).min() <= 40
    for pad, centre in zip(cups.pads, range(4), strict=True):
        xy = s.xy[s.pad == centre]
        assert np.hypot(xy[:, 0] - pad.x_mm, xy[:, 1] - pad.y_mm).max() < pad.diameter_mm / 2
    rays = sweep_rays(cups, approach_mm=50.0, clearance_mm=2.5)
    assert np.allclose(rays.start_mm, 50.0) and np.allclose(rays.length_mm, 47.5)
    assert np.hypot(rays.xy[:, 0], rays.xy[:, 1]).max() == pytest.approx(cups.radius_mm)

    from o3dgrasp.gripper_body import BodyElement

    holder = BodyElement("cylinder", 10.0, 40.0, diameter_mm=62.0)  # a holder above the cups
    rays = sweep_rays(replace(cups, body=(holder,)), approach_mm=50.0, clearance_mm=2.5)
    swept = rays.start_mm == 90.0  # z_max + approach
    assert swept.any() and np.allclose(rays.length_mm[swept], 80.0)  # down to z_min
    assert np.hypot(rays.xy[swept, 0], rays.xy[swept, 1]).max() == pytest.approx(31.0)
    assert np.hypot(rays.xy[~swept, 0], rays.xy[~swept, 1]).max() == pytest.approx(cups.radius_mm)


def test_settings_are_checked():
    with pytest.raises(InvalidInputError, match="max_tilt_deg"):
        PickSettings(max_tilt_deg=-1)
    with pytest.raises(InvalidInputError, match="up"):
        PickSettings(up=(0, 0, 0))
    with pytest.raises(InvalidInputError, match="surface_tolerance_mm"):
        PickSettings(surface_tolerance_mm=0)


def test_dropped_parts_do_not_interpenetrate(demo):
    o3d = import_open3d()
    layouts = [demo[0], bins.random_layout(6, seed=4)]
    for parts in layouts:
        for a in parts:
            scene = o3d.t.geometry.RaycastingScene()
            scene.add_triangles(a.world_vertices.astype(np.float32), a.triangles.astype(np.uint32))
            for b in parts:
                if b is a:
                    continue
                points = bins._surface_points(b.world_vertices, b.triangles, 0.2)
                inside = scene.compute_occupancy(o3d.core.Tensor(points.astype(np.float32)))
                assert not inside.numpy().any(), (a.id, b.id)
        shell = bins.bin_shell()
        for p in parts:  # inside the bin's inner box, on or above the floor
            v = p.world_vertices
            assert v.min() > -1e-6 and (v.max(axis=0) <= np.array(bins.DEMO_BIN) + 1e-6).all()
        assert len(shell[1]) == 60


def test_the_scene_tool(tmp_path, capsys):
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "make_bin_scene", ROOT / "tools/make_bin_scene.py"
    )
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    folder = tmp_path / "bin"
    argv = [str(folder), "--random", "3", "--seed", "2", "--density", "0.1", "--grid", "30"]
    assert tool.main([*argv, "--pose-error-mm", "0.5"]) == 0
    assert "check it: o3dgrasp pick" in capsys.readouterr().out
    poses = json.loads((folder / "POSES.json").read_text())
    assert len(poses["instances"]) == 3 and poses["units"] == "mm"
    rc = main(["-q", "pick", "--scene", str(folder / "scan.npy"), "--poses", str(folder / "POSES.json"),
               "--bin", BOX, "--out", str(tmp_path / "picks.json")])  # fmt: skip
    assert rc == 0 and (tmp_path / "picks.json").exists()
