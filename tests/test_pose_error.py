"""Holding with the robot's pose error: a grasp holds only if it held at its exact pose
and its pose tolerance covers the error."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from o3dgrasp import Settings, generate_grasps, load_gripper
from o3dgrasp.cli import main
from o3dgrasp.part import make_part
from o3dgrasp.testing import shapes

ROOT = Path(__file__).resolve().parents[1]
GRIPPERS = ROOT / "samples/grippers"


def _holds(result):
    return {
        (g.view, g.pixel, g.angle_deg): (g.holds, g.tolerance_mm) for g in result.selected.grasps
    }


def test_a_grasp_holds_only_within_its_tolerance_of_the_pose_error():
    part = make_part(*shapes.plate_with_holes(), path="plate")
    grippers = [load_gripper(GRIPPERS / "pad_large.toml")]
    exact = generate_grasps(part, grippers, Settings(pixel_size_mm=2.0, pose_error_mm=0.0))
    for error in (3.0, 6.0):  # tolerances come in steps of the 2 mm pixel
        off = generate_grasps(part, grippers, Settings(pixel_size_mm=2.0, pose_error_mm=error))
        before, after = _holds(exact), _holds(off)
        assert before.keys() == after.keys()
        for key, (held, tol) in before.items():
            expected = held if held is not True or not tol < error else False
            assert after[key] == (expected, tol), key
        changed = sum(before[k][0] is True and after[k][0] is False for k in before)
        assert changed > 0  # some near holes and edges
        # those that no longer hold go after the ones that still do
        holds = [g.holds for g in off.selected.grasps]
        first_not = holds.index(False) if False in holds else len(holds)
        assert all(h is not False for h in holds[:first_not])
        assert all(h is False for h in holds[first_not:])


def test_the_pose_error_is_a_setting_of_the_document(tmp_path):
    out = tmp_path / "g.json"
    plate = ROOT / "samples/parts/plate_holes.stl"
    argv = ["-q", "grasp", str(plate), "-g", str(GRIPPERS / "pad_large.toml"), "--pixel-size", "2"]
    assert main([*argv, "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["settings"]["pose_error_mm"] == 1.0
    assert main([*argv, "--pose-error", "0", "--out", str(out)]) == 0
    zero = json.loads(out.read_text())
    assert zero["settings"]["pose_error_mm"] == 0.0
    tol = np.array([g["tolerance_mm"] for g in doc["grippers"][0]["grasps"]], dtype=float)
    holds = [g["holds"] for g in doc["grippers"][0]["grasps"]]
    assert all(h is not True or t >= 1.0 for h, t in zip(holds, tol, strict=True))
    assert sum(g["holds"] is True for g in zero["grippers"][0]["grasps"]) > sum(
        h is True for h in holds
    )
