"""``o3dgrasp locate``: poses from the scan and the CAD, against known poses.

Scenes are built here with :mod:`o3dgrasp.testing.bins` (parts dropped into a box and
scanned from above), so each true pose is known; a pose's error is the largest distance
from the located part's surface to the true one's (a symmetric equivalent has error 0).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from o3dgrasp.cli import main
from o3dgrasp.locating import locate_parts
from o3dgrasp.part import load_part, make_part
from o3dgrasp.picking.inputs import box_bin
from o3dgrasp.results.locating import LocatePart, LocateSettings
from o3dgrasp.testing import bins, meshes

from .conftest import write_mesh

ROOT = Path(__file__).resolve().parents[1]
PARTS = ROOT / "samples" / "parts"
SAMPLE_BIN = ROOT / "samples" / "bin"
BOX = "0,0,0,450,330,150"


def _surface_error(part, located: np.ndarray, truth: np.ndarray) -> float:
    """Largest distance from the located part's surface to the true part's (mm)."""
    from o3dgrasp.locating.model import build_model

    model = build_model("p", part)
    s = model.samples_mm[::5]
    moved = s @ located[:3, :3].T + located[:3, 3]
    inv = np.linalg.inv(truth)
    return float(model.distance_mm(moved @ inv[:3, :3].T + inv[:3, 3]).max())


def _scene(placed, *, seed=0, density=0.6):
    return bins.scan_bin(placed, points_per_mm2=density, noise_mm=0.1, seed=seed)


@pytest.fixture(scope="module")
def lone_plate():
    """plate_holes.stl (no symmetry: its holes are off-centre) dropped at a known yaw."""
    v, t = bins.sample_part("plate_holes")
    rotation = Rotation.from_euler("z", 23.0, degrees=True).as_matrix()
    pose = bins.drop(v, t, [bins.bin_shell()], rotation=rotation, xy_mm=(200.0, 160.0))
    placed = [bins.PlacedPart("plate_1", "plate_holes", v, t, pose)]
    return placed, _scene(placed)


def _locate(scan, names, **kw):
    parts = [LocatePart(n, load_part(PARTS / f"{n}.stl"), str(PARTS / f"{n}.stl")) for n in names]
    return locate_parts(scan, parts, bin_geometry=box_bin((0, 0, 0), (450, 330, 150)), **kw)


def test_a_lone_part_comes_back_at_its_pose(lone_plate):
    placed, scan = lone_plate
    result = _locate(scan, ["plate_holes"])
    assert len(result.instances) == 1
    inst = result.instances[0]
    assert inst.id == "plate_holes_1"
    part = load_part(PARTS / "plate_holes.stl")
    assert _surface_error(part, inst.world_from_object, placed[0].world_from_object) <= 0.2
    assert inst.fitness > 0.95 and inst.visible_fraction > 0.95 and 0 <= inst.rmse_mm < 0.3
    m = inst.world_from_object
    np.testing.assert_allclose(m[:3, :3] @ m[:3, :3].T, np.eye(3), atol=1e-9)
    assert np.linalg.det(m[:3, :3]) > 0 and m[3].tolist() == [0, 0, 0, 1]


def test_a_moved_part_file_gives_poses_in_its_own_frame(lone_plate, tmp_path):
    placed, scan = lone_plate
    part = load_part(PARTS / "plate_holes.stl")
    moved = meshes.random_rigid_transform(np.random.default_rng(4), max_translation_mm=300.0)
    path = write_mesh(tmp_path / "moved.stl", meshes.transform_vertices(part.vertices_mm, moved),
                      part.triangles)  # fmt: skip
    moved_part = load_part(path)
    result = locate_parts(scan, [LocatePart("moved", moved_part, path)],
                          bin_geometry=box_bin((0, 0, 0), (450, 330, 150)))  # fmt: skip
    assert len(result.instances) == 1
    # The moved file's frame: its surface is the original's moved, so its true pose is
    # the original's pose times the inverse motion.
    truth = placed[0].world_from_object @ np.linalg.inv(moved)
    assert _surface_error(moved_part, result.instances[0].world_from_object, truth) <= 0.2


def test_an_empty_bin_gives_no_instances_and_absent_parts_are_not_found(lone_plate):
    empty = _scene([])
    assert _locate(empty, ["plate_holes", "hex_plate"]).instances == ()
    _, scan = lone_plate
    assert _locate(scan, ["hex_plate", "narrow_strip"]).instances == ()


DEMO_NAMES = ["hex_plate", "ribbed_plate", "rect_plate_slots", "narrow_strip", "l_bracket"]


@pytest.fixture(scope="module")
def demo_result():
    """The sample bin located with its five parts."""
    return _locate(np.load(SAMPLE_BIN / "scan.npy").astype(np.float64), DEMO_NAMES)


def test_the_demo_bin_finds_what_shows_and_nothing_else(demo_result):
    truth = json.loads((SAMPLE_BIN / "POSES.json").read_text())["instances"]
    names, result = DEMO_NAMES, demo_result
    found = {}
    for inst in result.instances:
        name = names[inst.part_index]
        part = load_part(PARTS / f"{name}.stl")
        errors = {
            t["id"]: _surface_error(part, inst.world_from_object, np.array(t["world_from_object"]))
            for t in truth
            if t["grasps"] == f"{name}.json"
        }
        best = min(errors, key=errors.get)
        assert errors[best] <= 1.0, (inst.id, errors)
        assert best not in found, best  # one report per instance
        found[best] = errors[best]
    # The hexagon under the upside-down ribbed plate shows nothing; every other one is found.
    assert set(found) == {t["id"] for t in truth} - {"hex_covered"}
    assert float(np.median(list(found.values()))) <= 0.5


#: A pad that seals only when wholly covered: what the holding judge asks of a pad.
SEALED_PAD = """name = "sealed_pad"
kind = "vacuum"
compliance = 2.0
seal = "foam"
max_open_fraction = 0.0
[[pads]]
shape = "circle"
diameter = 20.0
"""


@pytest.fixture(scope="module")
def small_bin(tmp_path_factory):
    """Two U-channels (one on a tilted Z-bracket) and an upside-down ribbed plate, seen by a
    pinhole sensor 1 m above the floor; each part's grasps JSON (2 mm pixels, the sealed
    pad); the located instances and ``pick``'s verdicts on them."""
    from o3dgrasp.locating.inputs import load_parts
    from o3dgrasp.picking import check_picks
    from o3dgrasp.picking.inputs import located_scene
    from o3dgrasp.results.picking import PickSettings
    from o3dgrasp.testing import sheet_bins

    folder = tmp_path_factory.mktemp("small_bin")
    placed = sheet_bins.sheet_layout(4, seed=5)
    scan = sheet_bins.pinhole_scan(placed, seed=5, spacing_mm=1.5)
    visible = sheet_bins.visible_fractions(placed)
    names = sorted({p.name for p in placed})
    meshes = {f"{n}.stl": sheet_bins.part_mesh(n) for n in names}
    gripper = folder / "sealed_pad.toml"
    gripper.write_text(SEALED_PAD)
    jsons = []
    for name, (v, t) in meshes.items():
        write_mesh(folder / name, np.array(v), np.array(t))
        jsons.append(str(folder / f"{Path(name).stem}.json"))
        assert main(["-q", "grasp", str(folder / name), "-g", str(gripper), "--pixel-size", "2",
                     "--out", jsons[-1]]) == 0  # fmt: skip
    parts, _, grasps = load_parts(jsons, "mm")
    sensor = (225.0, 165.0, 1000.0)
    box = box_bin((0, 0, 0), (450, 330, 150))
    result = locate_parts(scan, list(parts), settings=LocateSettings(sensor_mm=sensor),
                          bin_geometry=box)  # fmt: skip
    scene = located_scene(scan, result, grasps, scan_path="scan", bin=box, poses_path="<located>")
    picks = check_picks(scene, PickSettings(sensor_mm=sensor))
    reported = [(Path(parts[i.part_index].path).name, i.world_from_object) for i in result.instances]
    truth = [(f"{p.name}.stl", p.world_from_object, v) for p, v in zip(placed, visible, strict=True)]
    return result, picks, reported, truth, meshes, parts


