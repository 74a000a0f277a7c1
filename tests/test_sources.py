"""Geometry sources: the entry-point registry, detection by content, plugins and broken plugins."""

from __future__ import annotations

import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from o3dgrasp import InvalidInputError, SourceError, load_part
from o3dgrasp.cli import main
from o3dgrasp.sources import BUILTIN_SOURCES, ENTRY_POINT_GROUP, detect_source, installed_sources
from o3dgrasp.testing import shapes
from o3dgrasp.testing.scans import synthetic_scan, write_cloud

from .conftest import write_mesh

ROOT = Path(__file__).resolve().parents[1]
PLUGIN = ROOT / "samples/plugins/o3dgrasp-csvscan"
SMALL = str(ROOT / "samples/grippers/pad_small.toml")


def install_dist(site: Path, name: str, entry_points: dict[str, str], version: str = "1.0"):
    """Make *site* hold an installed distribution (dist-info) with these source entry points."""
    info = site / f"{name.replace('-', '_')}-{version}.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: {version}\n")
    body = "".join(f"{key} = {value}\n" for key, value in entry_points.items())
    (info / "entry_points.txt").write_text(f"[{ENTRY_POINT_GROUP}]\n{body}")


@pytest.fixture
def site(tmp_path, monkeypatch):
    """A fresh site directory on sys.path (importlib.metadata scans it for dist-infos)."""
    path = tmp_path / "site"
    path.mkdir()
    monkeypatch.syspath_prepend(str(path))
    return path


@pytest.fixture
def csv_plugin(site, monkeypatch):
    """The sample plugin, registered from its own pyproject.toml's entry points."""
    project = tomllib.loads((PLUGIN / "pyproject.toml").read_text())["project"]
    install_dist(site, project["name"], project["entry-points"][ENTRY_POINT_GROUP])
    monkeypatch.syspath_prepend(str(PLUGIN))
    yield
    sys.modules.pop("o3dgrasp_csvscan", None)


def test_builtin_sources_are_registered_as_entry_points():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert project["entry-points"][ENTRY_POINT_GROUP] == BUILTIN_SOURCES
    entries = {e.name: e for e in installed_sources()}
    assert {"mesh", "pointcloud"} <= set(entries)
    assert not entries["mesh"].broken and entries["mesh"].builtin
    assert ".stl" in entries["mesh"].suffixes and ".pcd" in entries["pointcloud"].suffixes


def test_a_ply_with_faces_is_a_mesh_and_one_without_is_a_cloud(tmp_path):
    v, t = shapes.box((10, 10, 2))
    mesh = write_mesh(tmp_path / "part.ply", v, t)
    cloud = write_cloud(tmp_path / "scan.ply", np.random.default_rng(0).uniform(0, 10, (50, 3)))
    assert detect_source(mesh)[0] == "mesh"
    assert detect_source(cloud)[0] == "pointcloud"
    assert detect_source(write_mesh(tmp_path / "part.STL", v, t))[0] == "mesh"
    np.save(tmp_path / "scan.npy", np.zeros((5, 3)))
    assert detect_source(tmp_path / "scan.npy")[0] == "pointcloud"


def test_unsupported_missing_and_directory(tmp_path):
    iges = tmp_path / "part.igs"
    iges.write_text("IGES file")
    with pytest.raises(SourceError, match=r"part.igs: unsupported format '.igs'.*mesh: .stl"):
        load_part(iges)
    with pytest.raises(SourceError, match="no such file"):
        load_part(tmp_path / "missing.xyz")
    with pytest.raises(SourceError, match="not a regular file"):
        load_part(tmp_path)


def test_source_by_name_overrides_detection(tmp_path):
    cloud = write_cloud(tmp_path / "scan.ply", np.random.default_rng(0).uniform(0, 10, (50, 3)))
    with pytest.raises(SourceError, match="the mesh has no triangles"):
        load_part(cloud, source="mesh")
    with pytest.raises(
        InvalidInputError, match=r"unknown source 'nope' \(installed: mesh, pointcloud"
    ):
        load_part(cloud, source="nope")
    with pytest.raises(InvalidInputError, match="the mesh source takes no options"):
        load_part(write_mesh(tmp_path / "b.stl", *shapes.box((5, 5, 5))), options={"x": "1"})


def test_sample_plugin_is_listed_first_and_reads_csv_scans(csv_plugin, tmp_path, capsys):
    entries = installed_sources()
    assert entries[0].name == "csvscan"
    assert not entries[0].broken and entries[0].distribution == "o3dgrasp-csvscan 1.0"
    v, t = shapes.plate_with_holes((80.0, 50.0), holes=((40.0, 25.0, 16.0),))
    points, _ = synthetic_scan(v, t, seed=3)
    csv = tmp_path / "scan.csv"
    csv.write_text("x,y,z\n" + "\n".join(f"{x:.4f},{y:.4f},{z:.4f}" for x, y, z in points))
    part = load_part(csv)
    assert part.seen_from is not None and part.seen_from[2] > 0.99
    lo, hi = part.bbox_mm
    np.testing.assert_allclose(lo[:2], [0, 0], atol=0.6)
    np.testing.assert_allclose(hi[:2], [80, 50], atol=0.6)

    assert main(["sources"]) == 0
    listing = capsys.readouterr().out
    assert listing.index("csvscan") < listing.index("mesh") < listing.index("pointcloud")
    assert "reads .csv; from o3dgrasp-csvscan 1.0" in listing
    assert (
        main(
            [
                "-q",
                "grasp",
                str(csv),
                "-g",
                SMALL,
                "--mass",
                "0.1",
                "--out",
                str(tmp_path / "g.json"),
            ]
        )
        == 0
    )


