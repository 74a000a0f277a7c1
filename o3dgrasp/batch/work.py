"""The work of one catalogue part, where it runs (a Dask worker, or this process).

:func:`grasp_part` gets the part file's bytes (the worker need not see the client's
disk), writes them to a temporary file of the same name for the loaders, which need a
path, and reads the part as ``o3dgrasp grasp`` does, with the catalogue's path string as
the part's path, so that its JSON document names the catalogue's file.  A file of several
bodies gives one result per body.  Outputs are drawn by the *render* function the caller
passes (the JSON, pictures, a recording: :func:`o3dgrasp.outputs.render_part`); this module knows
none of them.

Heavy modules (Open3D, the pipeline) are imported on a worker's first part and stay
imported, so each worker pays for them once.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import tempfile
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import O3dGraspError
from .catalogue import body_name

if TYPE_CHECKING:
    from ..gripper import Gripper
    from ..part import Part, PartRequest
    from ..results import GraspResult
    from ..settings import Settings

__all__ = ["BodyResult", "PartTask", "Render", "Rendered", "grasp_part", "one_line"]

#: What a render function returns: output kind (``json``, ``picture``, ``report``,
#: ``rrd`` …) -> the file's bytes, or a folder's {file name: bytes}.
Rendered = Mapping[str, "bytes | Mapping[str, bytes]"]
Render = Callable[["GraspResult"], Rendered]

_log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class PartTask:
    """Everything a worker needs for one part file, besides its bytes.

    ``name`` is its outputs' name; ``request`` how the file is read (its ``path`` the
    part's path string as its JSON names it; its ``body`` one body, None: every body;
    its pixel the settings'); ``settings`` the part's own (its mass or density);
    ``min_safety`` the ``--min-safety`` the user gave (None: not given).
    """

    name: str
    grippers: tuple[Gripper, ...]
    settings: Settings
    request: PartRequest
    min_safety: float | None = None

    @property
    def path(self) -> str:
        return self.request.path

    @property
    def body(self) -> str | None:
        body = self.request.body
        return None if body is None else str(body)


@dataclass(frozen=True, slots=True)
class BodyResult:
    """What a worker sends back for one body of a part file.

    ``status`` is ``"ok"`` or ``"failed"`` (then ``error`` says why, in one line);
    ``gripper`` the selected gripper, ``grasps`` its number of grasps, ``best_score`` and
    ``holds`` those of its best grasp (``holds`` None: the part's mass is unknown);
    ``files`` what the render function returned; ``warnings`` what the run logged.
    """

    name: str
    body: str
    status: str
    gripper: str = ""
    grasps: int = 0
    best_score: float | None = None
    holds: bool | None = None
    seconds: float = 0.0
    error: str = ""
    files: Mapping[str, Any] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()


def one_line(exc: BaseException, *, replace: Mapping[str, str] | None = None) -> str:
    """An exception as one line: an o3dgrasp error's message, else ``Type: message``."""
    text = str(exc) if isinstance(exc, O3dGraspError) else f"{type(exc).__name__}: {exc}"
    for old, new in (replace or {}).items():
        text = text.replace(old, new)
    text = " ".join(text.split())
    return text if len(text) <= 500 else text[:497] + "…"


class _Warnings(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.lines: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.lines.append(record.getMessage())


def grasp_part(task: PartTask, data: bytes, render: Render | None = None) -> tuple[BodyResult, ...]:
    """Grasps for every body of one part file (or the one ``task.body`` names).

    Never raises for a bad part: a file that cannot be read is one failed result, a body
    whose run fails is a failed result of that body.
    """
    from ._worker import wait_for_imports

    wait_for_imports()  # a local worker's preload may still be importing
    import o3dgrasp.pipeline  # noqa: F401 - on a worker's first part: imports are not timed

    t0 = time.perf_counter()
    captured = _Warnings()
    logger = logging.getLogger("o3dgrasp")
    logger.addHandler(captured)
    try:
        with tempfile.TemporaryDirectory(prefix="o3dgrasp-part-") as tmp:
            local = Path(tmp) / (Path(task.path).name or "part")
            local.write_bytes(data)
            names = {str(local): task.path, tmp: os.path.dirname(task.path) or "."}
            try:
                bodies = _bodies(local, task)
            except Exception as exc:  # noqa: BLE001 - one bad part must not end the batch
                if not isinstance(exc, O3dGraspError):
                    _log.exception("%s: reading failed", task.path)
                return (
                    BodyResult(
                        task.name,
                        task.body or "",
                        "failed",
                        seconds=time.perf_counter() - t0,
                        error=one_line(exc, replace=names),
                        warnings=_fixed(captured.lines, names),
                    ),
                )
        share = (time.perf_counter() - t0) / len(bodies)
        out = []
        seen = 0  # the reading's warnings go with the first body
        for label, part in bodies:
            t1 = time.perf_counter()
            result = _one_body(part, label, task, render=render, names=names)
            out.append(
                dataclasses.replace(
                    result,
                    seconds=share + time.perf_counter() - t1,
                    warnings=_fixed(captured.lines[seen:], names),
                )
            )
            seen = len(captured.lines)
        return tuple(out)
    finally:
        logger.removeHandler(captured)


def _fixed(lines: list[str], names: Mapping[str, str]) -> tuple[str, ...]:
    out = []
    for line in lines:
        for old, new in names.items():
            line = line.replace(old, new)
        out.append(line)
    return tuple(out)


def _bodies(local: Path, task: PartTask) -> list[tuple[str, Part]]:
    """(label, part) of each body, the part's path set to the catalogue's path string."""
    from ..part import load_bodies, load_part

    request = dataclasses.replace(task.request, path=str(local))
    if task.body is not None:
        parts = [(task.body, load_part(request))]
    else:
        found = load_bodies(dataclasses.replace(request, body=None))
        parts = [(b.label if len(found) > 1 else "", b.part) for b in found]
    return [(label, dataclasses.replace(p, path=task.path)) for label, p in parts]


def _one_body(
    part: Part, label: str, task: PartTask, *, render: Render | None, names: Mapping[str, str]
) -> BodyResult:
    from ..holding import check_mass_for_safety
    from ..pipeline import generate_grasps

    name = body_name(task.name, label) if task.body is None else task.name
    try:
        check_mass_for_safety(part, task.settings, min_safety=task.min_safety)
        result = generate_grasps(part, task.grippers, task.settings)
        files = dict(render(result)) if render is not None else {}
    except Exception as exc:  # noqa: BLE001 - one bad body must not end the batch
        if not isinstance(exc, O3dGraspError):
            _log.exception("%s: failed", task.path)
        return BodyResult(name, label, "failed", error=one_line(exc, replace=names))
    best = result.selected
    first = best.grasps[0] if best.grasps else None
    return BodyResult(
        name,
        label,
        "ok",
        gripper=best.gripper.name,
        grasps=len(best.grasps),
        best_score=None if first is None else round(float(first.score), 6),
        holds=None if first is None or first.holds is None else bool(first.holds),
        files=files,
    )
