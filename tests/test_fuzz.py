"""Hostile files never crash o3dgrasp: every reader, fuzzed, bounded and seeded.

Each case starts from a valid file and is damaged once (random bytes, truncation at a
random offset, flipped bytes, mutated numbers or lines: tools/fuzz.py).  It must end in
exit code 0 or 2, with no traceback, no signal and, on an error, one line naming the
file.  What runs native code (Open3D's STL reader, and the scan pipeline behind every
point-cloud format) is fuzzed in child processes, a few cases per format through the
real command line and more through the STL reader alone; the pure Python readers (OBJ,
PLY, OFF, glTF, PCD, XYZ, PTS, NPY, gripper TOML, measurement CSV), which cannot crash
the process, take many more cases here in the test process.
tools/fuzz.py runs longer campaigns (``--cases N --seed S``); a different seed here is
``O3DGRASP_FUZZ_SEED=7 pytest tests/test_fuzz.py``.
"""

from __future__ import annotations

import importlib.util
import os
import random
import sys
from pathlib import Path

import numpy as np
import pytest

from o3dgrasp.errors import O3dGraspError

ROOT = Path(__file__).resolve().parents[1]
SEED = int(os.environ.get("O3DGRASP_FUZZ_SEED", "1"))
_spec = importlib.util.spec_from_file_location("o3dgrasp_fuzz_tool", ROOT / "tools/fuzz.py")
fuzz = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = fuzz  # its dataclasses look their module up
_spec.loader.exec_module(fuzz)

#: Read by Python and NumPy (or trimesh) only: safe to fuzz inside the test process.
PURE = (
    "obj", "ply_mesh", "ply_mesh_ascii", "off", "glb", "gltf", "ply_cloud", "ply_cloud_ascii",
    "pcd_ascii", "pcd_binary", "pcd_compressed", "xyz", "xyzn", "pts", "npy", "gripper", "csv",
    "poses", "grasps", "manifest_csv", "manifest_toml",
)  # fmt: skip
#: Read by Open3D.  Every point cloud also passes through Open3D after it is read (the
#: scan pipeline), which the command-line cases cover.
NATIVE = ("stl_binary", "stl_ascii")


def test_every_format_is_fuzzed():
    assert set(PURE) | set(NATIVE) == set(fuzz.FORMATS)


@pytest.fixture(scope="module")
def _sources_looked_up_once():
    """The installed sources, looked up once for the module's ~2000 reads rather than once a
    read (each lookup reads the entry points of every installed distribution)."""
    import functools

    import o3dgrasp.sources

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(
            o3dgrasp.sources,
            "installed_sources",
            functools.cache(o3dgrasp.sources.installed_sources),
        )
        yield


@pytest.mark.filterwarnings("error")  # a warning would be one more line on the console
@pytest.mark.parametrize("name", PURE)
@pytest.mark.usefixtures("_sources_looked_up_once")
def test_pure_readers_raise_only_one_line_errors_that_name_the_file(tmp_path, capfd, name):
    kind = fuzz.FORMATS[name].kind
    for case in fuzz.seed_cases(tmp_path / "seeds", [name]):
        fuzz.read_file(kind, case.path, pipeline=False)  # the valid files read
    for case in fuzz.make_cases(tmp_path, [name], 120, seed=SEED):
        try:
            fuzz.read_file(kind, case.path, pipeline=False)
        except O3dGraspError as exc:
            message = str(exc)
            assert "\n" not in message, (case, message)
            assert str(case.path) in message, (case, message)
        # anything else (IndexError, struct.error ...) fails the test with its traceback
    out, err = capfd.readouterr()
    assert out == "" and err == "", "a reader printed on the console"


def _failures(outcomes) -> str:
    return "\n".join(
        f"{o.case.format}/{o.case.mutation} ({o.case.path}): {o.verdict}: {o.detail}"
        for o in outcomes
        if not o.passed
    )


def test_native_readers_never_crash(tmp_path):
    cases = fuzz.seed_cases(tmp_path / "seeds", NATIVE)
    cases += fuzz.make_cases(tmp_path, NATIVE, 100, seed=SEED)
    outcomes = fuzz.run_read_cases(cases, timeout_s=60.0, pipeline=False)
    assert len(outcomes) == len(cases)
    assert not _failures(outcomes), _failures(outcomes)
    unread = [o for o in outcomes if o.case.mutation == "none" and o.verdict != "ok"]
    assert not unread, _failures(unread) or unread


#: Formats whose files meet native code after the Python readers too (Open3D's STL reader,
#: the scan pipeline): two command-line cases each; one for the others.
_TWO_CLI_CASES = NATIVE + ("ply_cloud", "ply_cloud_ascii", "pcd_binary", "xyz", "npy")


