"""Import Open3D on machines that lack ``libusb-1.0.so.0``, and keep its console chatter quiet.

Open3D's Linux wheel links ``libusb-1.0.so.0``, which a bare machine lacks. When the
system library is absent, the copy shipped by the ``libusb-package`` wheel is loaded
first (its SONAME is ``libusb-1.0.so.0``), so installing o3dgrasp needs no root.
Open3D is imported only here, and only when geometry is actually processed, so that
``o3dgrasp --help`` stays instant.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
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
    import open3d

    open3d.utility.set_verbosity_level(open3d.utility.VerbosityLevel.Error)
    return open3d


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
