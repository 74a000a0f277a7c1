"""The flange, approach and retreat of a grasp, and `o3dgrasp export`'s formats.

Every export is read back with an independent parser (PyYAML, json, csv) and every pose
in it rebuilt and compared with the grasps document it came from.
"""

from __future__ import annotations

import csv
import io
import json
import re
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from o3dgrasp.cli import main
from o3dgrasp.errors import InvalidInputError
from o3dgrasp.gripper import gripper_from_dict
from o3dgrasp.testing import shapes

from .conftest import run_cli, write_mesh

ROOT = Path(__file__).resolve().parents[1]
BRACKET = str(ROOT / "samples/parts/bent_bracket.stl")
PLATE = str(ROOT / "samples/parts/plate_holes.stl")
SMALL = str(ROOT / "samples/grippers/pad_small.toml")
CUPS = str(ROOT / "samples/grippers/cups_4.toml")

TOOL_TOML = """
name = "tool120"
tool_length = 120.0
approach_distance = 30.0
retreat_distance = 80.0
[[pads]]
shape = "circle"
diameter = 20.0
"""

PAD = {"pads": [{"shape": "circle", "diameter": 20.0}]}


# ----------------------------------------------------------------------------- helpers


def translation(x=0.0, y=0.0, z=0.0) -> np.ndarray:
    t = np.eye(4)
    t[:3, 3] = (x, y, z)
    return t


def pose_matrix(pose: dict) -> np.ndarray:
    """A geometry_msgs/Pose read back as a 4 x 4 matrix."""
    q = pose["orientation"]
    m = np.eye(4)
    m[:3, :3] = Rotation.from_quat([q["x"], q["y"], q["z"], q["w"]]).as_matrix()
    m[:3, 3] = [pose["position"][k] for k in "xyz"]
    return m


def in_units(poses, factor: float) -> np.ndarray:
    out = np.array(poses, dtype=np.float64)
    out[..., :3, 3] *= factor
    return out


def export(tmp_path, document, fmt, *extra, name="export.out") -> Path:
    out = tmp_path / name
    assert main(["-q", "export", str(document), "--format", fmt, "--out", str(out), *extra]) == 0
    return out


def failure(capsys, *argv) -> str:
    """Run the CLI expecting exit 2 and one line on stderr; return that line."""
    assert main(list(argv)) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("o3dgrasp: error: "), err
    return err


def grasps_of(doc: dict, name: str | None = None) -> tuple[dict, list[dict]]:
    entry = next(g for g in doc["grippers"] if g["name"] == (name or doc["selected_gripper"]))
    return entry, entry["grasps"]


def matrices(grasps: list[dict], key: str = "matrix") -> np.ndarray:
    return np.array([g[key] for g in grasps], dtype=np.float64)


# ----------------------------------------------------------------------------- documents


@pytest.fixture(scope="module")
def tool_toml(tmp_path_factory) -> str:
    path = tmp_path_factory.mktemp("tool") / "tool120.toml"
    path.write_text(TOOL_TOML)
    return str(path)


@pytest.fixture(scope="module")
def bracket_doc(tmp_path_factory, tool_toml) -> Path:
    """A real run: a bent bracket (faces in several directions), three grippers."""
    out = tmp_path_factory.mktemp("doc") / "grasps.json"
    argv = [
        "-q",
        "grasp",
        BRACKET,
        "-g",
        SMALL,
        "-g",
        CUPS,
        "-g",
        tool_toml,
        "--pixel-size",
        "2",
        "--max-grasps",
        "12",
        "--out",
        str(out),
    ]
    assert main(argv) == 0
    return out


@pytest.fixture(scope="module")
def random_doc(tmp_path_factory, bracket_doc) -> Path:
    """The bracket's document with random rigid grasp poses and a turned, offset flange.

    Its flange and pre-grasp poses are computed here independently of document.py (with
    np.linalg.inv), and it holds poses at Euler ZYX gimbal lock (B = ±90°).
    """
    rng = np.random.default_rng(7)
    doc = json.loads(bracket_doc.read_text())
    entry, grasps = grasps_of(doc, "tool120")
    flange_from_tcp = translation(5.0, -3.0, 140.0)
    flange_from_tcp[:3, :3] = Rotation.from_euler("xyz", [90, 0, 30], degrees=True).as_matrix()
    entry["flange_from_tcp"] = flange_from_tcp.tolist()
    d = entry["approach_distance"]
    rotations = Rotation.random(len(grasps), random_state=rng).as_matrix()
    rotations[0] = Rotation.from_euler("ZYX", [40, 90, 10], degrees=True).as_matrix()
    rotations[1] = Rotation.from_euler("ZYX", [-70, -90, 0], degrees=True).as_matrix()
    for g, r in zip(grasps, rotations, strict=True):
        m = np.eye(4)
        m[:3, :3] = r
        m[:3, 3] = rng.uniform(-300, 300, 3)
        g["matrix"] = m.tolist()
        g["object_from_flange"] = (m @ np.linalg.inv(flange_from_tcp)).tolist()
        g["pre_grasp"] = (m @ translation(z=-d)).tolist()
    path = tmp_path_factory.mktemp("random") / "random.json"
    path.write_text(json.dumps(doc))
    return path


