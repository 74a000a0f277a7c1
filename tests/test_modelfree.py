"""``pick --model-free``: regions of the scan, their mass, grasps, the judge, the CLI."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from o3dgrasp.picking.inputs import box_bin
from o3dgrasp.picking.modelfree import ModelFreeSettings, model_free_picks
from o3dgrasp.results.picking import PickSettings
from o3dgrasp.testing import modelfree_score as judge
from o3dgrasp.testing import parts, sheet_bins
from o3dgrasp.testing.bins import PlacedPart

from .conftest import run_cli

BIN = ((0.0, 0.0, 0.0), (450.0, 330.0, 150.0))
SENSOR = (225.0, 165.0, 1000.0)
PAD = judge.GRIPPERS["pad_20"]


@pytest.fixture(scope="module")
def pad(tmp_path_factory):
    from o3dgrasp.gripper import load_gripper

    path = tmp_path_factory.mktemp("grippers") / "pad_20.toml"
    path.write_text(PAD, encoding="utf-8")
    return load_gripper(path)


def _plate(ident: str, size=(120.0, 80.0), *, at=(225.0, 165.0, 0.0), yaw_deg: float = 0.0):
    v, t = parts.narrow_strip(size_xy=size, thickness_mm=2.0)
    v = v - (size[0] / 2.0, size[1] / 2.0, 0.0)
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    m = np.eye(4)
    m[:2, :2] = [[c, -s], [s, c]]
    m[:3, 3] = (at[0], at[1], at[2] - float(v[:, 2].min()))
    return PlacedPart(ident, "plate", v, t, m)


def _run(placed, grippers, *, thickness_mm=2.0, spacing_mm=1.0):
    scan = sheet_bins.pinhole_scan(placed, sensor_mm=SENSOR, spacing_mm=spacing_mm, seed=0)
    settings = ModelFreeSettings(PickSettings(sensor_mm=SENSOR), thickness_mm=thickness_mm)
    return scan, model_free_picks(scan, grippers, bin_geometry=box_bin(*BIN), settings=settings)


def _offered(result, gripper_name: str) -> np.ndarray:
    out = []
    for i in result.pick.order:
        inst, picks = result.pick.scene.instances[i], result.pick.instances[i]
        mine = [inst.grippers[j].name == gripper_name for j in inst.gripper_index[picks.free]]
        out.append(picks.world_from_tcp[picks.free[mine]])
    return np.concatenate(out) if out else np.zeros((0, 4, 4))


def test_lone_plate_is_one_bounded_region_with_its_mass_and_a_holding_first_grasp(pad):
    placed = [_plate("a", yaw_deg=20.0)]
    _, result = _run(placed, [pad])
    assert len(result.regions) == 1
    region = result.regions[0]
    assert region.bounded
    assert region.area_mm2 == pytest.approx(120.0 * 80.0, rel=0.04)
    # the area centroid is the plate's centre, the mass a 2 mm steel sheet of that area
    assert np.linalg.norm(region.centroid_mm[:2] - (225.0, 165.0)) < 1.5
    assert result.mass_kg[0] == pytest.approx(region.area_mm2 * 2.0 * 7.85e-6, rel=1e-9)
    offered = _offered(result, "pad_20")
    assert len(offered)
    truth = judge.true_scene(placed, *BIN, density_g_cm3=7.85)
    assert judge.judge(offered[:1], pad, truth).all()
    assert np.linalg.norm(offered[0, :2, 3] - (225.0, 165.0)) < 15.0


def test_a_plate_partly_under_another_is_unbounded_and_offers_nothing(pad):
    below = _plate("below", at=(180.0, 165.0, 0.0))
    above = _plate("above", at=(260.0, 165.0, 2.3))
    _, result = _run([below, above], [pad])
    by_height = sorted(result.regions, key=lambda r: r.centroid_mm[2])
    assert not by_height[0].bounded  # its edge runs under the upper plate
    assert by_height[-1].bounded
    ids = [result.pick.scene.instances[i].id for i in result.pick.order]
    assert by_height[0].id not in ids


def test_a_bracket_seen_whole_is_one_part_with_both_faces(pad):
    """An L-bracket lying as a tent (both flanges facing the sensor, the bend on top): its
    two regions meet at the crease and are one bounded part, weighed with both faces'
    area (times the bent-part factor) at their joint centroid, the true one within 3 mm."""
    from scipy.spatial.transform import Rotation

    from o3dgrasp.picking.modelfree import BENT_MASS_FACTOR

    v, t = parts.l_bracket(base_mm=80.0, flange_mm=80.0, length_mm=150.0)
    m = np.eye(4)
    m[:3, :3] = Rotation.from_euler("y", 135, degrees=True).as_matrix()
    w = v @ m[:3, :3].T
    m[:3, 3] = (225.0, 165.0, 0.0) - np.array([w[:, 0].mean(), w[:, 1].mean(), w[:, 2].min()])
    placed = [PlacedPart("a", "l", v, t, m)]
    _, result = _run(placed, [pad], thickness_mm=3.0)
    assert len(result.regions) == 2
    a, b = result.regions
    assert a.part == b.part and a.bounded and b.bounded
    assert a.part_area_mm2 == pytest.approx(2 * 80.0 * 150.0, rel=0.05)
    assert result.mass_kg[0] == pytest.approx(BENT_MASS_FACTOR * a.part_area_mm2 * 3.0 * 7.85e-6)
    truth = judge.true_scene(placed, *BIN, density_g_cm3=7.85)
    assert np.linalg.norm(a.part_cog_mm - truth.cog_mm[0]) < 3.0


def test_a_plate_held_up_by_nothing_seen_is_unbounded(pad):
    """A plate 30 mm above the floor with nothing under its edges (as a bracket's upper
    flange on a web seen edge-on): what holds it is out of sight, so its mass is unknown."""
    _, result = _run([_plate("a", at=(225.0, 165.0, 30.0))], [pad])
    top = result.regions[0]  # the largest; the edges seen in perspective are regions too
    assert top.area_mm2 == pytest.approx(120.0 * 80.0, rel=0.05) and not top.bounded
    assert result.pick.order == ()


def test_no_pad_on_a_plate_too_heavy_for_it(pad):
    # 40 mm of steel: about 30 kg on a 120 x 80 mm plate; a 20 mm pad pulls 19 N
    _, result = _run([_plate("a")], [pad], thickness_mm=40.0)
    assert result.regions[0].bounded
    assert not len(_offered(result, "pad_20"))
    assert result.pick.instances[0].rejected()["holds"] > 0


def test_an_empty_bin_offers_nothing(pad):
    _, result = _run([], [pad], spacing_mm=2.0)
    assert result.pick.order == ()


def test_judge_known_answers(pad):
    """The judge itself: at the plate's centre a grasp holds; over the plate's edge, off the
    part, tilted out of compliance or with a non-rigid matrix it does not."""
    truth = judge.true_scene([_plate("a")], *BIN, density_g_cm3=7.85)
    down = np.diag([1.0, -1.0, -1.0, 1.0])

    def at(x, y, z=2.0):
        m = down.copy()
        m[:3, 3] = (x, y, z)
        return m

    tilted = at(225.0, 165.0)
    c, s = math.cos(math.radians(10)), math.sin(math.radians(10))
    tilted[:3, :3] = tilted[:3, :3] @ np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    skew = at(225.0, 165.0)
    skew[0, 1] = 0.01
    grasps = np.stack([at(225.0, 165.0), at(225.0 + 55.0, 165.0), at(20.0, 20.0), tilted, skew])
    assert judge.judge(grasps, pad, truth).tolist() == [True, False, False, False, False]


def test_judge_weighs_a_magnet_by_its_holding_pressure(tmp_path):
    """A 40 x 20 mm magnet at 12 N/cm² pulls 96 N: it holds a 3 kg block (twice its weight
    is 59 N) at its centre, and a 6 kg one (118 N) not."""
    from o3dgrasp.gripper import load_gripper

    (tmp_path / "m.toml").write_text(
        'name = "m"\nkind = "magnetic"\ncompliance = 0.5\nholding_n_per_cm2 = 12.0\n'
        '[[pads]]\nshape = "rect"\nwidth = 40.0\nheight = 20.0\nx = 0.0\ny = 0.0\n', encoding="utf-8")
    magnet = load_gripper(tmp_path / "m.toml")
    grasp = np.diag([1.0, -1.0, -1.0, 1.0])
    for thickness, holds in ((40.0, True), (80.0, False)):
        v, t = parts.narrow_strip(size_xy=(120.0, 80.0), thickness_mm=thickness)
        block = PlacedPart("b", "block", v - (60.0, 40.0, 0.0), t, np.eye(4) + np.pad(
            np.array([[225.0], [165.0], [0.0]]), ((0, 1), (3, 0))))  # fmt: skip
        truth = judge.true_scene([block], *BIN, density_g_cm3=7.85)
        grasp[:3, 3] = (225.0, 165.0, thickness)
        assert judge.judge(grasp[None], magnet, truth).tolist() == [holds]


def test_precision_at_reads_offers_in_order():
    holds = np.array([True, False, True])
    tcp = np.array([[0.0, 0, 0], [5.0, 0, 0], [30.0, 0, 0]])
    p1, _p10, good, den = judge.precision_at(holds, tcp, available=10)
    assert (p1, good, den) == (1.0, 2, 10)  # the second is within 20 mm of the first
    assert judge.precision_at(np.zeros(0, bool), np.zeros((0, 3)), available=0)[:2] == (1.0, 1.0)
    assert judge.precision_at(np.zeros(0, bool), np.zeros((0, 3)), available=3)[0] == 0.0


@pytest.fixture(scope="module")
def scan_file(tmp_path_factory):
    folder = tmp_path_factory.mktemp("modelfree")
    scan = sheet_bins.pinhole_scan([_plate("a")], sensor_mm=SENSOR, spacing_mm=1.5, seed=0)
    np.save(folder / "scan.npy", scan)
    (folder / "pad_20.toml").write_text(PAD, encoding="utf-8")
    return folder


def test_cli_writes_the_picks_document_with_the_region_keys(scan_file):
    out = scan_file / "picks.json"
    r = run_cli("pick", "--scene", str(scan_file / "scan.npy"), "--model-free", "-g",
                str(scan_file / "pad_20.toml"), "--bin", "0,0,0,450,330,150", "--sensor",
                "225,165,1000", "--thickness", "2", "--out", str(out))  # fmt: skip
    assert r.returncode == 0, r.stderr
    doc = json.loads(out.read_text())
    assert doc["order"] == ["region_1"]
    inst = doc["instances"][0]
    assert inst["bounded"] is True and inst["mass_kg"] > 0 and inst["area_mm2"] > 9000
    assert inst["free"] and {"holding_force_n", "safety_factor", "peel_safety"} <= set(inst["free"][0])
    from o3dgrasp.document import read_picks

    assert read_picks(out).order == ("region_1",)
    again = scan_file / "again.json"
    r = run_cli("pick", "--scene", str(scan_file / "scan.npy"), "--model-free", "-g",
                str(scan_file / "pad_20.toml"), "--bin", "0,0,0,450,330,150", "--sensor",
                "225,165,1000", "--thickness", "2", "--out", str(again), "--quiet")  # fmt: skip
    assert r.returncode == 0 and again.read_bytes() == out.read_bytes()  # deterministic


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        ((), "needs at least one gripper file"),
        (("-g", "PAD", "-g", "PAD"), "two grippers share a name"),
        (("-g", "PAD", "--thickness", "0"), "`--thickness` must be a positive number"),
        (("-g", "PAD", "--density", "nan"), "`--density` must be a positive number"),
    ],
)
def test_cli_errors(scan_file, extra, message):
    pad_path = str(scan_file / "pad_20.toml")
    args = [a.replace("PAD", pad_path) for a in extra]
    r = run_cli("pick", "--scene", str(scan_file / "scan.npy"), "--model-free", "--bin",
                "0,0,0,450,330,150", *args, "--out", str(scan_file / "never.json"))  # fmt: skip
    assert r.returncode == 2
    assert message in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (scan_file / "never.json").exists()


def test_cli_needs_a_bin_and_no_poses(scan_file):
    pad_path = str(scan_file / "pad_20.toml")
    r = run_cli("pick", "--scene", str(scan_file / "scan.npy"), "--model-free", "-g", pad_path)
    assert r.returncode == 2 and "needs --bin" in r.stderr
    r = run_cli("pick", "--scene", str(scan_file / "scan.npy"), "--model-free", "--poses",
                "x.json", "-g", pad_path, "--bin", "0,0,0,450,330,150")  # fmt: skip
    assert r.returncode == 2 and "not allowed with" in r.stderr
    r = run_cli("pick", "--scene", str(scan_file / "scan.npy"), "--poses", "x.json",
                "--thickness", "2")  # fmt: skip
    assert r.returncode == 2 and "`--thickness` is an option of --model-free" in r.stderr


def test_on_plane_matches_a_per_grasp_least_squares_fit():
    """The vectorised footprint plane fit against numpy's lstsq, grasp by grasp, on a
    random noisy tilted surface: the same approach and TCP."""
    from o3dgrasp.picking.modelfree import on_plane

    rng = np.random.default_rng(7)
    xy = rng.uniform(-60.0, 60.0, (4000, 2))
    z = 0.08 * xy[:, 0] - 0.05 * xy[:, 1] + 0.002 * xy[:, 0] * xy[:, 1] + rng.normal(0, 0.1, 4000)
    v = np.column_stack([xy, z])
    poses = np.tile(np.diag([1.0, -1.0, -1.0, 1.0]), (25, 1, 1))
    poses[:, :2, 3] = rng.uniform(-40.0, 40.0, (25, 2))
    which = rng.integers(0, 2, 25)
    reach = [10.0, 22.0]
    out = on_plane(poses, which, v, reach)
    for k in range(25):
        near = np.linalg.norm(v[:, :2] - poses[k, :2, 3], axis=1) <= reach[which[k]]
        a = np.column_stack([np.ones(near.sum()), v[near, 0], v[near, 1]])
        c, *_ = np.linalg.lstsq(a, v[near, 2], rcond=None)
        n = np.array([-c[1], -c[2], 1.0]) / np.linalg.norm([-c[1], -c[2], 1.0])
        assert np.allclose(out[k, :3, 2], -n, atol=1e-9)
        assert out[k, 2, 3] == pytest.approx(c[0] + c[1] * poses[k, 0, 3] + c[2] * poses[k, 1, 3], abs=1e-9)
        r = out[k, :3, :3]
        assert np.allclose(r.T @ r, np.eye(3), atol=1e-12) and np.linalg.det(r) > 0
