"""run_catalogue: every part of a catalogue through the pipeline, on Dask, as a stream of results.

The client (this process) reads the catalogue, loads the grippers once, reads each part
file's bytes and hashes them with everything else that decides the part's output
(:func:`part_digest`); a part whose output is current is passed through as skipped, the
others are sent with their bytes to the workers (:func:`o3dgrasp.batch.work.grasp_part`)
and come back as rows and file contents.  The caller writes the files.

Which parts are current is decided for the whole catalogue before the cluster starts (a
first pass that reads and hashes every file but keeps none of their bytes), so that a
local cluster starts only the workers the parts to compute can use; a part's bytes are
read again when it is sent.  A failed row's error starts with its file.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import os
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from .. import __version__
from ..errors import InvalidInputError
from ..part import PartRequest
from .catalogue import Catalogue, PartEntry, read_catalogue
from .engine import Call, ClusterOptions, Done, Engine, local_workers
from .summary import SummaryRow
from .work import BodyResult, PartTask, Render, grasp_part

if TYPE_CHECKING:
    from ..gripper import Gripper
    from ..settings import Settings

__all__ = ["PartOutcome", "Skip", "part_digest", "run_catalogue", "skip_current", "with_file"]

_log = logging.getLogger(__name__)

#: Decides, from a part's task and digest, whether its output is current: the earlier
#: rows to pass through as skipped, or None to compute it.
Skip = Callable[[PartTask, str], "Sequence[SummaryRow] | None"]


@dataclass(frozen=True, slots=True)
class PartOutcome:
    """One part (one body of a multi-body file) of a catalogue run, as it completes.

    Attributes
    ----------
    row : SummaryRow
        Its summary line (status ok / failed / skipped).
    files : mapping
        What the render function returned for it (output kind -> bytes, or a folder's
        {name: bytes}); empty when it failed or was skipped.
    warnings : tuple of str
        What the run logged as warnings (e.g. "the part is only 0.3 mm across").
    index : int
        Its file's place in the catalogue; ``body_index`` its place among the file's bodies.
    last : bool
        The last outcome of its file (progress counts files).
    """

    row: SummaryRow
    files: Mapping[str, Any] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    index: int = 0
    body_index: int = 0
    last: bool = True


def part_digest(data: bytes, task: PartTask, *, gripper_files: Mapping[str, bytes]) -> str:
    """The content hash that says whether a part's output is current.

    It covers the part file's bytes, how it is read (path string, body, units, source and
    its options), each gripper (its files' bytes, and its values as loaded, with what the
    options changed), the settings (as the JSON states them), ``--min-safety`` and the
    o3dgrasp version.
    """
    from ..settings import describe

    h = hashlib.sha256()

    def add(value: bytes | str) -> None:
        raw = value.encode("utf-8") if isinstance(value, str) else value
        h.update(len(raw).to_bytes(8, "little"))
        h.update(raw)

    add(f"o3dgrasp {__version__}")
    how = {
        "path": task.path,
        "body": task.body,
        "units": task.request.units,
        "source": task.request.source,
        "options": [list(kv) for kv in sorted(task.request.options.items())],
        "min_safety": task.min_safety,
        "settings": describe(task.settings),
        # repr: every field of the gripper as loaded (arrays summarised; their files'
        # bytes are hashed below), so that an option that changes one counts too.
        "grippers": [repr(g) for g in task.grippers],
    }
    add(json.dumps(how, sort_keys=True, default=str))
    for g in task.grippers:
        for f in g.files:
            add(gripper_files[f])
    add(data)
    return h.hexdigest()


def skip_current(previous: Iterable[SummaryRow], *, exists: Callable[[SummaryRow], bool]) -> Skip:
    """A :data:`Skip` that passes a part through when an earlier run left it current.

    Current: the earlier rows of its file all have the same digest and status ok (or
    skipped), and *exists* finds each row's outputs intact
    (:meth:`~o3dgrasp.batch.CatalogueWriter.current` checks their sizes and SHA-256).
    """
    by_file: dict[str, list[SummaryRow]] = {}
    for row in previous:
        by_file.setdefault(row.file, []).append(row)

    def skip(task: PartTask, digest: str) -> Sequence[SummaryRow] | None:
        rows = by_file.get(task.path, [])
        rows = [r for r in rows if r.digest == digest]
        if task.body is not None:
            rows = [r for r in rows if r.body == task.body]
        if rows and all(r.ok for r in rows) and all(exists(r) for r in rows):
            return rows
        return None

    return skip


def run_catalogue(
    catalogue: Catalogue | str | os.PathLike[str],
    grippers: Sequence[str | os.PathLike[str]] = (),
    settings: Settings | None = None,
    *,
    render: Render | None = None,
    cluster: ClusterOptions | None = None,
    skip: Skip | None = None,
    units: str | None = None,
    source: str | None = None,
    options: Mapping[str, str] | None = None,
    body: str | None = None,
    min_safety: float | None = None,
    adjust: Callable[[Gripper], Gripper] | None = None,
) -> Iterator[PartOutcome]:
    """Grasps for every part of a catalogue, on Dask; yields each part as it completes.

    The catalogue is read, every gripper loaded and an existing scheduler asked whether
    it is there (:func:`~o3dgrasp.batch.probe.scheduler_address`) before this returns (a
    bad gripper file, manifest or scheduler raises here); the parts are computed while the
    result is iterated.  A scheduler lost mid-run raises
    :class:`~o3dgrasp.batch.engine.SchedulerLost` from the iteration.
    A bad part is a failed outcome, never an exception; the generator's ``close()`` (or
    leaving the loop by an exception, e.g. Ctrl-C) stops the cluster.

    Parameters
    ----------
    catalogue : Catalogue or path-like
        From :func:`~o3dgrasp.batch.read_catalogue`, or a folder or manifest to read.
    grippers : sequence of path-like
        Gripper files for the parts whose manifest entry names none.
    settings : Settings, optional
        For every part (a manifest's ``mass`` / ``density`` replace those of a part).
    render : callable, optional
        ``render(result) -> {kind: bytes}``, run on the worker for each body: the files
        to send back (``o3dgrasp batch`` sends the JSON document and pictures).  It must
        be picklable (a module-level function or a ``functools.partial`` of one).
        None: results carry no files.
    cluster : ClusterOptions, optional
        Where to run (default: a cluster of one worker per core on this machine).
    skip : callable, optional
        Which parts are current (:func:`skip_current`); None: compute every part.
    units, source, options, body, min_safety
        As ``o3dgrasp grasp`` takes them (``--units`` …), for every part; a manifest's
        own values take their place (its ``options`` are added to *options*).
    adjust : callable, optional
        Applied to each gripper once it is loaded (the command's ``--approach-distance``
        and ``--retreat-distance``).

    Examples
    --------
    >>> from o3dgrasp import Settings
    >>> from o3dgrasp.batch import ClusterOptions, run_catalogue
    >>> for outcome in run_catalogue(  # doctest: +SKIP
    ...     "samples/parts", ["samples/grippers/pad_small.toml"], Settings(pixel_size_mm=2),
    ...     cluster=ClusterOptions(workers=2),
    ... ):
    ...     print(outcome.row.part, outcome.row.status, outcome.row.best_score)
    """
    from ..gripper import load_gripper
    from ..settings import Settings

    if not isinstance(catalogue, Catalogue):
        catalogue = read_catalogue(catalogue)
    settings = settings or Settings()
    default = tuple(os.fspath(g) for g in grippers)
    loaded: dict[str, Gripper] = {}
    files: dict[str, bytes] = {}
    for entry in catalogue.parts:
        for g in entry.grippers or default:
            if g not in loaded:
                loaded[g] = load_gripper(g) if adjust is None else adjust(load_gripper(g))
                for f in loaded[g].files:
                    files[f] = _read_gripper_file(f)
    tasks = [
        _task(
            entry,
            [loaded[g] for g in entry.grippers or default],
            settings,
            units=units,
            source=source,
            options=dict(options or {}),
            body=body,
            min_safety=min_safety,
        )
        for entry in catalogue.parts
    ]
    cluster = cluster or ClusterOptions()
    if cluster.scheduler:
        from .probe import scheduler_address

        address = scheduler_address(cluster.scheduler, timeout_s=cluster.timeout_s)
        cluster = dataclasses.replace(cluster, scheduler=address)
    return _outcomes(tasks, render=render, cluster=cluster, skip=skip, gripper_files=files)


def _read_gripper_file(path: str) -> bytes:
    from ..errors import SourceError

    try:
        with open(path, "rb") as f:
            return f.read()
    except OSError as exc:
        raise SourceError(
            f"{path}: cannot be read ({exc.strerror or type(exc).__name__})"
        ) from None


def _task(
    entry: PartEntry,
    grippers: list[Gripper],
    settings: Settings,
    *,
    units,
    source,
    options: dict,
    body,
    min_safety,
) -> PartTask:
    if not grippers:
        raise InvalidInputError(
            f"{entry.path}: no gripper for this part (give --gripper, or `grippers` in the "
            "manifest)"
        )
    names = [g.name for g in grippers]
    if len(set(names)) != len(names):
        raise InvalidInputError(
            f"{entry.path}: two grippers share a name ({', '.join(names)}); names must be unique"
        )
    part_settings = settings
    if entry.mass_kg is not None:
        part_settings = dataclasses.replace(part_settings, mass_kg=entry.mass_kg)
    if entry.density_g_cm3 is not None:
        part_settings = dataclasses.replace(part_settings, density_g_cm3=entry.density_g_cm3)
    request = PartRequest(
        entry.path,
        units=entry.units or units,
        source=entry.source or source,
        options=dict(sorted({**options, **dict(entry.options)}.items())),
        body=entry.body if entry.body is not None else body,
        pixel_size_mm=settings.pixel_size_mm,
    )
    return PartTask(
        name=entry.name,
        grippers=tuple(grippers),
        settings=part_settings,
        request=request,
        min_safety=min_safety,
    )


def _read_part(task: PartTask) -> tuple[bytes | None, str]:
    """The part file's bytes, or None and why they cannot be read."""
    try:
        with open(task.path, "rb") as f:
            return f.read(), ""
    except OSError as exc:
        reason = (
            "no such file"
            if isinstance(exc, FileNotFoundError)
            else (f"cannot be read ({exc.strerror or type(exc).__name__})")
        )
        return None, f"{task.path}: {reason}"


def _outcomes(
    tasks: list[PartTask],
    *,
    render: Render | None,
    cluster: ClusterOptions,
    skip: Skip | None,
    gripper_files: Mapping[str, bytes],
) -> Iterator[PartOutcome]:
    # The first pass: which parts are current (their bytes are let go at once).
    plan: list[tuple[str, Sequence[SummaryRow] | None]] = []
    for task in tasks:
        data, _ = _read_part(task)
        if data is None:
            plan.append(("", None))
            continue
        digest = part_digest(data, task, gripper_files=gripper_files)
        plan.append((digest, skip(task, digest) if skip is not None else None))
    to_compute = sum(1 for digest, earlier in plan if digest and not earlier)
    if cluster.scheduler is None and to_compute:
        workers, note = local_workers(cluster, to_compute)
        if note:
            _log.warning("%s", note)
        cluster = dataclasses.replace(cluster, workers=workers)

    def items():
        for index, (task, (digest, earlier)) in enumerate(zip(tasks, plan, strict=True)):
            if earlier:
                yield Done((index, task, digest), [r.skipped() for r in earlier])
                continue
            data, error = _read_part(task)
            if data is None:
                failed = BodyResult(task.name, task.body or "", "failed", error=error)
                yield Done((index, task, ""), [failed])
                continue
            now = part_digest(data, task, gripper_files=gripper_files)
            if now != digest:  # changed since the first pass: judged again
                earlier = skip(task, now) if skip is not None else None
                if earlier:
                    yield Done((index, task, now), [r.skipped() for r in earlier])
                    continue
            yield Call((index, task, now), grasp_part, (task, data, render), label="part")

    with Engine(cluster) as engine:
        for done in engine.run(items()):
            index, task, digest = done.tag
            if done.error:
                results = [BodyResult(task.name, task.body or "", "failed", error=done.error)]
            else:
                results = list(done.value)
            for k, r in enumerate(results):
                yield _outcome(
                    r, task, digest, index=index, body_index=k, last=k == len(results) - 1
                )


def with_file(path: str, error: str) -> str:
    """*error* as a failed row says it: starting with the part's file."""
    return error if error.startswith(f"{path}:") or error == path else f"{path}: {error}"


def _outcome(
    r: BodyResult | SummaryRow,
    task: PartTask,
    digest: str,
    *,
    index: int,
    body_index: int,
    last: bool,
) -> PartOutcome:
    if isinstance(r, SummaryRow):
        return PartOutcome(r, index=index, body_index=body_index, last=last)
    row = SummaryRow(
        part=r.name,
        file=task.path,
        body=r.body,
        status=r.status,
        gripper=r.gripper,
        grasps=r.grasps,
        best_score=r.best_score,
        holds=r.holds,
        seconds=r.seconds,
        error=with_file(task.path, r.error) if r.status == "failed" else r.error,
        digest=digest if r.status == "ok" else "",
    )
    return PartOutcome(row, r.files, r.warnings, index=index, body_index=body_index, last=last)