def test_recall_and_precision_on_a_small_bin_of_sheet_metal_parts(small_bin):
    from o3dgrasp.testing.locating_score import match_instances

    _, _, reported, truth, meshes, _ = small_bin
    score = match_instances(reported, truth, meshes)
    assert score.counted == 3  # the Z-bracket under a channel shows 36 %
    assert score.recall == 1.0 and score.precision == 1.0, score.table()
    assert score.median_error_mm <= 0.8


def test_pick_grasps_free_grasps_hold_the_parts_where_they_really_lie(small_bin):
    from o3dgrasp.locating.model import build_model
    from o3dgrasp.testing.locating_score import match_instances
    from o3dgrasp.testing.picking_score import free_grasps_hold

    _, picks, reported, truth, meshes, parts = small_bin
    flat = {Path(p.path).name: not build_model(p.name, p.part).bent for p in parts}
    assert sorted(flat.values()) == [False, False, True]  # the channel, the bracket; the plate
    h = free_grasps_hold(picks, match_instances(reported, truth, meshes), truth, meshes, flat=flat)
    assert h.free >= 20
    assert h.holds >= 0.99 * h.free, h


def test_a_symmetric_part_reports_its_class(demo_result):
    strip = [i for i in demo_result.instances if DEMO_NAMES[i.part_index] == "narrow_strip"]
    assert len(strip) == 1
    inst = strip[0]
    part = load_part(PARTS / "narrow_strip.stl")
    truth = json.loads((SAMPLE_BIN / "POSES.json").read_text())["instances"]
    true_pose = np.array(next(t for t in truth if t["id"] == "strip_over")["world_from_object"])
    # A plain strip: identity and three half turns; every member holds the true pose.
    assert len(inst.symmetric_to) == 3
    for member in [inst.world_from_object, *inst.symmetric_to]:
        assert _surface_error(part, member, true_pose) <= 1.0
    # The reported member has the object's +z nearest up.
    heights = [m[2, 2] for m in [inst.world_from_object, *inst.symmetric_to]]
    assert heights[0] == max(heights)


