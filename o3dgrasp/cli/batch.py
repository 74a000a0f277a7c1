"""``o3dgrasp batch``: every part of a catalogue, on this machine's cores or a Dask cluster.

The engine is :mod:`o3dgrasp.batch`; each part's worker draws its outputs with
:func:`o3dgrasp.outputs.render_part` (the JSON document exactly as ``o3dgrasp grasp
--out`` writes it, the index picture, ``--report`` PNGs, a ``--rrd`` recording).  This
module parses the options, runs the catalogue, shows progress and maps the outcome to an
exit code (0: every part ok, 1: a part failed, 2: bad arguments, 130: interrupted).
"""

from __future__ import annotations

import argparse
import functools
import logging
import os
import sys
import time

from ..errors import InvalidInputError, O3dGraspError
from ._options import (
    add_grasp_options,
    add_motion_options,
    add_projection_options,
    add_source_options,
    grippers_with_motion,
    part_request,
    settings_from_args,
)

HELP = "grasps for every part of a catalogue (a folder or a manifest), on Dask"

_log = logging.getLogger(__name__)

#: Failed parts listed by name at the end (the summary files list them all).
_FAILED_SHOWN = 20


def add_parser(sub: argparse._SubParsersAction) -> None:
    from ..batch.engine import cores

    p = sub.add_parser(
        "batch",
        help=HELP,
        description=(
            "Run `o3dgrasp grasp` on every part of CATALOGUE in parallel, on a Dask cluster "
            "of this machine's cores or an existing one, and write each part's JSON (the "
            "same bytes `grasp --out` writes), a summary (catalogue.csv, catalogue.json) "
            "and index.html into DIR.  A re-run skips the parts whose output is current."
        ),
        epilog=(
            "example: o3dgrasp batch samples/parts -g samples/grippers/pad_small.toml "
            "-g samples/grippers/pad_large.toml --out-dir out/catalogue   (docs/batch.md)"
        ),
    )
    p.add_argument(
        "catalogue",
        metavar="CATALOGUE",
        help="a folder (every part file in it and its subfolders; every body of a "
        "multi-body file) or a manifest (.csv or .toml) listing parts with their own "
        "units, mass, density, body, source options and grippers",
    )
    p.add_argument(
        "--gripper",
        "-g",
        metavar="G.toml",
        action="append",
        default=[],
        help="gripper file (repeat for several; the best is selected); for the parts whose "
        "manifest entry names none",
    )
    p.add_argument(
        "--out-dir",
        "-o",
        metavar="DIR",
        required=True,
        help="where the outputs go: DIR/<part>.json, DIR/catalogue.csv, DIR/catalogue.json, "
        "DIR/index.html, DIR/pictures/; a new or empty folder, or an earlier batch's output "
        "(no other files)",
    )
    add_projection_options(
        p,
        units_help="the part files' length unit (default: the unit a STEP file declares, "
        "else mm; a manifest's `units` wins)",
    )
    for action in p._actions:  # the shared help speaks of one file
        if action.dest == "body":
            action.help = (
                "only this body (name or index) of each multi-body file (default: every "
                "body, each with its own outputs <part>.<body>.json)"
            )
    add_source_options(p, what="every part")
    add_grasp_options(p)
    add_motion_options(p)
    out = p.add_argument_group("outputs besides the JSON, summary and index")
    out.add_argument(
        "--report",
        action="store_true",
        help="also write each part's heatmap and grasp PNGs to DIR/reports/<part>/",
    )
    out.add_argument(
        "--rrd",
        action="store_true",
        help="also write each part's Rerun recording to DIR/recordings/<part>.rrd",
    )
    out.add_argument(
        "--rrd-grasps",
        type=int,
        default=20,
        metavar="N",
        help="grasps per gripper drawn in full in a recording (default 20)",
    )
    run = p.add_argument_group("where it runs (Dask distributed)")
    run.add_argument(
        "--workers",
        type=int,
        metavar="N",
        help=f"worker processes on this machine, one thread each (default: the number of "
        f"cores, {cores()}); never more than the parts to compute, the cores and the memory "
        "(1 GiB a worker, or --memory-limit) allow",
    )
    run.add_argument(
        "--memory-limit",
        default="auto",
        metavar="SIZE",
        help="memory limit of each local worker, e.g. 2GiB (at least 512MiB); a worker over "
        "it is restarted and its part retried (default auto: the machine's memory shared "
        "out evenly)",
    )
    run.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run on an existing Dask cluster: its scheduler's address (tcp://host:8786) "
        "or a scheduler file, asked before any work; --workers and --memory-limit are then "
        "the cluster's own",
    )
    run.add_argument(
        "--scheduler-timeout",
        type=float,
        default=10.0,
        metavar="SECONDS",
        help="how long --scheduler may take to answer before the run is refused (default 10)",
    )
    run.add_argument(
        "--retries",
        type=int,
        default=2,
        metavar="N",
        help="how often a part whose worker died is tried again before it fails (default 2)",
    )
    run.add_argument(
        "--force",
        action="store_true",
        help="compute every part, also those whose output is current",
    )
    p.set_defaults(run=run_batch)