def test_broken_plugins_are_listed_and_never_break_the_cli(site, tmp_path, capsys, monkeypatch):
    (site / "notasource.py").write_text("class Thing:\n    description = 'no methods'\n")
    (site / "explodes.py").write_text(
        "class Bad:\n"
        "    suffixes = ('.stl',)\n"
        "    def accepts(self, path):\n        raise RuntimeError('sniffing bug')\n"
        "    def load(self, path, options):\n        raise RuntimeError('reader bug')\n"
    )
    install_dist(
        site,
        "site-plugins",
        {
            "ghost": "no_such_module_xyz:Source",
            "thing": "notasource:Thing",
            "explodes": "explodes:Bad",
            "mesh": "explodes:Bad",  # a name o3dgrasp already uses
        },
    )
    entries = {e.name: e for e in installed_sources() if not e.builtin}
    assert entries["ghost"].broken and "ModuleNotFoundError" in entries["ghost"].error
    assert entries["thing"].broken and "not a source" in entries["thing"].error
    assert not entries["explodes"].broken
    meshes = [e for e in installed_sources() if e.name == "mesh"]
    assert [(e.builtin, e.broken) for e in meshes] == [(False, True), (True, False)]
    assert "name already taken by o3dgrasp" in meshes[0].error, "a plugin never shadows a built-in"

    assert main(["sources"]) == 0
    listing = capsys.readouterr().out
    assert "ghost" in listing and "BROKEN" in listing and "No module named" in listing

    # An STL still loads: the broken plugins are skipped and the bad sniffer declines.
    plate = write_mesh(tmp_path / "plate.stl", *shapes.box((40, 30, 2), center=(20, 15, 1)))
    assert load_part(plate).closed
    assert main(["-q", "grasp", plate, "-g", SMALL, "--max-grasps", "1"]) == 0
    capsys.readouterr()

    assert main(["grasp", plate, "-g", SMALL, "--source", "ghost"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("o3dgrasp: error: source 'ghost'") and "broken" in err
    assert "\n" not in err
    assert main(["grasp", plate, "-g", SMALL, "--source", "explodes"]) == 2
    err = capsys.readouterr().err.strip()
    assert "the 'explodes' source failed: RuntimeError: reader bug" in err and "\n" not in err


def test_source_options_from_the_command_line(tmp_path, capsys):
    v, t = shapes.plate_with_holes((60.0, 40.0), holes=())
    points, _ = synthetic_scan(v, t, towards_sensor=(0, 0, -1), seed=1)  # scanned from below
    scan = write_cloud(tmp_path / "below.xyz", points)
    out = tmp_path / "g.json"
    args = [
        "-q",
        "grasp",
        scan,
        "-g",
        SMALL,
        "--mass",
        "0.1",
        "--out",
        str(out),
        "--max-grasps",
        "1",
    ]
    assert main([*args, "--source-option", "sensor=-z"]) == 0
    import json

    grasp = json.loads(out.read_text())["grippers"][0]["grasps"][0]
    assert grasp["approach"][2] > 0.99, "approached from below, where the sensor was"
    assert grasp["position"][2] == pytest.approx(0.0, abs=0.2)
    with pytest.raises(SystemExit):
        main(["grasp", scan, "-g", SMALL, "--source-option", "sensor"])
    assert "expected KEY=VALUE" in capsys.readouterr().err
    assert main(["grasp", scan, "-g", SMALL, "--source-option", "sensr=-z"]) == 2
    assert "unknown point-cloud option 'sensr'" in capsys.readouterr().err


def test_builtins_still_load_when_the_installed_metadata_lacks_them(monkeypatch):
    """A source tree or an install older than the entry points must still read meshes."""
    import importlib.metadata

    monkeypatch.setattr(importlib.metadata, "entry_points", lambda **kw: [])
    entries = installed_sources()
    assert [e.name for e in entries] == ["mesh", "pointcloud", "step"]
    assert all(e.builtin and not e.broken for e in entries)
    assert entries[0].distribution == "o3dgrasp (built in)"


def test_sources_help_imports_nothing_heavy():
    import subprocess

    code = (
        "import sys, contextlib, io\n"
        "from o3dgrasp.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    try: main(['sources', '--help'])\n"
        "    except SystemExit: pass\n"
        "print([m for m in ('open3d', 'scipy', 'cv2', 'numpy') if m in sys.modules])\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
