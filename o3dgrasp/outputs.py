"""A run's outputs put together: the files ``grasp`` and ``batch`` write for one part.

The writers (:mod:`~o3dgrasp.document`, :mod:`~o3dgrasp.figures`,
:mod:`~o3dgrasp.recording`) each make one kind of output from a result; this module says
which of them a part gets and how they are made, once, for the commands and for the
batch workers (which return these bytes for the client to write).  Nothing here writes a
file: callers stage the bytes through :class:`o3dgrasp._files.Outputs`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .results import GraspResult

__all__ = ["INDEX_DPI", "index_view", "recording_bytes", "render_part"]

#: The index page's pictures are thumbnails: drawn at half the report's resolution, they
#: cost a quarter of its time.
INDEX_DPI = 55


def index_view(result: GraspResult) -> str | None:
    """The view a catalogue's index picture shows: the top (+z) when the selected gripper
    has heatmaps there, else its first view with heatmaps; None without any.

    (The recording's default layout has a rule of its own,
    :func:`o3dgrasp.recording.layout.layout_view`: +z if kept, else the largest view.)
    """
    views = [m.view for m in result.selected.heatmaps]
    if not views:
        return None
    return "+z" if "+z" in views else views[0]


def render_part(
    result: GraspResult,
    *,
    picture: bool = True,
    report: bool = False,
    rrd: bool = False,
    rrd_grasps: int = 20,
) -> dict:
    """A part's outputs as bytes: output kind -> bytes (a folder: {name: bytes}).

    ``json``: the grasps document, byte for byte what ``o3dgrasp grasp --out`` writes;
    ``picture`` (with *picture*): the selected gripper's grasps in :func:`index_view`,
    for a catalogue's index; ``report``: :func:`o3dgrasp.figures.report_pngs`; ``rrd``:
    the recording of :func:`o3dgrasp.recording.log_result` (:func:`recording_bytes`).
    """
    from .document import document_bytes

    out: dict = {"json": document_bytes(result)}
    view = index_view(result) if picture else None
    if view is not None:
        from .figures import grasps_png

        out["picture"] = grasps_png(result, result.selected, view, label_up_to=10, dpi=INDEX_DPI)
    if report:
        from .figures import report_pngs

        out["report"] = report_pngs(result)
    if rrd:
        out["rrd"] = recording_bytes(result, detailed_grasps=rrd_grasps)
    return out


def recording_bytes(result: GraspResult, *, detailed_grasps: int) -> bytes:
    """The result's recording as bytes (written into a temporary folder and read back)."""
    import tempfile
    from pathlib import Path

    from ._files import Outputs
    from .recording import log_result, open_recording

    with tempfile.TemporaryDirectory(prefix="o3dgrasp-rrd-") as tmp, Outputs() as outputs:
        target = outputs.file(Path(tmp) / "part.rrd", "--rrd")
        with open_recording(outputs, target) as rec:
            log_result(result, rec, detailed_grasps=detailed_grasps)
        outputs.commit()
        return target.read_bytes()
