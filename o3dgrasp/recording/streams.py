"""Recording streams: to a file, a spawned viewer and/or a running viewer (the CLI's
``--rrd``, ``--spawn`` and ``--connect``).

The file is written like every other output of a run, through :class:`o3dgrasp._files.Outputs`:
into a temporary file beside its target, renamed into place by the caller's
``Outputs.commit()`` together with the run's other outputs.
"""

from __future__ import annotations

import contextlib
import socket
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any
from urllib.parse import urlsplit

from ..errors import InvalidInputError, SourceError
from ._names import DEFAULT_VIEWER_URL

if TYPE_CHECKING:
    import rerun as rr

    from .._files import Outputs

__all__ = ["APPLICATION_ID", "DEFAULT_VIEWER_URL", "check_viewer_url", "open_recording"]

APPLICATION_ID = "o3dgrasp"
_VIEWER_PORT = 9876


def check_viewer_url(url: str, *, timeout_s: float = 2.0) -> str:
    """Check that a Rerun viewer listens at *url*; return the URL with its ``/proxy`` path.

    Raises
    ------
    InvalidInputError
        Not a ``rerun+http://HOST:PORT/proxy`` style URL.
    SourceError
        Nothing accepts a connection there (a viewer is started with ``rerun``).
    """
    parts = urlsplit(url)
    try:
        port = parts.port or _VIEWER_PORT
    except ValueError:
        port = None
    if parts.scheme not in ("rerun", "rerun+http", "rerun+https") or not parts.hostname or not port:
        raise InvalidInputError(
            f"{url!r} is not a Rerun viewer URL (expected e.g. {DEFAULT_VIEWER_URL})"
        )
    if parts.path not in ("", "/", "/proxy"):
        raise InvalidInputError(f"{url}: a Rerun viewer URL ends in /proxy")
    try:
        with socket.create_connection((parts.hostname, port), timeout=timeout_s):
            pass
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise SourceError(
            f"{url}: no Rerun viewer answers at {parts.hostname}:{port} ({reason}); "
            "start one with `rerun`"
        ) from None
    return f"{parts.scheme}://{parts.netloc}/proxy"


@contextlib.contextmanager
def open_recording(
    outputs: Outputs | None = None,
    rrd: Path | None = None,
    *,
    spawn: bool = False,
    connect: str | None = None,
    application_id: str = APPLICATION_ID,
) -> Iterator[rr.RecordingStream | None]:
    """A recording stream to a file, a spawned viewer and/or a running viewer.

    With no target it yields None and never imports rerun.  Leaving the block normally
    closes the stream (which writes the file's footer) but does not put the file in place:
    the caller's ``outputs.commit()`` does, with the run's other outputs.  Leaving it by an
    exception closes the stream too, and ``outputs``' discard removes the file.

    Parameters
    ----------
    outputs : o3dgrasp._files.Outputs, optional
        The run's outputs; needed with *rrd*.
    rrd : Path, optional
        Write the recording here: a path *outputs* has checked (``outputs.file(path,
        "--rrd")``).  The stream writes into ``outputs.temporary(rrd)``.
    spawn : bool
        Start a local Rerun viewer (``rerun`` on port 9876) and stream to it live.
    connect : str, optional
        Stream to the viewer at this URL, e.g. :data:`DEFAULT_VIEWER_URL`.

    Raises
    ------
    SourceError
        No viewer answers at *connect*, the viewer cannot be started, or the temporary
        file cannot be made; checked before the block runs.

    Examples
    --------
    >>> with Outputs(inputs=[part_path]) as outputs:  # doctest: +SKIP
    ...     rrd = outputs.file("run.rrd", "--rrd")
    ...     with open_recording(outputs, rrd) as rec:
    ...         result = generate_grasps(part, grippers)
    ...         log_result(result, rec)
    ...     outputs.commit()
    """
    if rrd is not None and outputs is None:
        raise TypeError("open_recording: a recording file (rrd) needs the Outputs that checked it")
    if rrd is None and not spawn and connect is None:
        yield None
        return
    urls = [check_viewer_url(connect)] if connect is not None else []

    import rerun as rr

    rec = rr.RecordingStream(application_id)
    rec.set_log_time_enabled(False)  # the `step` timeline is the one to scrub
    if spawn:
        urls.insert(0, _spawn_viewer(rr, rec))
    sinks = [rr.GrpcSink(u) for u in dict.fromkeys(urls)]
    if rrd is not None:
        sinks.append(rr.FileSink(str(outputs.temporary(rrd))))
    try:
        rec.set_sinks(*sinks)
        yield rec
    except BaseException:
        with contextlib.suppress(Exception):
            rec.disconnect()
        raise
    rec.disconnect()  # flushes and writes the file's footer


def _spawn_viewer(rr, rec) -> str:
    url = f"rerun+http://127.0.0.1:{_VIEWER_PORT}/proxy"
    # The viewer comes with rerun-sdk; find it beside our interpreter even when the
    # virtualenv is not activated (rerun looks on PATH only).
    exe = Path(sys.executable).with_name("rerun")
    where: dict[str, Any] = {"executable_path": str(exe)} if exe.is_file() else {}
    try:
        rr.spawn(port=_VIEWER_PORT, connect=False, recording=rec, **where)
    except RuntimeError as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise SourceError(f"cannot start the Rerun viewer: {first}") from None
    try:
        check_viewer_url(url, timeout_s=5.0)
    except SourceError:
        raise SourceError(
            f"the Rerun viewer did not start (nothing listens at {url}; see its messages "
            "above); write a file with --rrd instead"
        ) from None
    return url
