"""Shared test helpers: parts built in the test, with known answers."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from o3dgrasp._open3d import import_open3d
from o3dgrasp.gripper import Gripper, Pad
from o3dgrasp.part import make_part
from o3dgrasp.testing import shapes

# Our runs never talk to Rerun's usage-data service (the SDK's viewer/CLI honour CI).
os.environ.setdefault("CI", "1")

#: The checkout under test.  Tests build every path to its files from here, never from the
#: working directory (the fixtures below run each test in a temporary folder).
ROOT = Path(__file__).resolve().parents[1]
# Child processes (``python -m o3dgrasp``, ``python -c``, Dask workers) import this checkout's
# package too, whatever their working directory and whichever checkout is installed.
os.environ["PYTHONPATH"] = os.pathsep.join(
    p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p
)


@pytest.fixture(scope="session", autouse=True)
def _session_in_a_temporary_folder(tmp_path_factory):
    """Session and module fixtures run in a temporary folder, not where pytest started."""
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(tmp_path_factory.mktemp("cwd"))
        yield


@pytest.fixture(autouse=True)
def _in_a_temporary_folder(tmp_path, monkeypatch):
    """Each test runs in its own temporary folder: a path relative to the working directory
    (a sample, a tool, an output) fails here instead of depending on where pytest started."""
    monkeypatch.chdir(tmp_path)


def run_cli(*argv, cwd=None, timeout_s: float = 300) -> subprocess.CompletedProcess:
    """``python -m o3dgrasp ARGV`` in a child process: its exit code, stdout and stderr as text."""
    return subprocess.run(
        [sys.executable, "-m", "o3dgrasp", *map(str, argv)],
        check=False,
        capture_output=True,
        text=True,
        timeout=timeout_s,
        cwd=cwd,
    )


def write_mesh(path, vertices, triangles) -> str:
    """Write a mesh with Open3D (format from the suffix) and return the path as str."""
    o3d = import_open3d()
    path = str(path)
    if path.lower().endswith((".glb", ".gltf")):
        mesh = o3d.t.geometry.TriangleMesh()
        mesh.vertex.positions = o3d.core.Tensor(np.asarray(vertices, np.float32))
        mesh.triangle.indices = o3d.core.Tensor(np.asarray(triangles, np.int64))
        ok = o3d.t.io.write_triangle_mesh(path, mesh)
    else:
        mesh = o3d.geometry.TriangleMesh(
            o3d.utility.Vector3dVector(np.asarray(vertices, np.float64)),
            o3d.utility.Vector3iVector(np.asarray(triangles, np.int32)),
        )
        mesh.compute_triangle_normals()
        ok = o3d.io.write_triangle_mesh(path, mesh)
    assert ok, path
    return path


def circle_gripper(
    diameter_mm: float, *, compliance_mm: float = 1.0, name: str | None = None
) -> Gripper:
    return Gripper(
        name or f"pad{diameter_mm:g}",
        "vacuum",
        compliance_mm,
        (Pad("circle", 0.0, 0.0, diameter_mm=diameter_mm),),
    )


def plate_part(**kwargs):
    return make_part(*shapes.plate_with_holes(**kwargs), path="plate")


@pytest.fixture(scope="session")
def holed_plate():
    """The 300 x 200 x 2 benchmark plate with six asymmetric holes."""
    return plate_part()


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
