"""A scan stands in for the CAD part: the agreement figures of docs/plugins.md, on small parts."""

from __future__ import annotations

import numpy as np
import pytest

from o3dgrasp import Settings, generate_grasps, load_part
from o3dgrasp.part import make_part
from o3dgrasp.testing import shapes
from o3dgrasp.testing.scans import (
    cad_run_like,
    compare_motion,
    compare_runs,
    synthetic_scan,
    top_only_views,
    write_cloud,
)

from .conftest import circle_gripper

GRIPPERS = [circle_gripper(20.0, compliance_mm=3.0), circle_gripper(40.0, compliance_mm=5.0)]
SETTINGS = Settings(mass_kg=0.2)  # a scan is an open mesh: both runs get the same mass
PARTS = {
    # A plate with two holes, asymmetric, and a bent bracket with a 30 mm flange.
    "plate": shapes.plate_with_holes((120.0, 80.0), holes=((40.0, 30.0, 20.0), (90.0, 52.0, 12.0))),
    "bracket": shapes.l_bracket(length_mm=100.0, base_mm=80.0, flange_mm=30.0, thickness_mm=3.0),
}


@pytest.fixture(scope="module", params=sorted(PARTS))
def runs(request, tmp_path_factory):
    """CAD part, its synthetic scan (about 1 point/mm², 0.3 mm noise, 1 % outliers) and both runs."""
    v, t = PARTS[request.param]
    cad = make_part(v, t, path=request.param)
    points, normals = synthetic_scan(v, t, seed=11)
    path = write_cloud(tmp_path_factory.mktemp("scan") / "scan.ply", points)
    scan = load_part(path)
    scan_run = generate_grasps(scan, GRIPPERS, SETTINGS)
    return cad, points, normals, scan_run, cad_run_like(scan_run, cad, GRIPPERS, settings=SETTINGS)


def test_scan_grasps_heatmaps_and_holes_agree_with_the_cad(runs):
    _, _, _, scan_run, cad_run = runs
    for a in compare_runs(cad_run, scan_run):
        assert a.position_mm <= 2.0 and a.angle_deg <= 3.0, a
        assert a.og_rms <= 0.05 and a.combined_rms <= 0.05, a
        assert a.holes_open == a.holes, a
    assert [v.name for v in scan_run.views if v.kept] == ["+z"]


def test_the_plates_holes_are_found(runs):
    cad, _, _, scan_run, cad_run = runs
    holes = compare_runs(cad_run, scan_run)[0].holes
    assert holes == (2 if cad.path == "plate" else 0)


def test_a_moved_scan_gives_the_same_grasps_moved(runs, tmp_path):
    _, points, normals, scan_run, _ = runs
    motion = shapes.random_rigid_transform(5)
    moved = write_cloud(
        tmp_path / "moved.ply",
        shapes.transform_vertices(points, motion),
        normals @ motion[:3, :3].T,  # the file's normals say where the sensor was
    )
    moved_run = generate_grasps(load_part(moved), GRIPPERS, SETTINGS)
    position, angle = compare_motion(scan_run, moved_run, motion)
    assert position < 0.01 and angle < 0.5


def test_a_cad_run_agrees_with_itself():
    cad = make_part(*PARTS["plate"])
    run = generate_grasps(cad, GRIPPERS, SETTINGS, views=top_only_views(cad, SETTINGS))
    for a in compare_runs(run, run):
        assert a.position_mm == a.strict_position_mm == 0.0
        assert a.angle_deg < 0.05  # float32 normals against float64 poses
        assert a.og_rms == a.combined_rms == 0.0
        assert a.holes == a.holes_open == 2 and a.hole_open_fraction == 1.0
    assert compare_motion(run, run, np.eye(4)) == (0.0, 0.0)
