"""Every module imports after a plain ``pip install o3dgrasp`` (no extras)."""

from __future__ import annotations

import subprocess
import sys

import pytest

# Run in a fresh interpreter where the optional mapbox-earcut cannot be imported, as after
# `pip install o3dgrasp` without extras.  ``o3dgrasp.__main__`` is a script (it runs the
# CLI when imported), so it is not imported.
_IMPORT_ALL = """
import importlib, pkgutil, sys
sys.modules["mapbox_earcut"] = None  # import mapbox_earcut -> ImportError
import o3dgrasp
def broken(name):
    print("FAILED", name, "(its package does not import)")
for info in pkgutil.walk_packages(o3dgrasp.__path__, "o3dgrasp.", onerror=broken):
    if info.name == "o3dgrasp.__main__":
        continue
    try:
        importlib.import_module(info.name)
    except Exception as exc:
        print("FAILED", info.name, f"{type(exc).__name__}: {exc}")
    else:
        print("ok", info.name)
"""


def test_every_module_imports_without_the_extras():
    done = subprocess.run(
        [sys.executable, "-c", _IMPORT_ALL], check=False, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    failed = [line for line in lines if not line.startswith("ok ")]
    assert not failed, "\n".join(failed)
    imported = {line.split()[1] for line in lines}
    assert {"o3dgrasp.pipeline", "o3dgrasp.testing.shapes", "o3dgrasp.testing.scans"} <= imported


def test_an_earcut_builder_without_earcut_names_the_install_command(monkeypatch):
    from o3dgrasp.testing import shapes

    monkeypatch.setitem(sys.modules, "mapbox_earcut", None)  # import mapbox_earcut -> ImportError
    with pytest.raises(ImportError, match=r"pip install 'o3dgrasp\[testing\]'"):
        shapes.plate_with_holes()
    _, triangles = shapes.box((1.0, 2.0, 3.0))  # a box needs no triangulation
    assert triangles.shape == (12, 3)


_OPEN3D_VIEWER = """
import sys
from o3dgrasp._open3d import import_open3d
o3d = import_open3d()
print("dash" in sys.modules, "plotly" in sys.modules)
cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector([[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]]))
figure = o3d.visualization.get_plotly_fig([cloud])
print(type(figure).__module__.split(".")[0], [float(x) for x in figure.data[0].x])
"""


def test_open3d_loads_its_plotly_viewer_only_when_it_is_called():
    done = subprocess.run(
        [sys.executable, "-c", _OPEN3D_VIEWER], check=False, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines() == ["False False", "plotly [0.0, 1.0]"]