# ----------------------------------------------------------------------------- the flange


def test_a_tool_length_puts_the_flange_behind_the_tcp(bracket_doc):
    doc = json.loads(bracket_doc.read_text())
    entry, grasps = grasps_of(doc, "tool120")
    assert grasps, "the tool gripper finds grasps on the bracket"
    assert entry["flange_from_tcp"] == translation(z=120.0).tolist()
    assert entry["approach_distance"] == 30.0 and entry["retreat_distance"] == 80.0
    for g in grasps:
        position, approach = np.array(g["position"]), np.array(g["approach"])
        flange, pre = np.array(g["object_from_flange"]), np.array(g["pre_grasp"])
        # same orientation; the flange 120 mm behind the contact, away from the part
        np.testing.assert_allclose(flange[:3, :3], np.array(g["matrix"])[:3, :3], atol=1e-9)
        np.testing.assert_allclose(flange[:3, 3], position - 120.0 * approach, atol=1e-8)
        np.testing.assert_allclose(pre[:3, :3], np.array(g["matrix"])[:3, :3], atol=1e-9)
        np.testing.assert_allclose(pre[:3, 3], position - 30.0 * approach, atol=1e-8)


def test_the_default_flange_is_the_tcp_and_the_default_moves_50_mm(bracket_doc):
    doc = json.loads(bracket_doc.read_text())
    entry, grasps = grasps_of(doc, "pad_small")
    assert entry["flange_from_tcp"] == np.eye(4).tolist()
    assert entry["approach_distance"] == 50.0 == entry["retreat_distance"]
    tcp = matrices(grasps)
    np.testing.assert_array_equal(matrices(grasps, "object_from_flange"), tcp)
    np.testing.assert_allclose(
        matrices(grasps, "pre_grasp")[:, :3, 3], tcp[:, :3, 3] - 50.0 * tcp[:, :3, 2], atol=1e-8
    )


def test_flange_and_distances_are_in_the_files_units(tmp_path, tool_toml):
    """A part in metres: the same tool is 0.12 m long, the approach 0.03 m."""
    v, t = shapes.plate_with_holes()
    part = write_mesh(tmp_path / "plate_m.stl", np.asarray(v) / 1000.0, t)
    out = tmp_path / "grasps.json"
    argv = [
        "-q",
        "grasp",
        part,
        "--units",
        "m",
        "-g",
        tool_toml,
        "--max-grasps",
        "3",
        "--retreat-distance",
        "20",
        "--out",
        str(out),
    ]
    assert main(argv) == 0
    entry, grasps = grasps_of(json.loads(out.read_text()))
    assert entry["flange_from_tcp"] == translation(z=0.12).tolist()
    assert entry["approach_distance"] == 0.03 and entry["retreat_distance"] == 0.02
    for g in grasps:
        position, approach = np.array(g["position"]), np.array(g["approach"])
        np.testing.assert_allclose(
            np.array(g["object_from_flange"])[:3, 3], position - 0.12 * approach, atol=1e-9
        )
        np.testing.assert_allclose(
            np.array(g["pre_grasp"])[:3, 3], position - 0.03 * approach, atol=1e-9
        )


def test_the_distance_options_override_every_gripper(tmp_path, tool_toml):
    out = tmp_path / "grasps.json"
    argv = [
        "-q",
        "grasp",
        PLATE,
        "-g",
        tool_toml,
        "-g",
        SMALL,
        "--max-grasps",
        "2",
        "--approach-distance",
        "12.5",
        "--out",
        str(out),
    ]
    assert main(argv) == 0
    for entry in json.loads(out.read_text())["grippers"]:
        assert entry["approach_distance"] == 12.5
        assert entry["retreat_distance"] == (80.0 if entry["name"] == "tool120" else 50.0)
        for g in entry["grasps"]:
            np.testing.assert_allclose(
                np.array(g["pre_grasp"])[:3, 3],
                np.array(g["position"]) - 12.5 * np.array(g["approach"]),
                atol=1e-8,
            )


def test_a_negative_distance_option_is_one_line(capsys):
    err = failure(capsys, "grasp", PLATE, "-g", SMALL, "--retreat-distance", "-5")
    assert "--retreat-distance" in err and ">= 0" in err


def test_flange_from_tcp_as_a_matrix():
    turned = [
        [0.0, -1.0, 0.0, 10.0],
        [1.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 95.0],
        [0.0, 0.0, 0.0, 1.0],
    ]
    g = gripper_from_dict({**PAD, "flange_from_tcp": turned})
    np.testing.assert_array_equal(g.flange_from_tcp, turned)
    # rounded decimals (cos 45° = 0.7071068) pass and become an exact rotation
    c = 0.7071068
    rounded = [[c, -c, 0, 0], [c, c, 0, 0], [0, 0, 1, 50], [0, 0, 0, 1]]
    r = gripper_from_dict({**PAD, "flange_from_tcp": rounded}).flange_from_tcp[:3, :3]
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-15)
    np.testing.assert_allclose(r, np.array(rounded)[:3, :3], atol=1e-6)
    g = gripper_from_dict({**PAD, "tool_length": 75.0, "approach_distance": 0.0})
    np.testing.assert_array_equal(g.flange_from_tcp, translation(z=75.0))
    assert g.approach_distance_mm == 0.0 and g.retreat_distance_mm == 50.0


