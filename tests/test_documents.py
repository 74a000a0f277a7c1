"""The JSON documents: each kind written, read back and written again gives the same bytes;
the one grasps reader serves both export and pick; PartRequest checks each field once."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from o3dgrasp import InvalidInputError, Settings, generate_grasps, load_gripper
from o3dgrasp.cli import main
from o3dgrasp.document import (
    document_bytes,
    poses_bytes,
    read_grasps_document,
    read_picks,
    read_poses,
)
from o3dgrasp.exports import read_document
from o3dgrasp.part import PartRequest, load_part, make_part
from o3dgrasp.picking.inputs import read_grasps
from o3dgrasp.testing import shapes

ROOT = Path(__file__).resolve().parents[1]
BIN = ROOT / "samples/bin"
GRIPPERS = ROOT / "samples/grippers"


@pytest.fixture(scope="module")
def grasps_file(tmp_path_factory) -> Path:
    """A two-gripper document of a holed plate (a magnet with pads of its own kind too)."""
    part = make_part(*shapes.plate_with_holes(), path="plate.stl")
    grippers = [load_gripper(GRIPPERS / f) for f in ("cups_4.toml", "magnet_rect.toml")]
    result = generate_grasps(part, grippers, Settings(pixel_size_mm=4.0, mass_kg=1.0))
    path = tmp_path_factory.mktemp("doc") / "plate.json"
    path.write_bytes(document_bytes(result))
    return path


def test_grasps_write_read_write_is_the_same_bytes(grasps_file, tmp_path):
    doc = read_grasps_document(grasps_file)
    assert doc.to_bytes() == grasps_file.read_bytes()
    again = tmp_path / "again.json"
    again.write_bytes(doc.to_bytes())
    assert read_grasps_document(again).to_bytes() == grasps_file.read_bytes()
    assert sorted(g.name for g in doc.grippers) == ["cups_4", "magnet_rect"]  # best first
    cups = doc.gripper("cups_4")
    assert cups.pads_on.shape == (len(cups), 4) and cups.switchable


def test_picks_write_read_write_is_the_same_bytes(tmp_path):
    out = tmp_path / "picks.json"
    rc = main(
        [
            "-q",
            "pick",
            "--scene",
            str(BIN / "scan.npy"),
            "--poses",
            str(BIN / "POSES.json"),
            "--bin",
            "0,0,0,450,330,150",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    doc = read_picks(out)
    assert doc.to_bytes() == out.read_bytes()
    assert doc.order and all(any(i.id == n for i in doc.instances) for n in doc.order)
    first = next(i for i in doc.instances if i.id == doc.order[0])
    assert len(first.grippers) == len(first.world_from_tcp) > 0
    again = tmp_path / "again.json"
    again.write_bytes(doc.to_bytes())
    assert read_picks(again).to_bytes() == out.read_bytes()


def test_poses_write_read_write_is_the_same_bytes(tmp_path):
    doc = read_poses(BIN / "POSES.json")
    assert doc.to_bytes() == (BIN / "POSES.json").read_bytes()
    assert poses_bytes(doc.units, doc.data["instances"]) == doc.to_bytes()
    assert doc.units == "mm" and len(doc.entries) == len(doc.data["instances"])
    copy = tmp_path / "POSES.json"
    copy.write_bytes(doc.to_bytes())
    for name in {e.grasps_path.name for e in doc.entries}:
        shutil.copy(BIN / name, tmp_path / name)
    assert read_poses(copy).to_bytes() == doc.to_bytes()


def test_export_and_pick_read_the_same_poses_from_one_document():
    path = BIN / "hex_plate.json"
    exported = read_document(path)
    picked = read_grasps(path)
    for i, g in enumerate(exported.grippers):
        rows = picked.gripper_index == i
        np.testing.assert_array_equal(picked.rank[rows], g.ranks)
        np.testing.assert_array_equal(picked.score[rows], g.scores)
        mm = g.object_from_tcp.copy()
        mm[:, :3, 3] *= exported.mm_per_unit
        np.testing.assert_array_equal(picked.object_from_tcp[rows], mm)
        assert [None if h < 0 else bool(h) for h in picked.holds[rows]] == list(g.holds)
    raw = json.loads(path.read_text())
    assert (
        raw["grippers"][0]["grasps"][0]["matrix"]
        == exported.grippers[0].object_from_tcp[0].tolist()
    )


def test_the_readers_share_one_message_for_bad_json(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{"units": "mm",\n "order": [}')
    for read in (read_grasps_document, read_picks, read_poses):
        with pytest.raises(InvalidInputError, match=r"invalid JSON at line 2, column 12"):
            read(bad)


# ------------------------------------------------------------------------------ PartRequest


@pytest.mark.parametrize(
    ("fields", "words"),
    [
        ({"path": ""}, "`path` must be a non-empty file path"),
        ({"path": None}, "`path` must be a file path, got None"),
        ({"units": "cm"}, "`units`: unknown units 'cm'"),
        ({"source": ""}, "`source` must be a source's name"),
        (
            {"options": [("linear", "0.1"), ("linear", "0.2")]},
            "`options`: the key 'linear' is given twice",
        ),
        ({"options": ["linear=0.1"]}, "`options` must be a mapping or (key, value) pairs"),
        ({"options": {1: "x"}}, "`options`: a key must be a non-empty string"),
        ({"body": True}, "`body` must be a name or an index, got True"),
        ({"body": 1.5}, "`body` must be a name or an index, got 1.5"),
        ({"pixel_size_mm": 0}, "`pixel_size_mm` must be finite and > 0, got 0"),
        ({"pixel_size_mm": float("nan")}, "`pixel_size_mm` must be finite and > 0"),
        ({"pixel_size_mm": "1"}, "`pixel_size_mm` must be a number"),
    ],
)
def test_each_bad_request_field_is_one_line_naming_it(fields, words):
    with pytest.raises(InvalidInputError) as info:
        PartRequest(**{"path": "part.stl", **fields})
    assert words in str(info.value)
    assert "\n" not in str(info.value)


def test_a_request_loads_what_the_keywords_load():
    plate = ROOT / "samples/parts/two_bodies.step"
    by_request = load_part(PartRequest(str(plate), body="plate_a", pixel_size_mm=2.0))
    by_keywords = load_part(plate, body="plate_a", pixel_size_mm=2.0)
    np.testing.assert_array_equal(by_request.vertices_mm, by_keywords.vertices_mm)
    assert by_request.body == by_keywords.body == "plate_a"
    with pytest.raises(TypeError, match="not both"):
        load_part(PartRequest(str(plate)), body="plate_a")


def test_the_cli_names_its_own_option(tmp_path, capsys):
    rc = main(
        [
            "grasp",
            str(ROOT / "samples/parts/plate_holes.stl"),
            "-g",
            str(GRIPPERS / "pad_small.toml"),
            "--source-option",
            "a=1",
            "--source-option",
            "a=2",
            "--out",
            str(tmp_path / "g.json"),
        ]
    )
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1
    assert "--source-option: the key 'a' is given twice" in err
    assert not (tmp_path / "g.json").exists()


@pytest.mark.parametrize(
    ("version", "words"),
    [
        (None, "the document has no `version`"),
        ("v1", "the document has no `version`"),
        ("9.0.0", "written by o3dgrasp 9.0.0, newer than this o3dgrasp"),
    ],
)
def test_a_document_without_version_or_from_a_later_o3dgrasp_is_refused(
    grasps_file, tmp_path, capsys, version, words
):
    doc = json.loads(grasps_file.read_text())
    if version is None:
        doc.pop("version")
    else:
        doc["version"] = version
    path = tmp_path / "doc.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(InvalidInputError, match=words):
        read_grasps_document(path)
    out = tmp_path / "out.csv"
    assert main(["export", str(path), "-f", "csv", "-o", str(out)]) == 2
    assert words in capsys.readouterr().err and not out.exists()
    doc["version"] = "0.1.9"  # an earlier one reads
    path.write_text(json.dumps(doc))
    assert read_grasps_document(path).units == "mm"
