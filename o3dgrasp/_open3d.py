"""Import Open3D on machines that lack ``libusb-1.0.so.0``, and keep its console chatter quiet.

Open3D's Linux wheel links ``libusb-1.0.so.0``, which a bare machine lacks. When the
system library is absent, the copy shipped by the ``libusb-package`` wheel is loaded
first (its SONAME is ``libusb-1.0.so.0``), so installing o3dgrasp needs no root.
Open3D is imported only here, and only when geometry is actually processed, so that
``o3dgrasp --help`` stays instant.

``import open3d`` also imports its Plotly viewer (``open3d.visualization.draw_plotly``),
which imports Plotly and Dash: 0.4 s of the 1 s that importing Open3D takes, paid by
every ``grasp``, ``pick`` and batch worker, for functions o3dgrasp never calls.  A
stand-in module is registered under that name first; its three functions load the real
module on their first call, so ``open3d.visualization.draw_plotly(...)`` still works.
"""

from __future__ import annotations

import contextlib
import ctypes
import importlib.util
import os
import sys
import tempfile
from collections.abc import Iterator
from functools import cache
from types import ModuleType

__all__ = ["captured_native_output", "import_open3d"]


@cache
def import_open3d() -> ModuleType:
    """Return the ``open3d`` module, loading a bundled libusb first where needed."""
    try:
        ctypes.CDLL("libusb-1.0.so.0")
    except OSError:
        try:
            import libusb_package
        except ImportError as exc:  # pragma: no cover - depends on the machine
            raise ImportError(
                "open3d needs libusb-1.0.so.0: install the system library "
                "(apt-get install libusb-1.0-0) or `pip install libusb-package`"
            ) from exc
        ctypes.CDLL(str(libusb_package.get_library_path()), mode=ctypes.RTLD_GLOBAL)
    _defer_plotly_viewer()
    import open3d

    open3d.utility.set_verbosity_level(open3d.utility.VerbosityLevel.Error)
    return open3d


_PLOTLY_VIEWER = "open3d.visualization.draw_plotly"
_PLOTLY_FUNCTIONS = ("get_plotly_fig", "draw_plotly", "draw_plotly_server")


def _defer_plotly_viewer() -> None:
    """Register a stand-in for Open3D's Plotly viewer that loads it on first use."""
    if "open3d" in sys.modules or _PLOTLY_VIEWER in sys.modules:
        return
    spec = importlib.util.find_spec("open3d")
    if spec is None or spec.origin is None:
        return  # not installed: `import open3d` gives the usual error
    path = os.path.join(os.path.dirname(spec.origin), "visualization", "draw_plotly.py")
    if not os.path.isfile(path):
        return  # another Open3D layout: import it as it is
    stand_in = ModuleType(_PLOTLY_VIEWER, "Open3D's Plotly viewer, loaded on first use.")
    stand_in.__file__ = path
    loaded: list[ModuleType] = []

    def real() -> ModuleType:
        if not loaded:
            real_spec = importlib.util.spec_from_file_location(_PLOTLY_VIEWER, path)
            module = importlib.util.module_from_spec(real_spec)
            real_spec.loader.exec_module(module)
            sys.modules[_PLOTLY_VIEWER] = module
            loaded.append(module)
        return loaded[0]

    def deferred(name: str):
        def call(*args, **kwargs):
            return getattr(real(), name)(*args, **kwargs)

        call.__name__ = call.__qualname__ = name
        call.__doc__ = f"Open3D's ``{name}``: loads Plotly and Dash on the first call."
        return call

    for name in _PLOTLY_FUNCTIONS:
        setattr(stand_in, name, deferred(name))
    sys.modules[_PLOTLY_VIEWER] = stand_in


@contextlib.contextmanager
def captured_native_output() -> Iterator[list[str]]:
    """Capture what native code writes to file descriptors 1 and 2.

    Open3D's readers never raise: they print ``[Open3D WARNING] …`` on stdout (and RPly
    on stderr) and return an empty mesh.  Inside this context those lines go to a
    temporary file instead of the console; on exit they are appended to the yielded
    list so that callers can turn them into a proper error message.
    """
    lines: list[str] = []
    saved = []
    with tempfile.TemporaryFile(mode="w+b") as sink:
        for fd in (1, 2):
            try:
                saved.append((fd, os.dup(fd)))
            except OSError:  # fd closed: nothing to redirect
                continue
        with contextlib.suppress(Exception):
            import sys

            sys.stdout.flush()
            sys.stderr.flush()
        for fd, _ in saved:
            os.dup2(sink.fileno(), fd)
        try:
            yield lines
        finally:
            for fd, copy in saved:
                os.dup2(copy, fd)
                os.close(copy)
            sink.seek(0)
            text = sink.read().decode("utf-8", "replace")
            lines.extend(line.strip() for line in text.splitlines() if line.strip())