@pytest.mark.parametrize(
    ("keys", "match"),
    [
        ({"flange_from_tcp": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}, "4 x 4"),
        ({"flange_from_tcp": "identity"}, "4 x 4"),
        (
            {"flange_from_tcp": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1]]},
            r"\[0, 0, 0, 1\]",
        ),
        (
            {"flange_from_tcp": [[1, 0, 0, 0], [0, 2, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]},
            "orthonormal",
        ),
        (
            {"flange_from_tcp": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, -1, 0], [0, 0, 0, 1]]},
            "reflection",
        ),
        (
            {"flange_from_tcp": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, "x"], [0, 0, 0, 1]]},
            "flange_from_tcp row 3",
        ),
        ({"tool_length": 10.0, "flange_from_tcp": np.eye(4).tolist()}, "not both"),
        ({"tool_length": -10.0}, "`tool_length` must be finite and >= 0"),
        ({"approach_distance": -1.0}, "`approach_distance` must be finite and >= 0"),
        ({"retreat_distance": "far"}, "`retreat_distance` must be a number"),
    ],
)
def test_bad_flange_and_distances_are_one_line(keys, match):
    with pytest.raises(InvalidInputError, match=match) as info:
        gripper_from_dict({**PAD, **keys}, path="g.toml")
    assert str(info.value).startswith("g.toml: ") and "\n" not in str(info.value)


# ----------------------------------------------------------------------------- the exports


#: The header each --ros writes (ROS 2's std_msgs/Header, ROS 1's with its seq).
HEADERS = {
    1: {"seq": 0, "stamp": {"secs": 0, "nsecs": 0}},
    2: {"stamp": {"sec": 0, "nanosec": 0}},
}


@pytest.mark.parametrize("fixture", ["bracket_doc", "random_doc"])
@pytest.mark.parametrize("ros", [1, 2])
def test_ros_posearray_round_trip(tmp_path, request, fixture, ros):
    document = request.getfixturevalue(fixture)
    doc = json.loads(document.read_text())
    for entry in doc["grippers"]:
        out = export(
            tmp_path,
            document,
            "ros-posearray",
            "--ros",
            str(ros),
            "--gripper",
            entry["name"],
            "--frame",
            "part_frame",
        )
        msg = yaml.safe_load(out.read_text())
        assert msg["header"] == {**HEADERS[ros], "frame_id": "part_frame"}
        assert list(msg["header"]) == [*HEADERS[ros], "frame_id"]
        expected = in_units(matrices(entry["grasps"]), 0.001)
        rebuilt = np.array([pose_matrix(p) for p in msg["poses"]]).reshape(-1, 4, 4)
        assert len(rebuilt) == len(entry["grasps"])
        np.testing.assert_allclose(rebuilt, expected, rtol=0, atol=1e-9)
        for p in msg["poses"]:
            assert p["orientation"]["w"] >= 0


def test_ros_posearray_defaults_to_the_selected_gripper_in_metres(tmp_path, bracket_doc):
    doc = json.loads(bracket_doc.read_text())
    out = export(tmp_path, bracket_doc, "ros-posearray")
    msg = yaml.safe_load(out.read_text())
    _, grasps = grasps_of(doc)
    assert msg["header"]["frame_id"] == "object"
    np.testing.assert_allclose(
        [[p["position"][k] for k in "xyz"] for p in msg["poses"]],
        np.array([g["position"] for g in grasps]) / 1000.0,
        rtol=0,
        atol=1e-9,
    )


