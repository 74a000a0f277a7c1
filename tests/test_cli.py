"""The command line as a user meets it: output, JSON, exit codes and one-line errors."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from o3dgrasp.cli import main
from o3dgrasp.testing import shapes

from .conftest import write_mesh

ROOT = Path(__file__).resolve().parents[1]
PLATE = str(ROOT / "samples/parts/plate_holes.stl")
SMALL = str(ROOT / "samples/grippers/pad_small.toml")
LARGE = str(ROOT / "samples/grippers/pad_large.toml")


def test_grasp_writes_json_of_the_documented_shape(tmp_path, capsys):
    out = tmp_path / "grasps.json"
    assert (
        main(["grasp", PLATE, "-g", SMALL, "-g", LARGE, "--out", str(out), "--max-grasps", "20"])
        == 0
    )
    printed = capsys.readouterr().out
    assert "selected: pad_large" in printed and "rank" in printed and f"wrote {out}" in printed
    doc = json.loads(out.read_text())
    assert doc["version"] == "0.2.0" and doc["units"] == "mm"
    assert set(doc["part"]) >= {"path", "center_of_gravity", "bbox_min", "bbox_max"}
    assert doc["settings"]["pixel_size"] == 1.0 and doc["settings"]["grid"] == [10.0, 10.0]
    assert doc["settings"]["weights"] == {"og": 1.8, "ow": 0.01, "cog": 1.5, "s": 0.5}
    assert {v["name"] for v in doc["views"]} == {"+z", "-z", "+x", "-x", "+y", "-y"}
    assert doc["selected_gripper"] == doc["grippers"][0]["name"] == "pad_large"
    assert doc["grippers"][0]["selection_score"] >= doc["grippers"][1]["selection_score"]
    g = doc["grippers"][0]["grasps"][0]
    assert set(g) >= {
        "rank",
        "score",
        "view",
        "position",
        "approach",
        "quaternion_xyzw",
        "matrix",
        "overlap_gripper",
        "overlap_workpiece",
        "cog",
        "smoothness",
    }
    assert len(doc["grippers"][0]["grasps"]) == 20
    m = g["matrix"]
    assert m[3] == [0, 0, 0, 1] and [row[3] for row in m[:3]] == g["position"]
    assert [row[2] for row in m[:3]] == g["approach"]


def test_output_is_in_the_files_units(tmp_path, capsys):
    v, t = shapes.box((0.3, 0.2, 0.002), center=(0.15, 0.1, 0.001))
    part = write_mesh(tmp_path / "plate_m.stl", v, t)
    out = tmp_path / "g.json"
    assert (
        main(["grasp", part, "-g", SMALL, "--units", "m", "--out", str(out), "--max-grasps", "3"])
        == 0
    )
    doc = json.loads(out.read_text())
    assert doc["units"] == "m"
    assert doc["part"]["bbox_max"] == pytest.approx([0.3, 0.2, 0.002], abs=1e-7)
    assert doc["grippers"][0]["grasps"][0]["position"][0] == pytest.approx(0.15, abs=0.002)
    assert "position (m)" in capsys.readouterr().out


def test_same_run_twice_gives_identical_bytes(tmp_path):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    for out in (a, b):
        assert main(["-q", "grasp", PLATE, "-g", SMALL, "--out", str(out)]) == 0
    assert a.read_bytes() == b.read_bytes()


def _run_error(capsys, argv, tmp_path):
    out = tmp_path / "never.json"
    code = main([*argv, "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("o3dgrasp: error: ") and err.count("\n") == 1, err
    assert not out.exists() and not list(tmp_path.glob(".never.json*"))
    return err


def _file(path, data):
    path.write_bytes(data)
    return path


@pytest.mark.parametrize(
    ("make", "words"),
    [
        (lambda d: d / "missing.stl", "missing.stl: no such file"),
        (lambda d: _file(d / "empty.stl", b""), "empty.stl: the file is empty"),
        (lambda d: _file(d / "junk.stl", b"junk\n" * 9), "junk.stl: cannot read a mesh"),
    ],
)
def test_bad_part_is_one_line_exit_2_and_no_file(tmp_path, capsys, make, words):
    err = _run_error(capsys, ["grasp", str(make(tmp_path)), "-g", SMALL], tmp_path)
    assert words in err


@pytest.mark.parametrize(
    ("toml", "words"),
    [
        ('[[pads]]\nshape = "oval"\ndiameter = 3\n', "unknown pad shape 'oval'"),
        ('colour = "red"\n[[pads]]\nshape = "circle"\ndiameter = 3\n', "unknown key 'colour'"),
        ('[[pads]]\nshape = "circle"\ndiameter = 0\n', "must be finite and > 0"),
    ],
)
def test_bad_gripper_is_one_line_exit_2(tmp_path, capsys, toml, words):
    g = tmp_path / "bad.toml"
    g.write_text(toml)
    err = _run_error(capsys, ["grasp", PLATE, "-g", str(g)], tmp_path)
    assert "bad.toml" in err and words in err


@pytest.mark.parametrize(
    ("option", "words"),
    [
        (["--weights", "og=1.8,xx=2"], "bad weights"),
        (["--weights", "og=-1"], "`--weights og` must be finite and >= 0"),
        (["--weights", "og=0,ow=0,cog=0,s=0"], "must not all be 0"),
        (["--pixel-size", "0"], "`--pixel-size` must be finite and > 0"),
        (["--max-grasps", "0"], "`--max-grasps` must be an integer >= 1"),
        (["--pick-tolerance", "-0.1"], "`--pick-tolerance` must be finite and >= 0 and <= 1"),
        (["--pick-tolerance", "nan"], "`--pick-tolerance` must be finite and >= 0 and <= 1"),
        (["--density", "-1"], "`--density` must be finite and > 0"),
        (["--mass", "0"], "`--mass` must be finite and > 0"),
        (["--accel", "nan"], "`--accel` must be finite and >= 0"),
        (["--min-safety", "-3"], "`--min-safety` must be finite and >= 0"),
        (["--angle-step", "0"], "`--angle-step` must be finite and > 0 and <= 360"),
        (["--units", "m"], "read as m, so at 1 mm pixels its largest view would have"),
        (["--pixel-size", "500"], "at 500 mm pixels pad 1 of pad_small covers 1 pixels"),
        (["--pixel-size", "10"], "pad 1 of pad_small covers 3 pixels"),
    ],
)
def test_bad_settings_are_one_line_exit_2(tmp_path, capsys, option, words):
    err = _run_error(capsys, ["grasp", PLATE, "-g", SMALL, *option], tmp_path)
    assert words in err


@pytest.mark.parametrize(("gripper", "pixel"), [("pad_small", "10"), ("cups_4", "5")])
def test_a_pixel_too_coarse_for_a_pad_suggests_one_that_works(tmp_path, capsys, gripper, pixel):
    g = str(ROOT / "samples/grippers" / f"{gripper}.toml")
    err = _run_error(capsys, ["grasp", PLATE, "-g", g, "--pixel-size", pixel], tmp_path)
    suggested = re.search(r"use --pixel-size ([\d.]+) or less", err).group(1)
    assert float(suggested) < float(pixel)
    assert (
        main(["-q", "grasp", PLATE, "-g", g, "--pixel-size", suggested, "--max-grasps", "1"]) == 0
    )


def test_open_mesh_without_mass_grasps_with_one_warning(tmp_path, capsys):
    v, t = shapes.box((50, 50, 2), center=(25, 25, 1))
    keep = v[t][:, :, 2].min(axis=1) < 2.0  # drop the top face: an open shell
    part = write_mesh(tmp_path / "open.ply", v, t[keep])
    out = tmp_path / "g.json"
    assert main(["grasp", part, "-g", SMALL, "--out", str(out)]) == 0
    captured = capsys.readouterr()
    warnings = [line for line in captured.err.splitlines() if "warning" in line]
    assert len(warnings) == 1 and "open.ply: the mesh is not closed" in warnings[0]
    assert "--mass KG" in warnings[0] and "--density" in warnings[0]
    assert "part mass unknown" in captured.out and "–" in captured.out
    assert "required safety factor" not in captured.out  # it cannot be judged: no claim
    doc = json.loads(out.read_text())
    assert doc["part"]["mass_kg"] is None and doc["part"]["weight_n"] is None
    assert "note" not in doc["grippers"][0]
    g = doc["grippers"][0]["grasps"][0]
    assert g["safety_factor"] is None and g["peel_safety"] is None and g["part_weight_n"] is None
    assert g["holds"] is None and g["holding_force_n"] > 0
    # A safety factor that cannot be checked is an error, not a silent pass.
    err = _run_error(capsys, ["grasp", part, "-g", SMALL, "--min-safety", "2"], tmp_path)
    assert "--min-safety" in err and "mass is unknown" in err and "--mass" in err
    assert main(["-q", "grasp", part, "-g", SMALL, "--mass", "0.04", "--min-safety", "2"]) == 0


def test_unwritable_output_fails_before_any_work(tmp_path, capsys):
    code = main(["grasp", PLATE, "-g", SMALL, "--out", str(tmp_path / "no" / "such" / "dir.json")])
    assert code == 2 and "does not exist" in capsys.readouterr().err


def test_help_is_instant_and_imports_nothing_heavy():
    code = (
        "import sys, contextlib, io\n"
        "from o3dgrasp.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    try: main(['grasp', '--help'])\n"
        "    except SystemExit: pass\n"
        "heavy = [m for m in ('open3d', 'scipy', 'cv2', 'rerun', 'numpy') if m in sys.modules]\n"
        "print(heavy)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    assert out.strip() == "[]"


def test_module_entry_point_runs():
    out = subprocess.run(
        [sys.executable, "-m", "o3dgrasp", "--version"], capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == "o3dgrasp 0.2.0"


def test_output_file_gets_the_usual_permissions(tmp_path):
    import os
    import stat

    out = tmp_path / "g.json"
    assert main(["-q", "grasp", PLATE, "-g", SMALL, "--out", str(out), "--max-grasps", "1"]) == 0
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(out.stat().st_mode) == 0o666 & ~umask


def test_a_closed_pipe_is_no_traceback():
    cmd = f"{sys.executable} -m o3dgrasp grasp {PLATE} -g {SMALL} --pixel-size 2 | head -1"
    out = subprocess.run(["bash", "-c", cmd], check=False, capture_output=True, text=True)
    assert out.stdout.startswith("part: ") and "Traceback" not in out.stderr


def test_a_pad_too_large_for_exact_moments_names_the_file_and_a_pixel_that_works(
    tmp_path, capsys
):
    g = tmp_path / "huge.toml"
    g.write_text('name = "huge"\n[[pads]]\nshape = "circle"\ndiameter = 1000\n')
    err = _run_error(capsys, ["grasp", PLATE, "-g", str(g), "--mass", "1"], tmp_path)
    assert f"{g}: huge is 1000 mm across" in err and "use --pixel-size 1.3 or more" in err


def test_a_part_in_metres_read_as_mm_gets_the_same_advice_twice(tmp_path, capsys):
    v, t = shapes.plate_with_holes()
    part = write_mesh(tmp_path / "metres.stl", v / 1000.0, t)
    assert main(["grasp", part, "-g", SMALL, "--out", str(tmp_path / "never.json")]) == 2
    warning, error = capsys.readouterr().err.splitlines()
    assert warning.startswith("o3dgrasp: warning: ") and "pass --units m" in warning
    assert error.startswith("o3dgrasp: error: ") and "no ray hits the part" in error
    assert "if the file is in metres, pass --units m" in error and "--pixel-size" not in error
    assert not (tmp_path / "never.json").exists()


def test_a_shortfall_is_never_rounded_up_to_100_percent():
    from o3dgrasp.pipeline import _note

    class _G:
        name = "pad"

    class _M:
        H_og = np.array([[0.997]])
        candidates = np.array([[True]])

    class _Grasp:
        holds = True

    assert "at best 99.7% of its contact area" in _note(_G(), (_M(),), (_Grasp(),))
