"""Outputs never destroy: devices, FIFOs, inputs and each other are refused before any work,
and a run that fails while writing leaves every output as it was."""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from o3dgrasp import _files
from o3dgrasp.cli import main
from o3dgrasp.errors import SourceError

ROOT = Path(__file__).resolve().parents[1]
PLATE = ROOT / "samples/parts/plate_holes.stl"
SMALL = ROOT / "samples/grippers/pad_small.toml"
MESH_GRIPPER = ROOT / "samples/grippers/cup_mesh.toml"


@pytest.fixture
def work(tmp_path, monkeypatch):
    """A folder with copies of a part and a gripper, as a user's working folder."""
    shutil.copy(PLATE, tmp_path / "victim.stl")
    shutil.copy(SMALL, tmp_path / "g.toml")
    monkeypatch.chdir(tmp_path)
    return tmp_path


def _fails(capsys, argv) -> str:
    code = main(["grasp", "victim.stl", "-g", "g.toml", "--max-grasps", "1", *argv])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith("o3dgrasp: error: ") and err.count("\n") == 1, err
    return err


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()}


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["--out", "victim.stl"], "would overwrite the input victim.stl"),
        (["--out", "g.toml"], "would overwrite the input g.toml"),
        (["--rrd", "./victim.stl"], "would overwrite the input"),
        (["--out", "x.json", "--rrd", "x.json"], "name the same output"),
        (["--out", "/dev/full"], "is a character device"),
        (["--out", "/dev/stdout"], "inside /dev"),  # whatever standard output is bound to
        (["--out", "."], "is a folder, not an output file"),
        (["--report", "."], "would replace the current folder"),
        (["--out", "/proc/x.json"], "is inside /proc"),
        (["--rrd", "/proc/x.rrd"], "is inside /proc"),
        (["--out", "/sys/x.json"], "is inside /sys"),
        (["--report", "/proc/rep"], "cannot write into the folder /proc"),
    ],
)
def test_dangerous_outputs_are_refused_before_any_work(work, capsys, argv, words):
    before = _snapshot(work)
    err = _fails(capsys, argv)
    assert words in err
    assert _snapshot(work) == before  # the inputs are untouched, nothing was added
    assert os.path.exists("/dev/full") and not Path("/dev/full").is_file()


def test_a_fifo_and_a_socket_are_refused(work, capsys):
    os.mkfifo("fifo")
    assert "is a FIFO" in _fails(capsys, ["--out", "fifo"])
    with socket.socket(socket.AF_UNIX) as s:
        s.bind("sock")
        assert "is a socket" in _fails(capsys, ["--out", "sock"])


def test_other_names_of_an_input_are_refused(work, capsys):
    os.symlink("victim.stl", "link.json")
    os.link("g.toml", "hard.json")
    assert "would overwrite the input victim.stl" in _fails(capsys, ["--out", "link.json"])
    assert "would overwrite the input g.toml" in _fails(capsys, ["--out", "hard.json"])


def test_a_mesh_grippers_mesh_is_an_input(work, capsys):
    for name in ("cup_mesh.toml", "cup_mesh.stl"):
        shutil.copy(MESH_GRIPPER.parent / name, work / name)
    code = main(["grasp", "victim.stl", "-g", "cup_mesh.toml", "--out", "cup_mesh.stl"])
    assert code == 2 and "would overwrite the input cup_mesh.stl" in capsys.readouterr().err


def test_a_report_folder_holding_other_files_is_not_emptied(work, capsys):
    (work / "rep").mkdir()
    (work / "rep" / "notes.txt").write_text("mine")
    assert "holds other files (notes.txt)" in _fails(capsys, ["--report", "rep"])
    assert (work / "rep" / "notes.txt").read_text() == "mine"


def test_out_dash_writes_only_the_json_to_stdout():
    out = subprocess.run(
        [sys.executable, "-m", "o3dgrasp", "grasp", str(PLATE), "-g", str(SMALL), "--out", "-",
         "--max-grasps", "2", "--pixel-size", "2"],
        capture_output=True, text=True, check=True,
    )
    doc = json.loads(out.stdout)  # nothing but the document
    assert doc["selected_gripper"] == "pad_small" and len(doc["grippers"][0]["grasps"]) == 2
    assert "selected: pad_small" in out.stderr and not Path("-").exists()


def test_a_failed_write_leaves_every_output_as_it_was(work, capsys, monkeypatch):
    (work / "old.json").write_text("old json")
    (work / "old.rrd").write_text("old recording")
    real = os.replace
    calls = []

    def flaky(src, dst):
        calls.append((src, dst))
        if len(calls) == 2:  # the second output's rename fails (disk full, say)
            raise OSError(28, "No space left on device")
        return real(src, dst)

    monkeypatch.setattr(_files.os, "replace", flaky)
    err = _fails(capsys, ["--out", "old.json", "--rrd", "old.rrd"])
    assert "old.json: cannot be written (No space left on device)" in err
    assert (work / "old.json").read_text() == "old json"
    assert (work / "old.rrd").read_text() == "old recording"
    assert sorted(p.name for p in work.iterdir()) == ["g.toml", "old.json", "old.rrd", "victim.stl"]


def test_outputs_commit_replaces_a_report_folder_whole(tmp_path):
    target = tmp_path / "rep"
    target.mkdir()
    (target / "a.png").write_bytes(b"old")
    with _files.Outputs() as out:
        folder = out.folder(target, "--report", replaceable=lambda n: n.endswith(".png"))
        out.stage_folder(folder, {"b.png": b"new"})
        out.commit()
    assert sorted(p.name for p in target.iterdir()) == ["b.png"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep"]


def test_write_atomic_refuses_its_inputs(tmp_path):
    src = tmp_path / "in.csv"
    src.write_text("data")
    with pytest.raises(SourceError, match="would overwrite the input"):
        _files.write_atomic(src, b"x", inputs=[src])
    assert src.read_text() == "data"