@pytest.mark.parametrize("fixture", ["bracket_doc", "random_doc"])
@pytest.mark.parametrize("ros", [1, 2])
def test_moveit_grasps_round_trip(tmp_path, request, fixture, ros):
    document = request.getfixturevalue(fixture)
    doc = json.loads(document.read_text())
    entry, grasps = grasps_of(doc, "tool120")
    out = export(
        tmp_path,
        document,
        "moveit-grasps",
        "--gripper",
        "tool120",
        "--frame",
        "world",
        "--flange-link",
        "ur_tool0",
        "--ros",
        str(ros),
    )
    messages = yaml.safe_load(out.read_text())
    assert [m["id"] for m in messages] == [f"tool120/{g['rank']}" for g in grasps]
    flange_from_tcp = in_units(entry["flange_from_tcp"], 0.001)
    for m, g in zip(messages, grasps, strict=True):
        assert m["grasp_quality"] == g["score"]
        assert m["grasp_pose"]["header"] == {**HEADERS[ros], "frame_id": "world"}
        for posture in ("pre_grasp_posture", "grasp_posture"):
            assert m[posture]["joint_names"] == [] and m[posture]["points"] == []
            assert m[posture]["header"] == {**HEADERS[ros], "frame_id": ""}
        assert m["max_contact_force"] == 0.0 and m["allowed_touch_objects"] == []
        # grasp_pose is the flange (the end effector's parent link)
        flange = pose_matrix(m["grasp_pose"]["pose"])
        np.testing.assert_allclose(
            flange, in_units(g["object_from_flange"], 0.001), rtol=0, atol=1e-9
        )
        np.testing.assert_allclose(
            flange @ flange_from_tcp, in_units(g["matrix"], 0.001), rtol=0, atol=1e-9
        )
        # the approach in the flange link's frame; backing off along it gives pre_grasp
        approach, retreat = m["pre_grasp_approach"], m["post_grasp_retreat"]
        for move, distance in (
            (approach, entry["approach_distance"]),
            (retreat, entry["retreat_distance"]),
        ):
            assert move["direction"]["header"] == {**HEADERS[ros], "frame_id": "ur_tool0"}
            # MoveIt 1's ApproachAndTranslateStage searches at most desired_distance and
            # accepts a path longer than min_distance: equal distances reject every grasp
            assert move["desired_distance"] == distance / 1000.0
            assert 0 < move["min_distance"] < move["desired_distance"]
            assert move["min_distance"] == pytest.approx(0.5 * move["desired_distance"])
        a = np.array([approach["direction"]["vector"][k] for k in "xyz"])
        r = np.array([retreat["direction"]["vector"][k] for k in "xyz"])
        np.testing.assert_allclose(a, flange_from_tcp[:3, 2], atol=1e-12)
        np.testing.assert_allclose(r, -a, atol=1e-12)
        pre_flange = flange @ translation(*(-approach["desired_distance"] * a))
        np.testing.assert_allclose(
            pre_flange @ flange_from_tcp, in_units(g["pre_grasp"], 0.001), rtol=0, atol=1e-9
        )
        # the retreat moves the TCP back out along -approach (in the object frame)
        after = flange @ translation(*(retreat["desired_distance"] * r)) @ flange_from_tcp
        tcp = in_units(g["matrix"], 0.001)
        np.testing.assert_allclose(after[:3, 3], tcp[:3, 3] - 0.08 * tcp[:3, 2], rtol=0, atol=1e-9)


def test_moveit_with_a_straight_tool_approaches_along_flange_z(tmp_path, bracket_doc):
    messages = yaml.safe_load(
        export(tmp_path, bracket_doc, "moveit-grasps", "--gripper", "tool120").read_text()
    )
    m = messages[0]
    assert m["pre_grasp_approach"]["direction"]["vector"] == {"x": 0.0, "y": 0.0, "z": 1.0}
    assert m["post_grasp_retreat"]["direction"]["vector"] == {"x": 0.0, "y": 0.0, "z": -1.0}
    assert m["pre_grasp_approach"]["direction"]["header"]["frame_id"] == "tool0"
    assert m["pre_grasp_approach"]["desired_distance"] == 0.03
    assert "&id" not in (tmp_path / "export.out").read_text()  # no YAML aliases


@pytest.mark.parametrize("fixture", ["bracket_doc", "random_doc"])
def test_graspgen_round_trip(tmp_path, request, fixture):
    document = request.getfixturevalue(fixture)
    doc = json.loads(document.read_text())
    _entry, grasps = grasps_of(doc, "tool120")
    data = json.loads(export(tmp_path, document, "graspgen", "-g", "tool120").read_text())
    assert data["object"] == {"file": doc["part"]["path"], "scale": 0.001}
    assert data["gripper"]["name"] == "tool120" and data["gripper"]["standoff_distance"] == 0.0
    g = data["grasps"]
    transforms = np.array(g["transforms"])
    assert transforms.shape == (len(grasps), 4, 4)
    half_turn_y = np.diag([-1.0, 1.0, -1.0, 1.0])
    tcp = in_units(matrices(grasps), 0.001)
    np.testing.assert_allclose(transforms @ half_turn_y, tcp, rtol=0, atol=1e-9)
    np.testing.assert_allclose(g["suction_points"], tcp[:, :3, 3], rtol=0, atol=1e-9)
    # GraspGen's approach vector is the surface normal, out of the part
    np.testing.assert_allclose(g["approach_vectors"], -tcp[:, :3, 2], rtol=0, atol=1e-9)
    weights = sum(doc["settings"]["weights"].values())
    np.testing.assert_allclose(g["score"], [x["score"] / weights for x in grasps], rtol=1e-12)
    assert all(0 <= s <= 1 for s in g["score"])
    assert g["object_in_gripper"] == [x["holds"] is True for x in grasps]
    assert len(g["is_sealed"]) == len(grasps)


