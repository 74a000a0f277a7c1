"""The command line a cell runs unattended: one-line refusals, values starting with '-',
NaN scan points, inputs that are never outputs, a defined order of equal bodies."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from o3dgrasp.cli import main
from o3dgrasp.part import load_bodies
from o3dgrasp.testing import shapes
from o3dgrasp.testing.scans import write_cloud
from tests.conftest import run_cli

ROOT = Path(__file__).resolve().parents[1]
BIN = ROOT / "samples/bin"
PLATE = ROOT / "samples/parts/plate_holes.stl"
SMALL = ROOT / "samples/grippers/pad_small.toml"


@pytest.mark.parametrize(
    ("argv", "line"),
    [
        (
            ["pick", "--scene", "s.npy", "--max-tilt"],
            (
                "o3dgrasp pick: error: argument --max-tilt: expected one argument "
                "(see o3dgrasp pick --help)"
            ),
        ),
        (
            ["grasp", "p.stl"],
            (
                "o3dgrasp grasp: error: the following arguments are required: --gripper/-g "
                "(see o3dgrasp grasp --help)"
            ),
        ),
        (
            ["export", "g.json", "--format", "yaml", "--out", "x"],
            "o3dgrasp export: error: argument --format/-f: invalid choice: 'yaml'",
        ),
        (["launch"], "o3dgrasp: error: argument COMMAND: invalid choice: 'launch'"),
    ],
)
def test_argparse_errors_are_one_line_without_usage(argv, line):
    run = run_cli(*argv)
    assert run.returncode == 2 and run.stdout == ""
    assert run.stderr.count("\n") == 1 and run.stderr.startswith(line), run.stderr
    assert "usage:" not in run.stderr


def test_values_may_start_with_a_minus(tmp_path, capsys):
    scan, poses = BIN / "scan.npy", BIN / "POSES.json"
    forms = [
        ["--bin", "-10,0,0,450,330,150", "--up", "+z", "--sensor", "-50,0,800"],
        ["--bin=-10,0,0,450,330,150", "--up=+z", "--sensor=-50,0,800"],
    ]
    outs = []
    for n, extra in enumerate(forms):
        out = tmp_path / f"p{n}.json"
        assert (
            main(
                [
                    "-q",
                    "pick",
                    "--scene",
                    str(scan),
                    "--poses",
                    str(poses),
                    *extra,
                    "--out",
                    str(out),
                ]
            )
            == 0
        )
        outs.append(out.read_bytes())
    assert outs[0] == outs[1]
    assert (
        main(
            [
                "-q",
                "pick",
                "--scene",
                str(scan),
                "--poses",
                str(poses),
                "--up",
                "-z",
                "--out",
                str(tmp_path / "down.json"),
            ]
        )
        == 0
    )
    grid = tmp_path / "grid.csv"
    assert (
        main(["-q", "grid", str(PLATE), "-g", str(SMALL), "--view", "-z", "--out", str(grid)]) == 0
    )
    assert grid.read_text().count("\n") > 5
    # an option's own name is not a value: `--out --rrd` stays the error it is
    err = run_cli("grasp", PLATE, "-g", SMALL, "--out", "--rrd", "x.rrd").stderr
    assert "argument --out/-o: expected one argument" in err


def test_nan_points_are_dropped_with_one_warning(tmp_path, capsys):
    points = np.load(BIN / "scan.npy").astype(np.float64)
    holes = np.random.default_rng(4).choice(len(points), 1234, replace=False)
    points[holes, 1] = np.nan
    scan = tmp_path / "scan.npy"
    np.save(scan, points.astype(np.float32))
    out = tmp_path / "picks.json"
    rc = main(
        [
            "pick",
            "--scene",
            str(scan),
            "--poses",
            str(BIN / "POSES.json"),
            "--bin",
            "0,0,0,450,330,150",
            "--out",
            str(out),
        ]
    )
    err = capsys.readouterr().err
    assert rc == 0 and out.exists()
    assert err == f"o3dgrasp: warning: {scan}: 1,234 points with NaN coordinates dropped\n"
    # the point-cloud source likewise: a scan standing in for CAD
    cloud = np.random.default_rng(1).uniform((0, 0, 2), (300, 200, 2), size=(40_000, 3))
    cloud[:5] = np.nan
    ply = write_cloud(tmp_path / "scan.ply", cloud)
    rc = main(
        [
            "grasp",
            str(ply),
            "-g",
            str(SMALL),
            "--pixel-size",
            "4",
            "--mass",
            "1",
            "--out",
            str(tmp_path / "g.json"),
        ]
    )
    err = capsys.readouterr().err
    assert rc == 0 and f"{ply}: 5 points with NaN coordinates dropped" in err
    only_nan = tmp_path / "nan.npy"
    np.save(only_nan, np.full((200, 3), np.nan))
    rc = main(["pick", "--scene", str(only_nan), "--poses", str(BIN / "POSES.json")])
    err = capsys.readouterr().err
    assert rc == 2 and err == f"o3dgrasp: error: {only_nan}: all 200 points have NaN coordinates\n"


@pytest.fixture
def bin_copy(tmp_path) -> Path:
    """samples/bin and what its grasps JSONs name (parts, grippers), beside each other."""
    shutil.copytree(BIN, tmp_path / "bin")
    shutil.copytree(ROOT / "samples/parts", tmp_path / "parts")
    shutil.copytree(ROOT / "samples/grippers", tmp_path / "grippers")
    return tmp_path / "bin"


def _inputs_of(folder: Path) -> dict[str, Path]:
    return {
        "scan": folder / "scan.npy",
        "poses": folder / "POSES.json",
        "grasps": folder / "hex_plate.json",
        "part": folder.parent / "parts/hex_plate.stl",
        "gripper": folder.parent / "grippers/cups_4.toml",
    }


@pytest.mark.parametrize("what", ["scan", "poses", "grasps", "part", "gripper"])
@pytest.mark.parametrize("spelling", ["dot", "symlink", "hardlink"])
def test_pick_never_writes_over_an_input(bin_copy, capsys, what, spelling):
    target = _inputs_of(bin_copy)[what]
    before = target.read_bytes()
    if spelling == "dot":
        out = target.parent / "." / target.name
    else:
        out = bin_copy.parent / f"out-{what}"
        (os.symlink if spelling == "symlink" else os.link)(target, out)
    for option in ("--out", "--rrd"):
        rc = main(
            [
                "pick",
                "--scene",
                str(bin_copy / "scan.npy"),
                "--poses",
                str(bin_copy / "POSES.json"),
                option,
                str(out),
            ]
        )
        err = capsys.readouterr().err
        assert rc == 2 and err.count("\n") == 1, err
        assert "would overwrite the input" in err
        assert target.read_bytes() == before


def test_equal_bodies_are_numbered_by_their_centre(tmp_path):
    from tests.conftest import write_mesh

    a_v, a_t = shapes.box((40, 20, 2), center=(60, 0, 0))
    b_v, b_t = shapes.box((40, 20, 2), center=(-60, 5, 0))
    c_v, c_t = shapes.box((40, 20, 2), center=(-60, -5, 9))
    for order, name in (((0, 1, 2), "abc.stl"), ((2, 1, 0), "cba.stl")):
        meshes = [(a_v, a_t), (b_v, b_t), (c_v, c_t)]
        v, t, offset = [], [], 0
        for k in order:
            v.append(meshes[k][0])
            t.append(meshes[k][1] + offset)
            offset += len(meshes[k][0])
        path = write_mesh(tmp_path / name, np.concatenate(v), np.concatenate(t))
        bodies = load_bodies(path)
        centres = [tuple(np.round(b.part.vertices_mm.mean(axis=0), 6)) for b in bodies]
        assert centres == [(-60.0, -5.0, 9.0), (-60.0, 5.0, 0.0), (60.0, 0.0, 0.0)], name
