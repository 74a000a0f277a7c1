"""Benchmark o3dgrasp: per-stage and whole-process times, and peak memory.

Each configuration runs in a fresh subprocess (so its peak RSS is its own), repeats the
work ``--runs`` times and reports the median.  The whole-process figure times the real
``o3dgrasp grasp`` command, start-up and imports included.  Open3D's ray casting and
scipy.fft use every core (``os.cpu_count()``, printed with the table).

    python tools/bench.py                    # print the tables
    python tools/bench.py --write            # also update docs/performance.md
    python tools/bench.py --step             # only the STEP loading section

The STEP section loads two generated STEP files (tools/make_step_samples.py, cached in
/tmp): a single part of about 60 kB and a plate with 440 drilled holes (880 cylindrical
faces), each with ``load_part`` in a fresh process after the imports.

    python tools/bench.py --batch            # only the catalogue section (o3dgrasp batch)

The catalogue section builds a catalogue of the sample STL parts and generated variants
(in /tmp, not committed) and times, with two grippers: a shell loop of ``o3dgrasp grasp``
processes, ``o3dgrasp batch`` with 2 and 1 workers, a re-run with nothing changed, and the
engine's overhead per part against the same work in a plain loop in one process.

    python tools/bench.py --pick             # only the bin-picking section (o3dgrasp pick)
    python tools/bench.py --model-free       # only the model-free section (pick --model-free)

The bin-picking section drops 10 sample parts into a bin (o3dgrasp.testing.bins, cached in
/tmp), scans it at 1 point/mm², gives each part 1,000 grasps and times ``check_picks`` (every
grasp of every instance) in a process that has loaded the scene.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

# This file is the command line: its flags, which section runs, and writing the sections'
# tables into docs/performance.md; each section's work and table are in tools/bench_*.py.
sys.path.insert(0, str(Path(__file__).resolve().parent))  # tools/ is no package: its siblings
from bench_batch import BATCH_PIXEL_MM, batch_api_worker, batch_loop_worker, batch_section
from bench_common import ROOT
from bench_locate import (
    LOCATE_BINS,
    LOCATE_INSTANCES,
    RECIPE_BINS,
    RECIPE_BUDGET_S,
    locate_section,
    locate_worker,
    recipe_worker,
)
from bench_panels import panel_sweep
from bench_pick import pick_section, pick_worker
from bench_stages import CONFIGS, stages_section, worker
from bench_step import step_section, step_worker

DOC = ROOT / "docs/performance.md"
#: Each section's block in DOC, which ``--write`` replaces.
BEGIN, END = "<!-- bench:begin -->", "<!-- bench:end -->"
STEP_BEGIN, STEP_END = "<!-- bench-step:begin -->", "<!-- bench-step:end -->"
PANEL_BEGIN, PANEL_END = "<!-- bench-panel:begin -->", "<!-- bench-panel:end -->"
BATCH_BEGIN, BATCH_END = "<!-- bench-batch:begin -->", "<!-- bench-batch:end -->"
PICK_BEGIN, PICK_END = "<!-- bench-pick:begin -->", "<!-- bench-pick:end -->"
LOCATE_BEGIN, LOCATE_END = "<!-- bench-locate:begin -->", "<!-- bench-locate:end -->"
MODELFREE_BEGIN, MODELFREE_END = "<!-- bench-modelfree:begin -->", "<!-- bench-modelfree:end -->"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--runs", type=int, help="repeats per figure (median; default 5, for --locate 3)"
    )
    parser.add_argument(
        "--only", action="append", choices=list(CONFIGS), help="run only these configurations"
    )
    parser.add_argument(
        "--write", action="store_true", help=f"update the table in {DOC.relative_to(ROOT)}"
    )
    parser.add_argument("--step", action="store_true", help="only the STEP loading section")
    parser.add_argument("--panels", action="store_true", help="only the big-panel sweep")
    parser.add_argument("--batch", action="store_true", help="only the catalogue section")
    parser.add_argument(
        "--batch-pixel", type=float, default=BATCH_PIXEL_MM, metavar="MM",
        help=f"pixel size of the catalogue section (default {BATCH_PIXEL_MM:g})",
    )
    parser.add_argument(
        "--batch-runs", type=int, default=2, metavar="N",
        help="repeats of the catalogue section's batch runs, the fastest kept (default 2)",
    )
    parser.add_argument("--pick", action="store_true", help="only the bin-picking section")
    parser.add_argument("--locate", action="store_true", help="only the locating section")
    parser.add_argument(
        "--locate-bins", type=int, default=LOCATE_BINS, metavar="N",
        help=f"bins of the locating section, seeds 0 .. N-1 (default {LOCATE_BINS})",
    )
    parser.add_argument(
        "--locate-instances", type=int, default=LOCATE_INSTANCES, metavar="K",
        help=f"parts per bin (default {LOCATE_INSTANCES})",
    )
    parser.add_argument(
        "--recipe-bins", type=int, default=RECIPE_BINS, metavar="N",
        help="run Open3D's registration recipe on the first N of those bins, once each "
        f"(default {RECIPE_BINS}; 0: not at all)",
    )
    parser.add_argument(
        "--recipe-budget", type=float, default=RECIPE_BUDGET_S, metavar="S",
        help="the recipe starts no registration after S seconds in a bin "
        f"(default {RECIPE_BUDGET_S:g})",
    )
    parser.add_argument(
        "--model-free", action="store_true", help="only the model-free picking section"
    )
    parser.add_argument(
        "--model-free-bins", type=int, default=20, metavar="N",
        help="bins of the model-free section, seeds 0 .. N-1 (default 20)",
    )  # fmt: skip
    parser.add_argument("--locate-worker", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--recipe-worker", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--pick-worker", help=argparse.SUPPRESS)
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    parser.add_argument("--step-worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--batch-loop", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--batch-api", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.runs is None:
        args.runs = 3 if args.locate or args.locate_worker is not None else 5
    if args.locate_worker is not None:
        print(json.dumps(locate_worker(args.locate_worker, args.locate_instances, args.runs)))
        return 0
    if args.recipe_worker is not None:
        out = recipe_worker(args.recipe_worker, args.locate_instances, args.recipe_budget)
        print(json.dumps(out))
        return 0
    if args.model_free:
        from bench_modelfree import section as model_free_section

        text = model_free_section(args.model_free_bins)
        print(text)
        if args.write:
            _write_block(text, MODELFREE_BEGIN, MODELFREE_END)
        return 0
    if args.locate:
        section, ok = locate_section(
            runs=args.runs, bins=args.locate_bins, instances=args.locate_instances,
            recipe_bins=min(args.recipe_bins, args.locate_bins), recipe_budget_s=args.recipe_budget,
        )  # fmt: skip
        print(section)
        if args.write and ok:
            _write_block(section, LOCATE_BEGIN, LOCATE_END)
        elif args.write:
            print(f"not written to {DOC.relative_to(ROOT)}: some bins failed (see above)")
        return 0 if ok else 1
    if args.batch_loop:
        print(json.dumps(batch_loop_worker(args.batch_pixel)))
        return 0
    if args.pick_worker:
        print(json.dumps(pick_worker(args.pick_worker, args.runs)))
        return 0
    if args.pick:
        section = pick_section(args.runs)
        print(section)
        if args.write:
            _write_block(section, PICK_BEGIN, PICK_END)
        return 0
    if args.batch_api:
        print(json.dumps(batch_api_worker(args.batch_pixel)))
        return 0
    if args.batch:
        section = batch_section(args.batch_pixel, runs=args.batch_runs)
        print(section)
        if args.write:
            _write_block(section, BATCH_BEGIN, BATCH_END)
        return 0
    if args.worker is not None:
        print(json.dumps(worker(args.worker, args.runs)))
        return 0
    if args.step_worker:
        print(json.dumps(step_worker(args.runs)))
        return 0
    if args.panels:
        panels = panel_sweep(args.runs)
        print(panels)
        if args.write:
            _write_block(panels, PANEL_BEGIN, PANEL_END)
        return 0
    step = step_section(args.runs)
    print(step)
    if args.write:
        _write_block(step, STEP_BEGIN, STEP_END)
    if args.step:
        return 0
    text = stages_section(args.only or CONFIGS, args.runs)
    print(text)
    if args.write:
        _write_block(text, BEGIN, END)
    return 0


def _write_block(text: str, begin: str, end: str) -> None:
    doc = DOC.read_text()
    pattern = re.compile(re.escape(begin) + ".*?" + re.escape(end), re.DOTALL)
    if not pattern.search(doc):
        raise SystemExit(f"{DOC}: no {begin} … {end} block to update")
    DOC.write_text(pattern.sub(lambda _: f"{begin}\n{text}\n{end}", doc))
    print(f"updated {DOC.relative_to(ROOT)}")


if __name__ == "__main__":
    sys.exit(main())