@pytest.mark.parametrize("fmt", ["ros-posearray", "moveit-grasps", "graspgen"])
def test_the_metre_formats_refuse_mm(tmp_path, capsys, bracket_doc, fmt):
    out = tmp_path / "out"
    err = failure(capsys, "export", str(bracket_doc), "-f", fmt, "--units", "mm", "-o", str(out))
    assert f"--units mm: {fmt} is read in metres only" in err and not out.exists()


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (["-f", "ros-posearray", "--frame", "/world"], "--frame /world: ROS 2 frame ids"),
        (["-f", "moveit-grasps", "--flange-link", "/tool0"], "--flange-link /tool0: ROS 2"),
        (["-f", "csv", "--ros", "1"], "--ros applies to --format ros-posearray or moveit-grasps"),
        (["-f", "graspgen", "--ros", "2"], "--ros applies to"),
        (["-f", "ros-posearray", "--decimals", "3"], "--decimals applies to --format csv"),
        (["-f", "csv", "--decimals", "13"], "--decimals must be an integer from 0 to 12"),
        (["-f", "csv", "--max-grasps", "0"], "--max-grasps must be an integer >= 1"),
    ],
)
def test_ros_names_and_format_options_are_checked(tmp_path, capsys, bracket_doc, extra, match):
    out = tmp_path / "out"
    err = failure(capsys, "export", str(bracket_doc), "-o", str(out), *extra)
    assert match in err and not out.exists()


def test_csv_keeps_mm_and_other_frames(tmp_path, bracket_doc):
    text = export(tmp_path, bracket_doc, "csv", "--units", "mm").read_text()
    assert text.startswith("rank,gripper,score,holds,x_mm,y_mm,z_mm,")
    out = export(tmp_path, bracket_doc, "ros-posearray", "--frame", "obj", name="p.yaml")
    assert yaml.safe_load(out.read_text())["header"]["frame_id"] == "obj"


def test_a_large_ros_file_warns_and_max_grasps_keeps_the_best(tmp_path, capsys, random_doc):
    doc = json.loads(random_doc.read_text())
    _, grasps = grasps_of(doc, "tool120")
    grasps[:] = [dict(grasps[k % len(grasps)], rank=k + 1) for k in range(1500)]
    many = tmp_path / "many.json"
    many.write_text(json.dumps(doc))
    out = tmp_path / "big.yaml"
    assert main(["export", str(many), "-f", "ros-posearray", "-g", "tool120", "-o", str(out)]) == 0
    err = capsys.readouterr().err
    assert out.stat().st_size > 128 * 1024
    assert err.count("\n") == 1 and err.startswith("o3dgrasp: warning: ")
    n = int(re.search(r"--max-grasps (\d+)", err).group(1))
    small = tmp_path / "small.yaml"
    assert (
        main(
            [
                "-q",
                "export",
                str(many),
                "-f",
                "ros-posearray",
                "-g",
                "tool120",
                "-o",
                str(small),
                "--max-grasps",
                str(n),
            ]
        )
        == 0
    )
    assert small.stat().st_size <= 128 * 1024 and capsys.readouterr().err == ""
    assert len(yaml.safe_load(small.read_text())["poses"]) == n


def _csv_matrices(rows: list[dict], rotation: str, unit: str) -> np.ndarray:
    """Rebuild the TCP poses of a CSV export with scipy, whatever its rotation columns."""
    out = []
    for row in rows:
        m = np.eye(4)
        m[:3, 3] = [float(row[f"{k}_{unit}"]) for k in "xyz"]
        if rotation.startswith("quat"):
            q = [float(row[k]) for k in ("qx", "qy", "qz", "qw")]
            r = Rotation.from_quat(q)
        elif rotation == "rotvec":
            r = Rotation.from_rotvec([float(row[k]) for k in ("rx_rad", "ry_rad", "rz_rad")])
        else:
            abc = [float(row[k]) for k in ("a_deg", "b_deg", "c_deg")]
            r = Rotation.from_euler("ZYX", abc, degrees=True)
        m[:3, :3] = r.as_matrix()
        out.append(m)
    return np.array(out).reshape(-1, 4, 4)


