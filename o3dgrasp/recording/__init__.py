"""Rerun recordings of a run: every stage's arrays, under a stable entity tree.

One module per job:

- :mod:`.scene`: :func:`log_result` logs a finished result onto the ``step`` timeline
  (:data:`STEPS`), one step per pipeline stage;
- :mod:`.pick`: :func:`log_picks` logs a bin check (``o3dgrasp pick``);
- :mod:`.layout`: :func:`default_blueprint`, the layout a recording opens on;
- :mod:`.streams`: :func:`open_recording` makes the stream the CLI's ``--rrd``, ``--spawn``
  and ``--connect`` ask for, :func:`check_viewer_url` checks a viewer's URL;
- :mod:`.readback`: :func:`read_recording` reads a ``.rrd`` file back into numpy arrays
  (tests and tools).

The entity tree is documented in docs/recording.md and is part of the interface.  Every
Rerun call of o3dgrasp lives in this package, and rerun is imported only inside its
functions: importing it imports no rerun, and a run that asks for no recording never does.
The names are loaded lazily, when first used.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .._lazy import lazy_names
from ._names import COLOURS, RAW_HEATMAPS, STEPS

if TYPE_CHECKING:
    from .layout import default_blueprint
    from .pick import log_picks
    from .readback import RecordedEntity, read_recording
    from .scene import log_result
    from .streams import APPLICATION_ID, DEFAULT_VIEWER_URL, check_viewer_url, open_recording

__all__ = [
    "APPLICATION_ID",
    "COLOURS",
    "DEFAULT_VIEWER_URL",
    "RAW_HEATMAPS",
    "STEPS",
    "RecordedEntity",
    "check_viewer_url",
    "default_blueprint",
    "log_picks",
    "log_result",
    "open_recording",
    "read_recording",
]

_WHERE = {
    "log_result": "scene",
    "log_picks": "pick",
    "default_blueprint": "layout",
    "APPLICATION_ID": "streams",
    "DEFAULT_VIEWER_URL": "streams",
    "check_viewer_url": "streams",
    "open_recording": "streams",
    "RecordedEntity": "readback",
    "read_recording": "readback",
}

__getattr__, __dir__ = lazy_names(globals(), _WHERE, __all__)
