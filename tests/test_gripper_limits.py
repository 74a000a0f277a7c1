"""Gripper values a hostile or mistaken file gives: each refused in one line naming the
file, the key and the value, quickly and in little memory, before any raster is made."""

from __future__ import annotations

import resource
from pathlib import Path

import numpy as np
import pytest

from o3dgrasp import InvalidInputError, Settings, SourceError, generate_grasps, load_gripper
from o3dgrasp.gripper import angle_plan, gripper_from_dict
from o3dgrasp.gripper import plan as plan_module
from o3dgrasp.part import make_part
from o3dgrasp.testing import shapes
from tests.conftest import run_cli

ROOT = Path(__file__).resolve().parents[1]
CIRCLE = '[[pads]]\nshape = "circle"\ndiameter = 20\n'


@pytest.mark.parametrize(
    ("text", "words"),
    [
        (
            '[[pads]]\nshape = "circle"\ndiameter = 1e12\n',
            "`[[pads]] #1 diameter` must be finite and > 0 and <= 10000, got 1000000000000.0",
        ),
        (
            '[[pads]]\nshape = "rect"\nwidth = 20\nheight = 10001\n',
            "`[[pads]] #1 height` must be finite and > 0 and <= 10000",
        ),
        (
            '[[pads]]\nshape = "circle"\ndiameter = 20\nx = -2e4\n',
            "`[[pads]] #1 x` must be finite and >= -10000 and <= 10000, got -20000.0",
        ),
        (
            "compliance = 1e5\n" + CIRCLE,
            "`compliance` must be finite and > 0 and <= 10000, got 100000.0",
        ),
        ("rim_width = 1e9\n" + CIRCLE, "`rim_width` must be finite and > 0 and <= 10000"),
        (
            "rim_width = 10\n" + CIRCLE,
            "`rim_width` = 10 mm must be below the radius of [[pads]] #1 (10 mm",
        ),
        (
            'rim_width = 6\n[[pads]]\nshape = "rect"\nwidth = 40\nheight = 12\n',
            "(6 mm, half its smaller side)",
        ),
        (
            "tool_length = 2e4\n" + CIRCLE,
            "`tool_length` must be finite and >= 0 and <= 10000, got 20000.0",
        ),
        (
            "approach_distance = 1e300\n" + CIRCLE,
            "`approach_distance` must be finite and >= 0 and <= 10000, got 1e+300",
        ),
        (
            "retreat_distance = 10500\n" + CIRCLE,
            "`retreat_distance` must be finite and >= 0 and <= 10000",
        ),
        (
            "flange_from_tcp = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 2e4], [0, 0, 0, 1]]\n"
            + CIRCLE,
            "`flange_from_tcp`'s translation [0.0, 0.0, 20000.0] is more than 10,000 mm",
        ),
        (
            "angle_step = 0.01\n" + CIRCLE,
            "`angle_step` must be finite and >= 0.5 and <= 360, got 0.01",
        ),
        (
            CIRCLE + '[[body]]\nshape = "cylinder"\ndiameter = 1e12\nz_min = 0\nz_max = 40\n',
            "`[[body]] #1 diameter` must be finite and > 0 and <= 10000",
        ),
        (
            CIRCLE + '[[body]]\nshape = "box"\nwidth = 30\nheight = 30\nz_min = 0\nz_max = 2e4\n',
            "`[[body]] #1 z_max` must be finite and > 0 and <= 10000",
        ),
        (
            CIRCLE
            + '[[body]]\nshape = "box"\nwidth = 30\nheight = 30\ny = 1e6\nz_min = 0\nz_max = 20\n',
            "`[[body]] #1 y` must be finite and >= -10000 and <= 10000",
        ),
        (
            CIRCLE + '[[body]]\nshape = "mesh"\nmesh = "holder.stl"\nmesh_units = "m"\n',
            "the body mesh of [[body]] #1 (mesh_units = m) reaches 60,000 mm from the TCP",
        ),
        (
            CIRCLE + '[[body]]\nshape = "mesh"\nmesh = "holder.stl"\nband = 0.001\n',
            "`[[body]] #1 band` must be finite and >= 0.1",
        ),
        (
            'mesh = "holder.stl"\nmesh_units = "m"\n',
            "the gripper mesh (mesh_units = m) reaches 60,000 mm",
        ),
    ],
)
def test_gripper_values_are_refused_in_one_line(tmp_path, text, words):
    gripper = _files(tmp_path, text)
    with pytest.raises((InvalidInputError, SourceError)) as info:
        load_gripper(gripper)
    message = str(info.value)
    assert words in message and "\n" not in message
    assert "g.toml" in message or "holder.stl" in message