# ---------------------------------------------------------------- on the client


class _Progress:
    """A bar on a terminal, a line every ``every_s`` otherwise, nothing with -q.

    It counts rows, as the summary does: a file is one until its bodies are known (a
    multi-body file's outcomes come together, all but the last with ``last`` false).
    """

    def __init__(self, total: int, *, quiet: bool, every_s: float = 10.0) -> None:
        self.total, self.done, self.failed, self.skipped = total, 0, 0, 0
        self.t0 = time.monotonic()
        self._last = self.t0
        self._every = every_s
        self._quiet = quiet
        self._bar = None
        if not quiet and sys.stderr.isatty():
            from tqdm import tqdm

            self._bar = tqdm(total=total, unit="part", file=sys.stderr, dynamic_ncols=True)

    def note(self, outcome) -> None:
        status = outcome.row.status
        self.failed += status == "failed"
        self.skipped += status == "skipped"
        self.done += 1
        if not outcome.last:  # one more body than the file's one row
            self.total += 1
        if self._bar is not None:
            self._bar.total = self.total
            self._bar.set_postfix_str(
                f"{self.failed} failed, {self.skipped} skipped", refresh=False
            )
            self._bar.update(1)
        elif not self._quiet and time.monotonic() - self._last >= self._every:
            self._last = time.monotonic()
            print(self.line(), file=sys.stderr, flush=True)

    def finish(self, rows) -> None:
        """The run's end: the counts of its summary *rows* (with the rows of the files a
        lost scheduler left undone), so that the bar ends at N/N as the summary says."""
        self.total = self.done = len(rows)
        self.failed = sum(r.status == "failed" for r in rows)
        self.skipped = sum(r.status == "skipped" for r in rows)
        if self._bar is not None:
            self._bar.total = self.total
            self._bar.n = self.done
            self._bar.set_postfix_str(f"{self.failed} failed, {self.skipped} skipped")

    def line(self) -> str:
        elapsed = time.monotonic() - self.t0
        text = (
            f"o3dgrasp batch: {self.done}/{self.total} parts, {self.failed} failed, "
            f"{self.skipped} skipped, {elapsed:.0f} s"
        )
        left = self.total - self.done
        if self.done and left:
            text += f", about {elapsed / self.done * left:.0f} s left"
        return text

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