#: Formats whose command starts a Dask cluster per case (batch over a manifest): their
#: reader is fuzzed in this process above, the command by tools/fuzz.py's campaigns.
_NO_CLI_CASE = ("manifest_csv", "manifest_toml")


def test_the_command_line_survives_hostile_files_of_every_format(tmp_path):
    cases = []
    for name in (n for n in fuzz.FORMATS if n not in _NO_CLI_CASE):
        n = 2 if name in _TWO_CLI_CASES else 1
        picked = random.Random(f"{SEED}:{name}:cli").sample(list(fuzz.MUTATIONS), n)
        cases += fuzz.make_cases(tmp_path / name, [name], n, seed=SEED, mutations=picked)
    # Forked from a process that has imported the command line: each case still its own
    # process (test_the_reported_obj_that_crashed_gives_one_line runs one from scratch).
    outcomes = fuzz.run_cli_cases(cases, jobs=2, timeout_s=120.0, warm=True)
    assert not _failures(outcomes), _failures(outcomes)


def test_a_forked_case_is_judged_as_a_fresh_process_judges_it(tmp_path):
    # The warm runner against the slow, obviously right one: each case in a fresh
    # `python -m o3dgrasp`: a clean run, a refusal, and a case killed at its time limit.
    cases = fuzz.seed_cases(tmp_path / "ok", ["stl_binary"])[:1]
    cases += fuzz.make_cases(tmp_path / "stl", ["stl_binary"], 1, seed=SEED, mutations=["truncate"])
    warm = fuzz.run_cli_cases(cases, jobs=1, timeout_s=120.0, warm=True)
    cold = [fuzz.run_cli(c, timeout_s=120.0) for c in cases]
    assert [(o.verdict, o.detail) for o in warm] == [(o.verdict, o.detail) for o in cold]
    assert [o.verdict for o in warm] == ["ok", "error"]
    hung = fuzz.run_cli_cases(cases[:1], timeout_s=0.001, warm=True)
    assert hung[0].verdict == "hang"


def test_the_reported_obj_that_crashed_gives_one_line(tmp_path):
    path = tmp_path / "words.obj"
    path.write_bytes(b"garbage line\nv a b c\n")
    case = fuzz.Case(0, "obj", "none", path)
    outcome = fuzz.run_cli(case, timeout_s=120.0)
    assert outcome.verdict == "error", outcome
    assert "words.obj: line 2: expected three numbers for a vertex, got 'a b c'" in outcome.detail


# The Python readers that replaced Open3D's read what Open3D read from valid files.


@pytest.mark.parametrize("suffix", [".ply", ".off", ".obj", ".glb", ".gltf"])
def test_the_python_mesh_readers_read_what_open3d_read(tmp_path, suffix):
    from o3dgrasp._open3d import import_open3d
    from o3dgrasp.sources.mesh import read_mesh
    from o3dgrasp.testing import shapes

    from .conftest import write_mesh

    o3d = import_open3d()
    path = write_mesh(tmp_path / f"plate{suffix}", *shapes.plate_with_holes())
    if suffix in (".obj", ".glb", ".gltf"):  # the tensor reader (Assimp) read these
        mesh = o3d.t.io.read_triangle_mesh(path)
        before = mesh.vertex.positions.numpy()[mesh.triangle.indices.numpy()]
    else:
        mesh = o3d.io.read_triangle_mesh(path, enable_post_processing=False)
        before = np.asarray(mesh.vertices)[np.asarray(mesh.triangles)]
    vertices, triangles = read_mesh(path)
    assert vertices.dtype == np.float64 and triangles.dtype == np.int64
    if suffix == ".obj":  # Assimp's number parser is off by a float32 step here and there
        np.testing.assert_allclose(vertices[triangles], before, rtol=2e-7, atol=0)
    else:
        np.testing.assert_array_equal(vertices[triangles], before)


@pytest.mark.parametrize("kind", ["ascii", "binary", "compressed", "ply", "ply_ascii"])
def test_the_python_cloud_readers_read_what_open3d_read(tmp_path, kind):
    from o3dgrasp._open3d import import_open3d
    from o3dgrasp.sources.pointcloud import read_points

    o3d = import_open3d()
    # A grid: repeated values, so the compressed file holds LZF back references too.
    x, y = np.meshgrid(np.arange(60.0), np.arange(40.0))
    points = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    cloud.normals = o3d.utility.Vector3dVector(np.tile([0.0, 0.0, 1.0], (len(points), 1)))
    path = str(tmp_path / ("scan.ply" if kind.startswith("ply") else "scan.pcd"))
    o3d.io.write_point_cloud(
        path, cloud, write_ascii=kind.endswith("ascii"), compressed=kind == "compressed"
    )
    before = o3d.io.read_point_cloud(path)
    read, normals = read_points(path)
    np.testing.assert_array_equal(read, np.asarray(before.points))
    np.testing.assert_array_equal(normals, np.asarray(before.normals))
