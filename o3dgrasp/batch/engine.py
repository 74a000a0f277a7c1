"""Running calls on Dask distributed: a cluster of worker processes on this machine, or an
existing cluster (``dask scheduler`` / ``dask worker``, dask-jobqueue on SLURM).

The engine knows nothing of parts: it runs :class:`Call` items as Dask tasks, a bounded
number at a time (so a catalogue of thousands of files is never all in memory at once),
and yields each as it completes, with its value or a one-line error.  A worker that dies
while running a call (a crash, the memory limit) has the call retried on another worker,
up to ``ClusterOptions.retries`` times, before the call fails.  A scheduler that goes away
mid-run ends the run at once with :class:`SchedulerLost` (Dask's client would cancel every
call and try to reconnect, logging as it gives up), and Dask's own log lines are silenced
while the engine runs: what goes wrong is reported as a call's error or that exception.

A local cluster starts no more workers than it can use (:func:`local_workers`): the calls
to run, the cores, and the memory a worker needs (:data:`WORKER_MEMORY`).

distributed is imported when the engine starts, so that a run with nothing to compute
(every output current) never imports it.
"""

from __future__ import annotations

import contextlib
import logging
import os
import time
import uuid
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any, Self

from .. import _checks
from ..errors import InvalidInputError, SourceError

__all__ = [
    "WORKER_MEMORY",
    "WORKER_MEMORY_MIN",
    "Call",
    "ClusterOptions",
    "Completed",
    "Done",
    "Engine",
    "SchedulerLost",
    "cores",
    "local_workers",
]

_log = logging.getLogger(__name__)

#: A part file travels inside its task, so that the scheduler still holds it when the
#: worker running the task dies (data scattered to that worker would die with it); Dask's
#: warning about large tasks is for graphs that repeat data, which these do not.
_CONFIG = {"distributed.admin.large-graph-warning-threshold": "4GiB"}