# ---------------------------------------------------------------- the command


def _parts_args():
    names = ["hex_plate", "ribbed_plate", "rect_plate_slots", "narrow_strip", "l_bracket"]
    return [a for n in names for a in ("--part", str(SAMPLE_BIN / f"{n}.json"))]


def test_the_command_writes_poses_that_pick_reads(tmp_path, capsys):
    out = tmp_path / "found" / "POSES.json"
    out.parent.mkdir()
    rrd = tmp_path / "locate.rrd"
    code = main(["locate", "--scene", str(SAMPLE_BIN / "scan.npy"), *_parts_args(), "--bin", BOX,
                 "--out", str(out), "--rrd", str(rrd)])  # fmt: skip
    assert code == 0
    printed = capsys.readouterr().out
    assert "rect_plate_slots_1" in printed and f"wrote {out}" in printed
    doc = json.loads(out.read_text())
    assert doc["units"] == "mm" and len(doc["instances"]) == 5
    _check_recording(rrd, [i["id"] for i in doc["instances"]], printed.count("unexplained region"))
    for item in doc["instances"]:
        assert (out.parent / item["part"]).resolve() == (PARTS / Path(item["part"]).name).resolve()
        assert (out.parent / item["grasps"]).is_file()
        assert 0 <= item["fitness"] <= 1 and 0 <= item["visible_fraction"] <= 1
        assert item["rmse_mm"] >= 0
    picks = tmp_path / "picks.json"
    assert main(["-q", "pick", "--scene", str(SAMPLE_BIN / "scan.npy"), "--poses", str(out),
                 "--bin", BOX, "--out", str(picks)]) == 0  # fmt: skip
    assert json.loads(picks.read_text())["order"]


def _check_recording(rrd, ids, unexplained):
    """The entities docs/recording.md lists for a locate run, and the scan's colours."""
    from o3dgrasp.recording import read_recording
    from o3dgrasp.recording.locate import instance_colours

    entities = read_recording(rrd)
    want = {"/world", "/world/scan", "/world/bin"}
    want |= {f"/world/instances/{i}" for i in ids} | {f"/world/instances/{i}/label" for i in ids}
    want |= {f"/world/unexplained/{k}" for k in range(unexplained)}
    assert set(entities) - {"/__properties"} == want
    packed = np.asarray(entities["/world/scan"].values["Points3D:colors"]).reshape(-1)
    rgb = np.stack([packed >> 24 & 255, packed >> 16 & 255, packed >> 8 & 255], axis=1)
    colours = instance_colours(len(ids))
    for k in range(len(ids)):  # every instance has points in its own colour
        assert (rgb == colours[k]).all(axis=1).sum() > 100