def run_batch(args: argparse.Namespace) -> int:
    from ..batch.catalogue import read_catalogue
    from ..batch.engine import ClusterOptions, SchedulerLost
    from ..batch.index import write_index
    from ..batch.run import run_catalogue, skip_current
    from ..batch.summary import summary_rows
    from ..batch.write import CatalogueWriter
    from ..figures import is_report_file, require_matplotlib
    from ..outputs import render_part
    from ..settings import describe

    t0 = time.monotonic()
    settings = settings_from_args(args)
    # the options every part is read with (a manifest's own come on top), checked once
    options = part_request(args, args.catalogue, pixel_size_mm=settings.pixel_size_mm).options
    if args.rrd_grasps < 0:
        raise InvalidInputError(f"`--rrd-grasps` must be >= 0, got {args.rrd_grasps}")
    try:
        cluster = ClusterOptions(
            workers=args.workers,
            memory_limit=args.memory_limit,
            scheduler=args.scheduler,
            retries=args.retries,
            timeout_s=args.scheduler_timeout,
        )
    except InvalidInputError as exc:  # in the words the user typed
        text = str(exc)
        for name in ("workers", "memory_limit", "retries"):
            text = text.replace(f"`{name}`", f"`--{name.replace('_', '-')}`")
        text = text.replace("`timeout_s`", "`--scheduler-timeout`")
        raise InvalidInputError(text) from None
    require_matplotlib()  # the index pictures
    wanted = ("json", *(("report",) if args.report else ()), *(("rrd",) if args.rrd else ()))
    # Checked, not yet made: nothing is written before the scheduler has answered.
    writer = CatalogueWriter(
        args.out_dir,
        kinds=wanted,
        replaceable=is_report_file,
        inputs=[args.catalogue, *args.gripper],
        catalogue_folder=args.catalogue if os.path.isdir(args.catalogue) else None,
        create=False,
    )
    catalogue = read_catalogue(args.catalogue, exclude=[args.out_dir])
    if not catalogue.parts:
        raise InvalidInputError(f"{args.catalogue}: no part files in it")
    skip = None
    if not args.force:
        skip = skip_current(writer.earlier.rows, exists=writer.current)
    render = functools.partial(
        render_part, report=args.report, rrd=args.rrd, rrd_grasps=args.rrd_grasps
    )
    outcomes = run_catalogue(
        catalogue,
        args.gripper,
        settings,
        render=render,
        cluster=cluster,
        skip=skip,
        units=args.units,
        source=args.source,
        options=options,
        body=args.body,
        min_safety=args.min_safety,
        adjust=lambda gripper: grippers_with_motion([gripper], args)[0],
    )  # the grippers are loaded and --scheduler has answered
    writer.create()
    progress = _Progress(len(catalogue.parts), quiet=args.quiet)
    done: list = []
    interrupted = False
    broken = ""
    try:
        for outcome in outcomes:
            outcome = writer.write_outcome(outcome, inputs=[outcome.row.file])
            for line in outcome.warnings:
                _log.warning("%s", line)
            done.append(outcome)
            progress.note(outcome)
    except KeyboardInterrupt:
        interrupted = True
    except SchedulerLost as exc:  # the rows not done say so
        broken = str(exc)
    except O3dGraspError:
        if not done:  # e.g. the scheduler went away before it took a part: a bad argument
            progress.close()
            raise
        broken = "the batch stopped: " + " ".join(str(sys.exc_info()[1]).split())
    except Exception as exc:  # noqa: BLE001 - the cluster went away: still write the summary
        broken = f"the batch stopped: {type(exc).__name__}: {' '.join(str(exc).split())}"
    rows = summary_rows(done, catalogue, broken=broken)
    if not interrupted:
        progress.finish(rows)
    progress.close()
    write_index(writer, rows, catalogue=catalogue.location, settings=describe(settings))
    outcomes.close()  # stops the cluster (already stopped when the loop ended by itself)
    if not args.quiet:
        _print_summary(rows, args, seconds=time.monotonic() - t0, interrupted=interrupted)
    if interrupted:
        print("o3dgrasp: interrupted; the summary lists the parts done", file=sys.stderr)
        return 130
    return 1 if any(r.status == "failed" for r in rows) else 0


def _print_summary(rows, args, *, seconds: float, interrupted: bool) -> None:
    counts = {s: sum(r.status == s for r in rows) for s in ("ok", "failed", "skipped")}
    where = f"on {args.scheduler}" if args.scheduler else "on this machine"
    head = "interrupted after" if interrupted else "done:"
    print(
        f"{head} {len(rows)} parts, {counts['ok']} ok, {counts['failed']} failed, "
        f"{counts['skipped']} skipped, in {seconds:.1f} s {where}"
    )
    failed = [r for r in rows if r.status == "failed"]
    for r in failed[:_FAILED_SHOWN]:
        print(f"  failed: {r.part}: {r.error}")
    out = args.out_dir.rstrip("/")
    if len(failed) > _FAILED_SHOWN:
        print(f"  … {len(failed) - _FAILED_SHOWN} more failed parts in {out}/catalogue.csv")
    print(f"wrote {out}/catalogue.csv, {out}/catalogue.json and {out}/index.html")