def _files(tmp_path: Path, text: str) -> Path:
    """The gripper file *text*, beside a 60 mm tall holder mesh (60 m read as metres)."""
    from tests.conftest import write_mesh

    write_mesh(tmp_path / "holder.stl", *shapes.box((40, 40, 60), center=(0, 0, -30)))
    gripper = tmp_path / "g.toml"
    gripper.write_text(text)
    return gripper


@pytest.mark.parametrize(
    "text",
    [
        '[[pads]]\nshape = "circle"\ndiameter = 1e12\n',
        CIRCLE + '[[body]]\nshape = "cylinder"\ndiameter = 1e12\nz_min = 0\nz_max = 40\n',
        CIRCLE + '[[body]]\nshape = "mesh"\nmesh = "holder.stl"\nmesh_units = "m"\n',
    ],
)
def test_the_command_refuses_them_before_any_work(tmp_path, text):
    """What once asked for terabytes (or 15 GB, a body mesh in metres) is refused by a
    process that stays small: no raster is made."""
    gripper = _files(tmp_path, text)
    out = tmp_path / "grasps.json"
    run = run_cli(
        "grasp",
        str(ROOT / "samples/parts/plate_holes.stl"),
        "-g",
        str(gripper),
        "--out",
        str(out),
        cwd=tmp_path,
    )
    peak_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss  # the largest child yet
    assert run.returncode == 2 and run.stderr.count("\n") == 1, run.stderr
    assert run.stderr.startswith("o3dgrasp: error: ") and not out.exists()
    assert peak_kb < 1.5 * 2**20


def test_a_fine_band_is_raised_to_bound_the_bands(tmp_path, caplog):
    from tests.conftest import write_mesh

    v, t = shapes.box((20, 20, 200), center=(0, 0, -100))
    write_mesh(tmp_path / "tall.stl", v, t)
    data = {
        "pads": [{"shape": "circle", "diameter": 20.0}],
        "body": [{"shape": "mesh", "mesh": "tall.stl", "band": 0.1}],
    }
    g = gripper_from_dict(data, path=str(tmp_path / "g.toml"))
    assert "slices its 200 mm into more than 500 bands; using 0.4 mm" in caplog.text
    assert 1 <= len(g.body) <= 500


def test_a_plan_too_large_for_memory_is_one_line_with_both(monkeypatch):
    g = gripper_from_dict({"pads": [{"shape": "rect", "width": 400.0, "height": 300.0}]})
    monkeypatch.setattr("o3dgrasp._memory.available_memory_bytes", lambda: 50 * 2**20)
    with pytest.raises(InvalidInputError) as info:
        angle_plan(g, pixel_size_mm=0.5)
    text = str(info.value)
    assert "the footprints of gripper (500 mm across) at 12 angles and 0.5 mm pixels" in text
    assert "more than the memory available (40 MB)" in text
    suggested = float(text.rsplit("--pixel-size ", 1)[1].split()[0])
    need = plan_module._PLAN_BYTES_PER_CELL * 12 * (2 * g.kernel_half_size(0.5) + 1) ** 2
    assert need > 40 * 2**20 and suggested >= 0.5 * np.sqrt(need / (40 * 2**20))
    angle_plan(g, pixel_size_mm=suggested)  # the suggestion fits


def test_a_gripper_too_large_for_the_plane_fit_fails_before_its_rasters():
    part = make_part(*shapes.plate_with_holes(), path="plate")
    g = gripper_from_dict({"pads": [{"shape": "rect", "width": 9000.0, "height": 8000.0}]})
    with pytest.raises(InvalidInputError, match=r"too large at 1 mm pixels .* --pixel-size 12\.8"):
        generate_grasps(part, [g], Settings(pixel_size_mm=1.0))