def _refused(capsys, argv, *words):
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own errors
        code = exc.code
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert err[0].startswith(("o3dgrasp: error: ", "o3dgrasp pick: error: "))
    for w in words:
        assert w in err[0], err[0]


def test_errors_are_one_line_and_write_nothing(tmp_path, capsys, lone_plate):
    _, scan = lone_plate
    out = tmp_path / "POSES.json"
    plate = str(PARTS / "plate_holes.stl")
    empty = tmp_path / "empty.ply"
    empty.write_bytes(b"")
    _refused(capsys, ["locate", "--scene", str(empty), "--part", plate, "--out", str(out)],
             "empty.ply")  # fmt: skip
    metres = tmp_path / "metres.npy"
    np.save(metres, (scan / 1000.0).astype(np.float32))
    _refused(capsys, ["locate", "--scene", str(metres), "--part", plate, "--out", str(out)],
             "metres.npy: the scan spans", "mm, smaller than the part plate_holes.stl",
             "--scan-units")  # fmt: skip
    _refused(capsys, ["locate", "--scene", str(metres), "--part", plate, "--bin", "1,2,3",
                      "--scan-units", "m", "--out", str(out)], "--bin")  # fmt: skip
    _refused(capsys, ["locate", "--scene", str(metres), "--part", str(tmp_path / "no.stl"),
                      "--out", str(out)], "no.stl")  # fmt: skip
    assert not out.exists()


def test_a_part_file_in_metres_gives_poses_in_metres_and_no_grasps(tmp_path, lone_plate):
    placed, scan = lone_plate
    part = load_part(PARTS / "plate_holes.stl")
    path = write_mesh(tmp_path / "plate_m.stl", part.vertices_mm / 1000.0, part.triangles)
    np.save(tmp_path / "scan.npy", scan.astype(np.float32))
    out = tmp_path / "POSES.json"
    assert main(["-q", "locate", "--scene", str(tmp_path / "scan.npy"), "--scan-units", "mm",
                 "--part", path, "--units", "m", "--bin", "0,0,0,0.45,0.33,0.15",
                 "--out", str(out)]) == 0  # fmt: skip
    doc = json.loads(out.read_text())
    assert doc["units"] == "m"
    # A part file, not a grasps JSON: no `grasps`, so this POSES.json cannot feed pick.
    item = doc["instances"][0]
    assert "grasps" not in item and item["part"] == "plate_m.stl"
    m = np.array(item["world_from_object"])
    m[:3, 3] *= 1000.0
    metre_part = make_part(part.vertices_mm, part.triangles)
    assert _surface_error(metre_part, m, placed[0].world_from_object) <= 0.2


def test_pick_grasps_locates_then_picks(tmp_path, capsys):
    grasps = [a.replace("--part", "--grasps") for a in _parts_args()]
    picks, poses = tmp_path / "picks.json", tmp_path / "POSES.json"
    code = main(["pick", "--scene", str(SAMPLE_BIN / "scan.npy"), *grasps, "--bin", BOX,
                 "--out", str(picks), "--poses-out", str(poses)])  # fmt: skip
    assert code == 0
    printed = capsys.readouterr().out
    assert "poses: located in the scan (5 instances, units mm)" in printed
    assert json.loads(picks.read_text())["order"]
    doc = json.loads(poses.read_text())
    assert [i["id"] for i in doc["instances"]] == [
        i["id"] for i in json.loads(picks.read_text())["instances"]
    ]
    # What it wrote feeds pick --poses as it is.
    assert main(["-q", "pick", "--scene", str(SAMPLE_BIN / "scan.npy"), "--poses", str(poses),
                 "--bin", BOX]) == 0  # fmt: skip


