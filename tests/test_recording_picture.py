"""tools/recording_picture.py draws a PNG from a recording read back from its file."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from o3dgrasp import Settings, generate_grasps
from o3dgrasp._files import Outputs
from o3dgrasp.recording import log_result, open_recording

from .conftest import circle_gripper, plate_part

ROOT = Path(__file__).resolve().parents[1]


def test_the_picture_tool_draws_a_recording(tmp_path):
    pytest.importorskip("matplotlib")
    spec = importlib.util.spec_from_file_location(
        "recording_picture", ROOT / "tools/recording_picture.py"
    )
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    rrd = tmp_path / "plate.rrd"
    with Outputs() as outputs:
        with open_recording(outputs, outputs.file(rrd, "--rrd")) as rec:
            result = generate_grasps(
                plate_part(),
                [circle_gripper(20.0), circle_gripper(40.0)],
                Settings(pixel_size_mm=4.0),
            )
            log_result(result, rec)
        outputs.commit()
    out = tool.draw(rrd, tmp_path / "pic.png", dpi=30)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pic.png", "plate.rrd"]  # no temp left