#: Dask starts its workers with ``MALLOC_TRIM_THRESHOLD_=65536`` so that freed memory goes
#: back to the system at once.  Setting it also fixes glibc's mmap threshold at 128 kB, so
#: every heatmap-sized array is mapped afresh and its pages faulted in again: the pipeline
#: ran 30-45 % slower in such a process (48 parts at 1 mm pixels: 25.6-37.8 s against
#: 19.0-21.1 s).  A part's arrays are all freed when it is done, so the workers of a local
#: cluster run with the allocator's defaults, as ``o3dgrasp grasp`` does.
_LOCAL_WORKER_ENVIRON = {"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}

#: Dask's statistical profiler samples every worker thread's stack every 10 ms, for a
#: dashboard a batch does not show; with every core busy it cost the parts 10-15 % (two
#: workers, 48 parts at 2 mm, three runs each way: 6.4-7.1 s against 7.4-8.0 s).
_LOCAL_WORKER_CONFIG = {"distributed.worker.profile.enabled": False}

#: What a local worker is reckoned to need, to bound how many start: about 350 MiB of
#: imports (Open3D, the pipeline, matplotlib, Dask) and a part's arrays (a sample part at
#: 0.5 mm pixels: 400 MiB in all), with room for larger parts.
WORKER_MEMORY = 1 << 30

#: Below this ``memory_limit`` a worker cannot even hold its imports and one small part
#: (it would be restarted over and over): refused up front.
WORKER_MEMORY_MIN = 512 << 20

#: How often a wait for a result looks whether the scheduler is still there (s).
_POLL_S = 0.1


class SchedulerLost(SourceError):
    """The scheduler went away while calls were running (they are lost with it)."""


def cores() -> int:
    """The cores this process may run on (its CPU affinity, else ``os.cpu_count()``)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def _gib(n: float) -> str:
    return f"{n / (1 << 30):.3g} GiB"


def local_workers(options: ClusterOptions, calls: int) -> tuple[int, str]:
    """How many workers a local cluster starts for *calls* calls, and why, when fewer than
    ``options.workers`` asked for ("" otherwise).

    No more than the calls to run, the cores, and the workers the machine's memory holds
    (each ``memory_limit``, or :data:`WORKER_MEMORY` when it is ``auto``); at least one.
    """
    from distributed.system import MEMORY_LIMIT  # the machine's or the cgroup's memory

    n_cores = cores()
    per = WORKER_MEMORY if options.memory_limit == "auto" else _bytes(options.memory_limit)
    by_memory = max(1, int(MEMORY_LIMIT // per))
    wanted = options.workers or n_cores
    n = max(1, min(wanted, calls, n_cores, by_memory))
    if options.workers is None or n >= options.workers:
        return n, ""
    reasons = []
    if calls < options.workers:
        reasons.append(f"{calls} part{'s' if calls != 1 else ''} to compute")
    if n_cores < options.workers:
        reasons.append(f"{n_cores} core{'s' if n_cores != 1 else ''}")
    if by_memory < options.workers:
        reasons.append(
            f"{_gib(MEMORY_LIMIT)} of memory, for {by_memory} worker"
            f"{'s' if by_memory != 1 else ''} of {_gib(per)}"
        )
    return n, (
        f"--workers {options.workers}: starting {n} worker{'s' if n != 1 else ''} "
        f"({', '.join(reasons)})"
    )


def _bytes(size: str | float) -> float:
    from dask.utils import parse_bytes

    return float(parse_bytes(size))


def local_worker_environ() -> dict[str, str]:
    """The variables the worker processes of a local cluster are started with (besides
    the client's own environment): one thread per numerical library, so that N workers
    on N cores do not oversubscribe them."""
    import dask
    import distributed  # noqa: F401 - loads distributed's configuration

    with dask.config.set(_LOCAL_WORKER_ENVIRON):
        spawn = dict(dask.config.get("distributed.nanny.pre-spawn-environ"))
    # As the nanny reads it: a variable already set in this process wins; None unsets.
    return {k: os.environ.get(k, str(v)) for k, v in spawn.items() if v is not None}


@dataclass(frozen=True, slots=True)
class ClusterOptions:
    """Where the work runs.

    Attributes
    ----------
    workers : int or None
        Worker processes of a cluster on this machine (one thread each); None: the
        number of cores (``os.cpu_count()``).  Ignored with *scheduler*.
    memory_limit : str or float
        Memory limit of each local worker, in bytes or as Dask writes it (``"2GiB"``);
        ``"auto"``: the machine's memory shared out evenly.  A worker is restarted at
        95 % of it, and its part retried.  Less than :data:`WORKER_MEMORY_MIN` is refused.
    scheduler : str or None
        An existing cluster: its scheduler's address (``tcp://host:8786``) or a
        scheduler file (``dask scheduler --scheduler-file FILE``).  None: start a cluster
        on this machine.
    retries : int
        How often a call whose worker died is tried again (the local scheduler's
        ``allowed-failures``; an existing scheduler keeps its own setting).
    local_directory : str or None
        Where local workers keep their scratch files (None: Dask's default, in the
        system's temporary folder).
    timeout_s : float
        How long to wait for an existing scheduler to answer.
    """

    workers: int | None = None
    memory_limit: str | float = "auto"
    scheduler: str | None = None
    retries: int = 2
    local_directory: str | None = None
    timeout_s: float = 10.0

    def __post_init__(self) -> None:
        if self.workers is not None:
            object.__setattr__(self, "workers", _checks.integer("workers", self.workers))
        object.__setattr__(self, "retries", _checks.integer("retries", self.retries, low=0))
        _checks.positive("timeout_s", self.timeout_s)
        if self.memory_limit != "auto":
            try:
                size = _bytes(self.memory_limit)
            except (ValueError, TypeError):
                raise InvalidInputError(
                    f"`memory_limit` must be a size such as 2GiB or 2e9 bytes, got "
                    f"{self.memory_limit!r}"
                ) from None
            if size < WORKER_MEMORY_MIN:
                raise InvalidInputError(
                    f"`memory_limit` {self.memory_limit} is less than a worker needs (at "
                    f"least {WORKER_MEMORY_MIN >> 20} MiB: its imports alone take about "
                    "350 MiB, before any part)"
                )

    @property
    def local_workers(self) -> int:
        return self.workers or cores()


@dataclass(frozen=True, slots=True)
class Call:
    """``fn(*args)`` to run on a worker; *tag* comes back with its result."""

    tag: Any
    fn: Callable
    args: tuple = ()
    label: str = "call"


@dataclass(frozen=True, slots=True)
class Done:
    """A result known without running anything (a part that is current): passed through."""

    tag: Any
    value: Any = None


@dataclass(frozen=True, slots=True)
class Completed:
    """A finished :class:`Call` (or a :class:`Done`): its value, or why it failed."""

    tag: Any
    value: Any = None
    error: str = ""


class Engine:
    """A Dask client, and a cluster of its own unless told a scheduler; started on first use.

    Use as a context manager; leaving it closes the client and the cluster it started
    (and cancels what still runs)::

        with Engine(ClusterOptions(workers=2)) as engine:
            for done in engine.run(Call(i, pow, (i, 2)) for i in range(10)):
                print(done.tag, done.value)
    """

    def __init__(self, options: ClusterOptions | None = None) -> None:
        self.options = options or ClusterOptions()
        self._client = None
        self._cluster = None
        self._quiet = contextlib.ExitStack()
        self.lost = False

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def started(self) -> bool:
        return self._client is not None

    @property
    def client(self):
        """The ``distributed.Client`` (starting the cluster or connecting to it first)."""
        if self._client is None:
            self._start()
        return self._client

    def _start(self) -> None:
        try:
            import dask
            from distributed import Client, LocalCluster
        except ImportError:  # pragma: no cover - a dependency of o3dgrasp
            raise InvalidInputError(
                "o3dgrasp batch needs Dask distributed: pip install 'dask[distributed]'"
            ) from None
        from distributed.utils import silence_logging_cmgr

        # Dask logs on stderr what the engine reports itself (a lost scheduler, a dead
        # worker); its loggers are quiet until the engine closes.
        self._quiet.enter_context(silence_logging_cmgr(logging.CRITICAL))
        o = self.options
        if o.scheduler:
            where = (
                {"scheduler_file": o.scheduler}
                if os.path.isfile(o.scheduler)
                else {"address": o.scheduler}
            )
            try:
                self._client = Client(**where, timeout=o.timeout_s)
            except (OSError, TimeoutError, ValueError) as exc:
                raise SourceError(
                    f"{o.scheduler}: no Dask scheduler answers "
                    f"({' '.join(str(exc).split()) or type(exc).__name__})"
                ) from None
            return
        config = {
            "distributed.scheduler.allowed-failures": o.retries,
            # One task per worker thread at a time: a worker that dies takes no queued,
            # innocent part with it (each would count a death against its retries).
            "distributed.scheduler.worker-saturation": 1.0,
            **_LOCAL_WORKER_ENVIRON,
            **_LOCAL_WORKER_CONFIG,
        }
        kwargs = {"local_directory": o.local_directory} if o.local_directory else {}
        workers, note = local_workers(o, o.local_workers)  # the cores and memory
        if note:
            _log.warning("%s", note)
        with dask.config.set(config):
            self._cluster = LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                memory_limit=o.memory_limit,
                dashboard_address=None,
                # Without a dashboard the scheduler still serves /health on an HTTP port,
                # by default 8787 on every interface (and a warning when that is taken, as
                # by a second batch): a free port, on this machine only.
                scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                silence_logs=logging.CRITICAL,  # failures are reported as rows
                preload=["o3dgrasp.batch._worker"],
                **kwargs,
            )
            self._client = Client(self._cluster)

    def threads(self) -> int:
        """Worker threads the cluster has now (at least 1)."""
        self._check_scheduler()
        try:
            return max(1, sum(self.client.nthreads().values()))
        except (OSError, TimeoutError) as exc:
            self._check_scheduler()
            raise self._lost(exc) from None

    def _check_scheduler(self) -> None:
        """Raise :class:`SchedulerLost` when the client no longer has its scheduler."""
        if self._client is not None and self._client.status != "running":
            raise self._lost()

    def _lost(self, exc: BaseException | None = None) -> SchedulerLost:
        self.lost = True
        where = self.options.scheduler or "of the local cluster"
        why = f" ({_one_line(exc)})" if exc is not None else ""
        return SchedulerLost(
            f"the scheduler {where} was lost mid-run{why}; a re-run computes what is left"
        )

    def _next(self, queue):
        """The next completed future, looking whether the scheduler is still there."""
        while not queue.has_ready():
            self._check_scheduler()
            time.sleep(_POLL_S)
        return next(queue)

    def run(
        self, items: Iterable[Call | Done], *, window: int | None = None
    ) -> Iterator[Completed]:
        """Run each :class:`Call` on the cluster; yield it as it completes.

        At most *window* calls are submitted at a time (default: twice the worker
        threads, plus two, so that no worker waits); the next item is taken from *items*
        only when one completes.  A :class:`Done` is yielded as it comes, starting nothing.
        """
        source = iter(items)
        queue = None
        running: dict[str, Call] = {}
        exhausted = False
        limit = 0
        while True:
            # Take items until the window is full; pass Done items straight through.
            while not exhausted and (queue is None or queue.count() < limit):
                item = next(source, None)
                if item is None:
                    exhausted = True
                    break
                if isinstance(item, Done):
                    yield Completed(item.tag, item.value)
                    continue
                if queue is None:  # the first call: start the cluster (import Dask) now
                    from distributed import as_completed

                    limit = window or 2 * self.threads() + 2
                    queue = as_completed()
                self._check_scheduler()
                future = self._submit(item)
                running[future.key] = item
                queue.add(future)
            if queue is None or queue.is_empty():
                if exhausted:
                    return
                continue
            future = self._next(queue)
            item = running.pop(future.key)
            if future.status not in ("finished", "error"):
                # Cancelled (never by us while it runs): the client lost its scheduler.
                self._check_scheduler()
            yield self._completed(item, future)
            future.release()
            if window is None and not exhausted:  # workers may have come or gone
                limit = 2 * self.threads() + 2

    def _submit(self, item: Call):
        import dask

        key = f"{item.label}-{uuid.uuid4().hex[:12]}"
        with dask.config.set(_CONFIG):
            return self.client.submit(item.fn, *item.args, key=key, pure=False)

    def _completed(self, item: Call, future) -> Completed:
        from distributed import KilledWorker

        if future.status == "finished":
            try:
                return Completed(item.tag, future.result())
            except Exception as exc:  # noqa: BLE001 - e.g. the result cannot be unpickled
                return Completed(item.tag, error=_one_line(exc))
        try:
            exc = future.exception()
        except Exception as e:  # noqa: BLE001 - cancelled, or the scheduler went away
            exc = e
        if isinstance(exc, KilledWorker):
            tries = self.options.retries + 1 if self.options.scheduler is None else 0
            times = {0: "", 1: ""}.get(tries, f" {tries} times")
            limit = (
                f" of {self.options.memory_limit}"
                if self.options.scheduler is None and self.options.memory_limit != "auto"
                else ""
            )
            return Completed(
                item.tag,
                error=f"the worker running it died{times} (a crash, or its memory "
                f"limit{limit})",
            )
        return Completed(item.tag, error=_one_line(exc))

    def close(self) -> None:
        """Close the client and the cluster this engine started (quietly, at any time)."""
        client, cluster = self._client, self._cluster
        self._client = self._cluster = None
        for thing in (client, cluster):
            if thing is not None:
                with contextlib.suppress(Exception):
                    # A client without its scheduler has nothing to wait for.
                    thing.close(timeout=2 if self.lost else 10)
        self._quiet.close()


def _one_line(exc: BaseException | None) -> str:
    if exc is None:
        return "failed"
    text = " ".join(f"{type(exc).__name__}: {exc}".split())
    return text if len(text) <= 500 else text[:497] + "…"