@pytest.mark.parametrize("fixture", ["bracket_doc", "random_doc"])
@pytest.mark.parametrize("rotation", ["quat-xyzw", "quat-wxyz", "rotvec", "euler-zyx-deg"])
@pytest.mark.parametrize("units", ["m", "mm"])
def test_csv_round_trip(tmp_path, request, fixture, rotation, units):
    document = request.getfixturevalue(fixture)
    doc = json.loads(document.read_text())
    _entry, grasps = grasps_of(doc, "tool120")
    out = export(
        tmp_path, document, "csv", "--rotation", rotation, "--units", units, "-g", "tool120"
    )
    text = out.read_text()
    header = text.splitlines()[0].split(",")
    rot = {
        "quat-xyzw": ["qx", "qy", "qz", "qw"],
        "quat-wxyz": ["qw", "qx", "qy", "qz"],
        "rotvec": ["rx_rad", "ry_rad", "rz_rad"],
        "euler-zyx-deg": ["a_deg", "b_deg", "c_deg"],
    }
    assert header == [
        "rank",
        "gripper",
        "score",
        "holds",
        f"x_{units}",
        f"y_{units}",
        f"z_{units}",
        *rot[rotation],
    ]
    rows = list(csv.DictReader(io.StringIO(text)))
    assert [int(r["rank"]) for r in rows] == [g["rank"] for g in grasps]
    assert {r["gripper"] for r in rows} == {"tool120"}
    places = 6 if units == "m" else 4
    for r in rows:  # fixed-point, never an exponent
        for key in header[4:7]:
            assert re.fullmatch(rf"-?\d+\.\d{{{places}}}", r[key]), r[key]
        for key in (*header[7:], "score"):
            assert re.fullmatch(r"-?\d+\.\d{1,6}", r[key]), r[key]
    np.testing.assert_allclose(
        [float(r["score"]) for r in rows], [g["score"] for g in grasps], rtol=0, atol=0.5e-6
    )
    assert [r["holds"] for r in rows] == [
        "" if g["holds"] is None else str(g["holds"]).lower() for g in grasps
    ]
    expected = in_units(matrices(grasps), 0.001 if units == "m" else 1.0)
    rebuilt = _csv_matrices(rows, rotation, units)
    half = 0.5 * 10.0**-places  # half a unit in the last place
    np.testing.assert_allclose(rebuilt[:, :3, 3], expected[:, :3, 3], rtol=0, atol=half + 1e-12)
    np.testing.assert_allclose(rebuilt[:, :3, :3], expected[:, :3, :3], rtol=0, atol=5e-6)


def test_csv_rotation_columns_against_known_angles(tmp_path, bracket_doc):
    """A grasp turned by Rz(30°)·Ry(20°)·Rx(10°), built by hand, gives A B C = 30 20 10."""

    def rot(axis: int, deg: float) -> np.ndarray:
        c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
        i, j = [k for k in range(3) if k != axis]
        m = np.eye(3)
        m[i, i] = m[j, j] = c
        m[i, j], m[j, i] = (-s, s) if axis != 1 else (s, -s)
        return m

    r = rot(2, 30.0) @ rot(1, 20.0) @ rot(0, 10.0)
    doc = json.loads(bracket_doc.read_text())
    _, grasps = grasps_of(doc)
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = r, (1.0, 2.0, 3.0)
    grasps[:] = [{**grasps[0], "matrix": pose.tolist()}]
    path = tmp_path / "one.json"
    path.write_text(json.dumps(doc))

    def row(rotation):
        out = export(tmp_path, path, "csv", "--rotation", rotation, "--units", "mm")
        return next(csv.DictReader(io.StringIO(out.read_text())))

    abc = row("euler-zyx-deg")
    np.testing.assert_allclose(
        [float(abc[k]) for k in ("a_deg", "b_deg", "c_deg")], [30.0, 20.0, 10.0], atol=0.5e-6
    )
    assert [float(abc[k]) for k in ("x_mm", "y_mm", "z_mm")] == [1.0, 2.0, 3.0]
    # rotation vector: the axis times the angle, radians (from the matrix by hand)
    angle = np.arccos((np.trace(r) - 1) / 2)
    axis = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    axis /= 2 * np.sin(angle)
    rv = row("rotvec")
    np.testing.assert_allclose(
        [float(rv[k]) for k in ("rx_rad", "ry_rad", "rz_rad")], angle * axis, atol=0.5e-6
    )
    # quaternion: w = cos(angle / 2), (x, y, z) = sin(angle / 2) axis, both orders
    q = np.array([*(np.sin(angle / 2) * axis), np.cos(angle / 2)])
    xyzw, wxyz = row("quat-xyzw"), row("quat-wxyz")
    np.testing.assert_allclose([float(xyzw[k]) for k in ("qx", "qy", "qz", "qw")], q, atol=0.5e-6)
    assert list(wxyz)[7:] == ["qw", "qx", "qy", "qz"]
    np.testing.assert_allclose(
        [float(wxyz[k]) for k in ("qw", "qx", "qy", "qz")], q[[3, 0, 1, 2]], atol=0.5e-6
    )


@pytest.mark.parametrize("decimals", [0, 3, 9])
def test_csv_decimals_write_every_number_with_n(tmp_path, bracket_doc, decimals):
    default = list(csv.reader(io.StringIO(export(tmp_path, bracket_doc, "csv").read_text())))
    given = export(tmp_path, bracket_doc, "csv", "--decimals", str(decimals), name="d.csv")
    rows = list(csv.reader(io.StringIO(given.read_text())))
    assert rows[0] == default[0]  # the same header
    pattern = rf"-?\d+\.\d{{{decimals}}}" if decimals else r"-?\d+"
    for mine, theirs in zip(rows[1:], default[1:], strict=True):
        for column in (2, *range(4, len(mine))):
            assert re.fullmatch(pattern, mine[column]), mine[column]
            # within half a unit in the last place of the default's value
            assert abs(float(mine[column]) - float(theirs[column])) <= 0.5 * 10.0**-decimals + 1e-6


