"""Set-up of the local cluster's worker processes (a Dask worker preload).

Ctrl-C in a terminal reaches every process of the command's process group; the client
stops the cluster itself, so its workers ignore the signal instead of each printing a
traceback as they die.
"""

from __future__ import annotations

import signal


def dask_setup(worker) -> None:  # the preload protocol passes the worker
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread of the process: nothing to do
        pass