def test_pick_takes_poses_or_grasps_and_poses_keep_their_checks(tmp_path, capsys):
    scan = str(SAMPLE_BIN / "scan.npy")
    _refused(capsys, ["pick", "--scene", scan, "--grasps", str(SAMPLE_BIN / "hex_plate.json"),
                      "--poses", str(SAMPLE_BIN / "POSES.json")], "not allowed with")  # fmt: skip
    _refused(capsys, ["pick", "--scene", scan, "--poses", str(SAMPLE_BIN / "POSES.json"),
                      "--poses-out", str(tmp_path / "p.json")], "--poses-out", "--grasps")  # fmt: skip
    item = json.loads((SAMPLE_BIN / "POSES.json").read_text())["instances"][0]
    item = dict(item, grasps=str(SAMPLE_BIN / item["grasps"]), part=str(PARTS / "hex_plate.stl"),
                fitness=0.9, rmse_mm=0.2, visible_fraction=0.5)  # fmt: skip
    path = tmp_path / "POSES.json"
    path.write_text(json.dumps({"units": "mm", "instances": [item]}))
    assert main(["-q", "pick", "--scene", scan, "--poses", str(path)]) == 0  # locate's keys
    for bad, words in (
        ({"colour": "red"}, "colour"),
        ({"fitness": 1.5}, "`fitness` must be finite and >= 0 and <= 1"),
        ({"symmetric_to": [[[1, 0], [0, 1]]]}, "symmetric_to"),
    ):
        path.write_text(json.dumps({"units": "mm", "instances": [dict(item, **bad)]}))
        _refused(capsys, ["pick", "--scene", scan, "--poses", str(path)], "POSES.json", words)


@pytest.mark.parametrize("offset", [0.0, 0.13, 0.25, 0.37])
def test_a_faces_signed_distance_is_exact_near_its_outline(offset):
    """A 100.3 x 60.3 mm plate whose edges fall anywhere on the 0.5 mm grid: within 1 mm
    of an edge (away from the corners, where the field is not smooth) it is the distance
    to the rectangle to 0.08 mm (a boundary snapped to cell edges is up to a quarter mm
    off)."""
    from o3dgrasp.locating.model import bilinear, build_model

    v, t = meshes.box((100.3, 60.3, 2.0), center=(offset, -offset, 1.0))
    face = next(f for f in build_model("plate", make_part(v, t)).faces if f.normal[2] > 0.5)
    sdf, corner, cell = face.sdf()
    rng = np.random.default_rng(0)
    # Points within 2 mm of the outline, in object x, y; then in the face's (u, v).
    x = rng.uniform(-52.0, 52.0, 4000) + offset
    y = rng.uniform(-32.0, 32.0, 4000) - offset
    dx, dy = np.abs(x - offset) - 50.15, np.abs(y + offset) - 30.15
    outside = np.hypot(np.maximum(dx, 0.0), np.maximum(dy, 0.0))
    exact = np.where((dx > 0) | (dy > 0), outside, np.maximum(dx, dy))
    near = (np.abs(exact) < 1.0) & ((dx < -2.5) | (dy < -2.5))
    local = np.stack([x, y, np.full_like(x, 2.0)], axis=1)[near] - face.origin_mm
    uv = np.stack([local @ face.u, local @ face.v], axis=1)
    value, _, _ = bilinear(sdf, (uv[:, ::-1] - corner) / cell - 0.5, cell)
    assert near.sum() > 200
    assert np.abs(value - exact[near]).max() <= 0.08


def test_three_sheets_stacked_are_three_regions():
    """200 x 150, 120 x 90 and 60 x 40 mm sheets, 2 mm thick, stacked off-centre: where
    the normals straddle the 2 mm steps the middle and top sheets join into one smooth
    patch; split off the bottom one, that piece holds two planes and is split again."""
    from o3dgrasp.locating.scene import read_scene
    from o3dgrasp.testing import sheet_bins

    placed = []
    for k, (sx, sy) in enumerate(((200.0, 150.0), (120.0, 90.0), (60.0, 40.0))):
        v, t = meshes.box((sx, sy, 2.0), center=(225.0 + 10 * k, 165.0 + 5 * k, 1.0 + 2.0 * k))
        placed.append(sheet_bins.PlacedPart(f"p{k}", "plate", np.asarray(v), np.asarray(t), np.eye(4)))
    scan = sheet_bins.pinhole_scan(placed, seed=0)
    scene = read_scene(scan, LocateSettings(sensor_mm=(225.0, 165.0, 1000.0)),
                       box_bin((0, 0, 0), (450, 330, 150)))  # fmt: skip
    big = [r for r in scene.regions if r.area_mm2 > 1000.0]
    assert sorted(round(float(r.centre_mm[2])) for r in big) == [2, 4, 6]
    # Each is its sheet's top less what lies on it: 30,000 - 10,800; 10,800 - 2,400; 2,400.
    areas = sorted(r.area_mm2 for r in big)
    assert areas == pytest.approx([2400.0, 8400.0, 19200.0], rel=0.05)
    assert all(r.rms_mm < 0.3 for r in big)