def test_export_to_standard_output(bracket_doc, capsys):
    assert main(["export", str(bracket_doc), "--format", "csv", "--out", "-"]) == 0
    captured = capsys.readouterr()
    assert captured.out.startswith("rank,gripper,score,holds,x_m,y_m,z_m,qx,qy,qz,qw\n")
    assert "wrote" in captured.err and "standard output" in captured.err


def test_export_says_what_it_wrote(tmp_path, bracket_doc, capsys):
    out = tmp_path / "poses.yaml"
    assert main(["export", str(bracket_doc), "--format", "ros-posearray", "--out", str(out)]) == 0
    doc = json.loads(bracket_doc.read_text())
    _, grasps = grasps_of(doc)
    said = capsys.readouterr().out
    assert f"wrote {len(grasps)} grasps of {doc['selected_gripper']}" in said and str(out) in said


# ----------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    ("content", "match"),
    [
        (None, "no such file"),
        (b"", "the file is empty"),
        (b"{not json", "invalid JSON at line 1, column 2"),
        (b"\xff\xfe\x00", "not UTF-8"),
        (b"[1, 2, 3]", "not a grasps document"),
        (b'{"type": "FeatureCollection", "features": []}', "not a grasps document"),
        (b'{"units": "mm", "selected_gripper": "a", "grippers": []}', "non-empty"),
        (
            b'{"units": "ft", "selected_gripper": "a", "grippers": [{"name": "a", "grasps": []}]}',
            "`units`: unknown units 'ft'",
        ),
    ],
)
def test_bad_documents_are_one_line(tmp_path, capsys, content, match):
    path = tmp_path / "in.json"
    if content is not None:
        path.write_bytes(content)
    out = tmp_path / "out.yaml"
    err = failure(capsys, "export", str(path), "--format", "ros-posearray", "--out", str(out))
    assert match in err and str(path) in err
    assert not out.exists()


def _broken(tmp_path, bracket_doc, change) -> Path:
    doc = json.loads(bracket_doc.read_text())
    change(doc)
    path = tmp_path / "broken.json"
    path.write_text(json.dumps(doc))
    return path


def _set_matrix(doc, value):
    grasps_of(doc)[1][1]["matrix"] = value


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (
            lambda d: _set_matrix(d, [[1, 0, 0], [0, 1, 0], [0, 0, 1]]),
            "grasp 2: `matrix` must be a 4 x 4",
        ),
        (
            lambda d: _set_matrix(d, (2 * np.eye(4)).tolist()),
            "grasp 2: `matrix` must end with the row [0, 0, 0, 1], got [0.0, 0.0, 0.0, 2.0]",
        ),
        (
            lambda d: _set_matrix(d, np.diag([2.0, 2, 2, 1]).tolist()),
            "`matrix` is not a rigid transform: its rotation (the upper left 3 x 3) is off orthonormal",
        ),
        (
            lambda d: _set_matrix(d, np.diag([1.0, 1, -1, 1]).tolist()),
            "is not a rigid transform: its rotation is a reflection",
        ),
        (
            lambda d: _set_matrix(d, [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [1, 0, 0, 1]]),
            "must end with the row [0, 0, 0, 1]",
        ),
        (
            lambda d: _set_matrix(d, np.full((4, 4), np.nan).tolist()),
            "grasp 2: `matrix` is not a rigid transform: it has NaN or infinite entries",
        ),
        (lambda d: grasps_of(d)[1][0].pop("matrix"), "a grasp has no `matrix`"),
        (lambda d: grasps_of(d)[1][0].pop("pre_grasp"), "has no `pre_grasp` (the others do)"),
        (lambda d: grasps_of(d)[1][0].update(holds="yes"), "`holds` must be true, false or null"),
        (lambda d: d.update(selected_gripper="nobody"), "`selected_gripper` 'nobody'"),
    ],
)
def test_bad_grasps_are_one_line(tmp_path, capsys, bracket_doc, change, match):
    path = _broken(tmp_path, bracket_doc, change)
    err = failure(capsys, "export", str(path), "-f", "csv", "-o", str(tmp_path / "out.csv"))
    assert match in err, err
    assert "gripper" in err or "selected" in err


def test_an_unknown_gripper_lists_the_known_ones(tmp_path, capsys, bracket_doc):
    err = failure(
        capsys,
        "export",
        str(bracket_doc),
        "-f",
        "csv",
        "-o",
        str(tmp_path / "o.csv"),
        "--gripper",
        "nope",
    )
    assert "no gripper named 'nope'" in err and "tool120" in err and "pad_small" in err


