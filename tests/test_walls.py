"""The bin's walls are solid below the rim: grasps that come nearer them than the
clearance collide; a pose outside the bin frees nothing.  Checked on the sample bin (its
grippers have [[body]] elements) against a brute-force reference: every point of every pad
and body outline, at 9 heights along each column (its ends among them)."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from o3dgrasp.cli import main
from o3dgrasp.picking import PickSettings, check_picks, load_scene
from o3dgrasp.picking.checks import _near_walls, _stack, approach_distance_mm
from o3dgrasp.picking.inputs import box_bin

ROOT = Path(__file__).resolve().parents[1]
BIN = ROOT / "samples/bin"
SCAN, POSES = BIN / "scan.npy", BIN / "POSES.json"


@pytest.fixture(scope="module")
def scene():
    return load_scene(SCAN, POSES, bin="0,0,0,450,330,150")


def _ring(x, y, diameter, step_mm):
    r = diameter / 2
    a = np.linspace(0, 2 * math.pi, max(64, math.ceil(2 * math.pi * r / step_mm)))
    return np.stack([x + r * np.cos(a), y + r * np.sin(a)], axis=1)


def _rectangle(x, y, width, height, angle_deg, step_mm):
    w, h = width / 2, height / 2
    t = np.linspace(-1, 1, max(8, math.ceil(2 * max(w, h) / step_mm)))
    u = np.concatenate(
        [np.stack([t * w, np.full_like(t, s * h)], 1) for s in (-1, 1)]
        + [np.stack([np.full_like(t, s * w), t * h], 1) for s in (-1, 1)]
    )
    c, s_ = math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))
    return u @ np.array([[c, s_], [-s_, c]]) + (x, y)


def _outlines(gripper, *, approach_mm: float, step_mm: float = 0.5):
    """(points (n, 2), lowest and highest away distance) of what the walls must not meet,
    sampled densely: every pad's outline from the grasp to the pre-grasp, every body
    element's from its z_min to its z_max plus the approach (the reference's own sampling)."""
    pads = np.concatenate(
        [
            _ring(p.x_mm, p.y_mm, p.diameter_mm, step_mm)
            if p.shape == "circle"
            else _rectangle(p.x_mm, p.y_mm, p.width_mm, p.height_mm, p.angle_deg, step_mm)
            for p in gripper.pads
        ]
    )
    out = [(pads, 0.0, approach_mm)]
    for e in gripper.body:
        xy = (
            _ring(e.x_mm, e.y_mm, e.diameter_mm, step_mm)
            if e.shape == "cylinder"
            else _rectangle(e.x_mm, e.y_mm, e.width_mm, e.height_mm, e.angle_deg, step_mm)
        )
        out.append((xy, e.z_min_mm, e.z_max_mm + approach_mm))
    return out


def _reference(scene, settings: PickSettings, *, steps: int = 9):
    """Per grasp: (near a wall, how far inside the shrunk box its worst point is, mm)."""
    lo, hi = (np.asarray(b) for b in scene.bin.box_mm)
    c = settings.bin_clearance_mm
    g = _stack(scene)
    margin = np.full(len(g.instance), np.inf)
    for k, gripper in enumerate(g.grippers):
        idx = np.flatnonzero(g.gripper == k)
        d = approach_distance_mm(gripper, settings)
        for xy, near, far in _outlines(gripper, approach_mm=d):
            for away in np.linspace(near, far, steps):
                local = np.column_stack([xy, np.full(len(xy), -away), np.ones(len(xy))])
                world = np.einsum("gij,pj->gpi", g.world_from_tcp[idx], local)[..., :3]
                inside = np.minimum(world[..., :2] - (lo[:2] + c), (hi[:2] - c) - world[..., :2])
                worst = np.where(world[..., 2] <= hi[2], inside.min(axis=2), np.inf).min(axis=1)
                margin[idx] = np.minimum(margin[idx], worst)
    return margin < 0, margin


@pytest.fixture(scope="module")
def reference(scene):
    """The brute-force verdicts at each clearance tried (computed once)."""
    return {c: _reference(scene, PickSettings(bin_clearance_mm=c)) for c in (5.0, 20.0)}


@pytest.mark.parametrize("clearance", [5.0, 20.0])
def test_walls_agree_with_every_pad_outline_point(scene, reference, clearance):
    settings = PickSettings(bin_clearance_mm=clearance)
    g = _stack(scene)
    ours = _near_walls(g, scene.bin, settings=settings, mask=np.ones(len(g.instance), bool))
    theirs, margin = reference[clearance]
    clear = np.abs(margin) > 0.05  # the reference samples each column at 9 heights
    assert theirs[clear].sum() > 20 and (~theirs[clear]).sum() > 500
    np.testing.assert_array_equal(ours[clear], theirs[clear])


def test_a_wall_through_the_parts_frees_nothing_beyond_it(tmp_path):
    out = tmp_path / "picks.json"
    assert (
        main(
            [
                "-q",
                "pick",
                "--scene",
                str(SCAN),
                "--poses",
                str(POSES),
                "--bin",
                "110,0,0,450,330,150",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    doc = json.loads(out.read_text())
    free = [g for i in doc["instances"] for g in i["free"]]
    assert free and doc["order"]
    tcp_x = np.array([g["world_from_tcp"][0][3] for g in free])
    assert tcp_x.min() > 110 + 5.0  # the pads' reach keeps them farther still


def test_grasps_far_from_the_walls_keep_their_verdicts(scene, reference):
    near = check_picks(scene)
    none = check_picks(replace(scene, bin=None))
    g = _stack(scene)
    _, margin = reference[5.0]
    far = margin > 30.0  # farther than 30 mm inside the shrunk box all along
    v_near = np.concatenate([p.verdict for p in near.instances])
    v_none = np.concatenate([p.verdict for p in none.instances])
    assert far.sum() > 500
    # without the bin its floor and walls no longer block: only collisions can go
    same = v_near[far] == v_none[far]
    assert same.mean() > 0.97 and np.all(v_near[far][~same] == 3)  # collision with the floor
    assert len(g.instance) == len(v_near)


def test_a_pose_outside_the_bin_is_named_and_frees_nothing(tmp_path, capsys):
    out = tmp_path / "picks.json"
    rc = main(
        [
            "pick",
            "--scene",
            str(SCAN),
            "--poses",
            str(POSES),
            "--bin",
            "200,0,0,450,330,150",
            "--out",
            str(out),
        ]
    )
    err = capsys.readouterr().err
    assert rc == 0
    doc = json.loads(out.read_text())
    poses = {p["id"]: p for p in json.loads(POSES.read_text())["instances"]}
    by_id = {i["id"]: i for i in doc["instances"]}
    outside = {k for k, i in by_id.items() if i.get("reason") == "outside_bin"}
    assert outside == {"hex_covered", "ribbed_upside_down", "bracket"}
    for k, inst in by_id.items():
        count = sum(inst["rejected"].values()) + len(inst["free"])
        if k in outside:
            assert inst["free"] == [] and inst["rejected"]["outside_bin"] == count
            assert f"instance {k!r} lies outside the bin" in err
            assert poses[k]["world_from_object"][0][3] < 200
        else:
            assert inst["rejected"]["outside_bin"] == 0 and "reason" not in inst
    assert err.count("o3dgrasp: warning:") == 3 and set(doc["order"]).isdisjoint(outside)


def test_a_box_bin_outside_of_the_floor_below_it(scene):
    floor = replace(scene, bin=box_bin((0, 0, 50), (450, 330, 200)))  # the floor 50 mm up
    result = check_picks(floor)
    below = [p for p in result.instances if p.outside_bin]
    assert {p.id for p in below} >= {"hex_covered", "slots_under", "bracket"}
    assert all(len(p.free) == 0 for p in below)


def test_a_mesh_bin_blocks_like_the_box_it_is(scene, reference):
    """The inner box as a mesh (no box given): distance and behind-the-wall tests instead of
    the box's exact columns; they agree wherever the reference is clear of the decision."""
    box = scene.bin
    mesh = replace(box, box_mm=None, path="box.stl")
    g = _stack(scene)
    # a third of the grasps from above (from below, the floor decides, not the walls):
    # distances are slow
    some = (np.arange(len(g.instance)) % 3 == 0) & (g.world_from_tcp[:, 2, 2] < 0)
    ours = _near_walls(g, mesh, settings=PickSettings(), mask=some)
    _, margin = reference[5.0]
    sure_near, sure_far = some & (margin < -1.0), some & (margin > 1.0)
    assert sure_near.sum() > 10 and sure_far.sum() > 100
    np.testing.assert_array_equal(ours[sure_near], True)
    np.testing.assert_array_equal(ours[sure_far], False)
