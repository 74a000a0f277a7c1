"""Set-up of the local cluster's worker processes (a Dask worker preload).

Ctrl-C in a terminal reaches every process of the command's process group; the client
stops the cluster itself, so its workers ignore the signal instead of each printing a
traceback as they die.

A worker's first part would otherwise begin with about 1.5 s of imports (the pipeline,
Open3D, matplotlib for the index picture); they start in a thread as soon as the worker
process does, while the cluster is still starting and the client reads the catalogue.
:func:`wait_for_imports` lets a part wait for them rather than import the same modules
from a second thread (two threads importing the same packages can deadlock).
"""

from __future__ import annotations

import importlib
import signal
import threading

#: What a part needs, in the order the pipeline reaches them.
_MODULES = (
    "o3dgrasp.part",
    "o3dgrasp.pipeline",
    "o3dgrasp.outputs",
    "o3dgrasp.document.grasps",
    "matplotlib.figure",
    "matplotlib.backends.backend_agg",
)

_imports: threading.Thread | None = None


def dask_setup(worker) -> None:  # the preload protocol passes the worker
    global _imports
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread of the process: nothing to do
        pass
    _imports = threading.Thread(target=_import_modules, name="o3dgrasp-imports", daemon=True)
    _imports.start()


def _import_modules() -> None:
    try:
        for name in _MODULES:
            importlib.import_module(name)
        from .._open3d import import_open3d

        import_open3d()
    except Exception:  # noqa: BLE001, S110 - the part imports them again and reports why
        pass


def wait_for_imports() -> None:
    """Return once the preload's imports are done (at once where there was no preload)."""
    if _imports is not None:
        _imports.join()