def test_an_older_document_exports_tcp_poses_but_not_for_moveit(tmp_path, capsys, bracket_doc):
    def strip(doc):
        for entry in doc["grippers"]:
            for key in ("flange_from_tcp", "approach_distance", "retreat_distance"):
                entry.pop(key)
            for g in entry["grasps"]:
                g.pop("object_from_flange")
                g.pop("pre_grasp")

    path = _broken(tmp_path, bracket_doc, strip)
    export(tmp_path, path, "ros-posearray")
    export(tmp_path, path, "graspgen")
    err = failure(capsys, "export", str(path), "-f", "moveit-grasps", "-o", str(tmp_path / "m"))
    assert "object_from_flange" in err and "run `o3dgrasp grasp` again" in err


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (["-f", "ros-posearray", "--rotation", "rotvec"], "--rotation applies to --format csv"),
        (["-f", "csv", "--flange-link", "tool0"], "--flange-link applies to --format moveit"),
        (["-f", "ros-posearray", "--frame", " "], "--frame must name a frame"),
    ],
)
def test_options_that_do_not_apply_are_one_line(tmp_path, capsys, bracket_doc, extra, match):
    err = failure(capsys, "export", str(bracket_doc), "-o", str(tmp_path / "o"), *extra)
    assert match in err


def test_the_export_never_overwrites_its_input(tmp_path, capsys, bracket_doc):
    path = tmp_path / "grasps.json"
    path.write_bytes(bracket_doc.read_bytes())
    err = failure(capsys, "export", str(path), "-f", "csv", "-o", str(path))
    assert "would overwrite the input" in err
    assert path.read_bytes() == bracket_doc.read_bytes()


def test_a_gripper_without_grasps_exports_empty_lists(tmp_path, bracket_doc):
    path = _broken(tmp_path, bracket_doc, lambda d: grasps_of(d)[0].update(grasps=[]))
    assert yaml.safe_load(export(tmp_path, path, "ros-posearray").read_text())["poses"] == []
    assert yaml.safe_load(export(tmp_path, path, "moveit-grasps").read_text()) == []
    # GraspGen's documented loading, np.array(transforms)[np.array(object_in_gripper)],
    # fails on empty lists: such a gripper is refused
    out = tmp_path / "g.json"
    assert main(["-q", "export", str(path), "-f", "graspgen", "-o", str(out)]) == 2
    assert not out.exists()
    assert export(tmp_path, path, "csv").read_text().count("\n") == 1


def test_suctionnet_rows_are_the_free_grasps_in_pick_order(tmp_path):
    """`export --format suctionnet` of a `pick --model-free` document: one row per free grasp
    in pick order, [score, -approach, TCP] in metres (or mm), `arr_0` in a .npz, the
    scores strictly decreasing in (0, 1]."""
    import json

    from o3dgrasp.testing import parts, sheet_bins
    from o3dgrasp.testing.bins import PlacedPart

    v, t = parts.narrow_strip(size_xy=(120.0, 80.0), thickness_mm=2.0)
    pose = np.eye(4)
    pose[:3, 3] = (165.0, 125.0, 0.0)
    scan = sheet_bins.pinhole_scan([PlacedPart("a", "plate", v, t, pose)],
                                   sensor_mm=(225.0, 165.0, 1000.0), spacing_mm=1.5, seed=0)  # fmt: skip
    np.save(tmp_path / "scan.npy", scan)
    (tmp_path / "pad.toml").write_text(
        'name = "pad"\nkind = "vacuum"\ncompliance = 1.0\nvacuum_kpa = 60.0\n'
        '[[pads]]\nshape = "circle"\ndiameter = 20.0\nx = 0.0\ny = 0.0\n', encoding="utf-8"
    )
    picks = tmp_path / "picks.json"
    r = run_cli("pick", "--scene", str(tmp_path / "scan.npy"), "--model-free", "-g",
                str(tmp_path / "pad.toml"), "--bin", "0,0,0,450,330,150", "--sensor",
                "225,165,1000", "--thickness", "2", "--out", str(picks))  # fmt: skip
    assert r.returncode == 0, r.stderr
    doc = json.loads(picks.read_text())
    free = [g for ident in doc["order"] for i in doc["instances"] if i["id"] == ident for g in i["free"]]
    assert len(free) >= 2
    for suffix, units, scale in ((".npz", "m", 1e-3), (".npy", "mm", 1.0)):
        out = tmp_path / f"rows{suffix}"
        r = run_cli("export", str(picks), "--format", "suctionnet", "--units", units, "--out", str(out))
        assert r.returncode == 0, r.stderr
        rows = np.load(out)["arr_0"] if suffix == ".npz" else np.load(out)
        assert rows.dtype == np.float32 and rows.shape == (len(free), 7)
        m = np.array([g["world_from_tcp"] for g in free])
        assert np.abs(rows[:, 4:7] - m[:, :3, 3] * scale).max() <= 0.01 * scale
        assert np.abs(rows[:, 1:4] + m[:, :3, 2]).max() < 1e-6
        assert np.all(np.diff(rows[:, 0]) < 0) and rows[0, 0] == 1.0 and rows[-1, 0] > 0
    r = run_cli("export", str(picks), "--format", "suctionnet", "--out", str(tmp_path / "rows.csv"))
    assert r.returncode == 2 and ".npy" in r.stderr
    r = run_cli("export", str(picks), "--format", "suctionnet", "--gripper", "nope",
                "--out", str(tmp_path / "x.npy"))  # fmt: skip
    assert r.returncode == 2 and "no free grasp of gripper 'nope'" in r.stderr
