"""Catalogues: every part of a folder or manifest through the pipeline, on Dask distributed.

One module per job:

- :mod:`.catalogue`: :func:`read_catalogue` lists a folder's part files or a manifest's
  (CSV or TOML) parts with their own options, and names their outputs;
- :mod:`.work`: :func:`grasp_part`, the work of one part file on a worker;
- :mod:`.engine`: :class:`Engine` runs calls on a local cluster or an existing one
  (:class:`ClusterOptions`), retrying those whose worker died, and raises
  :class:`SchedulerLost` when the scheduler goes away mid-run;
- :mod:`.probe`: :func:`scheduler_address` asks ``--scheduler`` whether a Dask scheduler
  is there, in bounded time, before any work;
- :mod:`.run`: :func:`run_catalogue` yields each part's :class:`PartOutcome` as it
  completes, skipping parts whose output is current (:func:`skip_current`);
- :mod:`.summary`, :mod:`.index`, :mod:`.write`: the summary rows (CSV, JSON), the
  ``index.html`` page, and the output folder (:class:`CatalogueWriter`).

Outputs (the JSON document, pictures, recordings) are drawn by a render function the
caller passes; ``o3dgrasp batch`` passes :func:`o3dgrasp.outputs.render_part`.
The names load lazily, so importing this package imports neither Dask nor Open3D.

Examples
--------
>>> from o3dgrasp import Settings
>>> from o3dgrasp.batch import ClusterOptions, run_catalogue
>>> from o3dgrasp.outputs import render_part   # JSON bytes + index picture
>>> for outcome in run_catalogue("samples/parts", ["samples/grippers/pad_small.toml"],
...                              Settings(pixel_size_mm=2), render=render_part,
...                              cluster=ClusterOptions(workers=2)):  # doctest: +SKIP
...     print(outcome.row.part, outcome.row.status, len(outcome.files["json"]))
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .._lazy import lazy_names

if TYPE_CHECKING:
    from .catalogue import Catalogue, PartEntry, read_catalogue
    from .engine import ClusterOptions, Engine, SchedulerLost
    from .probe import scheduler_address
    from .run import PartOutcome, part_digest, run_catalogue, skip_current
    from .summary import SummaryRow, read_summary
    from .work import BodyResult, PartTask, grasp_part
    from .write import CatalogueWriter

__all__ = [
    "BodyResult",
    "Catalogue",
    "CatalogueWriter",
    "ClusterOptions",
    "Engine",
    "PartEntry",
    "PartOutcome",
    "PartTask",
    "SchedulerLost",
    "SummaryRow",
    "grasp_part",
    "part_digest",
    "read_catalogue",
    "read_summary",
    "run_catalogue",
    "scheduler_address",
    "skip_current",
]

_WHERE = {
    "Catalogue": "catalogue",
    "PartEntry": "catalogue",
    "read_catalogue": "catalogue",
    "ClusterOptions": "engine",
    "Engine": "engine",
    "SchedulerLost": "engine",
    "scheduler_address": "probe",
    "PartOutcome": "run",
    "part_digest": "run",
    "run_catalogue": "run",
    "skip_current": "run",
    "SummaryRow": "summary",
    "read_summary": "summary",
    "BodyResult": "work",
    "PartTask": "work",
    "grasp_part": "work",
    "CatalogueWriter": "write",
}

__getattr__, __dir__ = lazy_names(globals(), _WHERE, __all__)
