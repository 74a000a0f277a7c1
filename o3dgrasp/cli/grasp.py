"""``o3dgrasp grasp``: grasps for a part and one or more grippers."""

from __future__ import annotations

import argparse
import logging
import sys
import time

from ..errors import InvalidInputError
from ._options import (
    add_grasp_options,
    add_motion_options,
    add_projection_options,
    add_source_options,
    add_viewer_options,
    grippers_with_motion,
    part_request,
    settings_from_args,
)

HELP = "generate and rank grasps on a part for one or more grippers"

_log = logging.getLogger(__name__)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "grasp",
        help=HELP,
        description=(
            "Project PART from six sides, compute the overlap, centre-of-gravity and "
            "smoothness heatmaps for each gripper, pick the best grasp per grid cell and "
            "rank them. Poses are written in the part file's own frame and units."
        ),
        epilog=(
            "example: o3dgrasp grasp samples/parts/plate_holes.stl "
            "--gripper samples/grippers/pad_small.toml --gripper samples/grippers/pad_large.toml "
            "--out grasps.json"
        ),
    )
    p.add_argument(
        "part",
        metavar="PART",
        help="part file: a mesh (STL, OBJ, PLY, OFF, GLB, GLTF), a STEP file, a one-sided scan "
        "(PLY without faces, PCD, XYZ, PTS, NPY) or a plugin's format",
    )
    p.add_argument(
        "--gripper",
        "-g",
        metavar="G.toml",
        action="append",
        required=True,
        help="gripper file (repeat for several; the best is selected)",
    )
    p.add_argument(
        "--out",
        "-o",
        metavar="FILE.json",
        help="write all grasps as JSON (atomically); - writes it to standard output, and the "
        "table to standard error",
    )
    add_projection_options(
        p, units_help="the part file's length unit (default: the unit a STEP file declares, else mm)"
    )
    add_source_options(p, what="PART")
    add_grasp_options(p)
    add_motion_options(p)
    p.add_argument(
        "--show", type=int, default=10, metavar="N", help="grasps shown in the table (default 10)"
    )
    rec = p.add_argument_group(
        "Rerun recording", "log every pipeline step for the Rerun viewer (docs/recording.md)"
    )
    rec.add_argument(
        "--rrd",
        metavar="FILE.rrd",
        help="write a recording file (atomically); open it with `rerun FILE.rrd`",
    )
    rec.add_argument(
        "--rrd-grasps",
        type=int,
        default=20,
        metavar="N",
        help="grasps per gripper drawn in full in 3-D (axes, approach, footprint); the "
        "others are points coloured by score (default 20)",
    )
    add_viewer_options(rec)
    p.add_argument(
        "--report",
        metavar="DIR",
        help="write PNGs of the selected gripper's heatmaps and ranked grasps per kept view",
    )
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from .._files import STDOUT, Outputs
    from ..document import result_to_dict
    from ..gripper import load_gripper
    from ..holding import check_mass_for_safety
    from ..outputs import render_part
    from ..part import load_part
    from ..pipeline import generate_grasps
    from ._progress import terminal_progress

    settings = settings_from_args(args)
    grippers = grippers_with_motion([load_gripper(g) for g in args.gripper], args)
    names = [g.name for g in grippers]
    if len(set(names)) != len(names):
        raise InvalidInputError(
            f"two grippers share a name ({', '.join(names)}); names must be unique"
        )
    to_stdout = args.out == STDOUT
    inputs = [args.part, *(f for g in grippers for f in g.files)]
    # One set of outputs: all checked before any work, written together at the end.
    with terminal_progress(quiet=args.quiet), Outputs(inputs=inputs) as outputs:
        out = outputs.file(args.out, "--out") if args.out and not to_stdout else None
        rrd = outputs.file(args.rrd, "--rrd") if args.rrd else None
        if args.connect:
            from ..recording import check_viewer_url

            check_viewer_url(args.connect)
        report = None
        if args.report:
            from ..figures import is_report_file, require_matplotlib

            require_matplotlib()
            report = outputs.folder(args.report, "--report", replaceable=is_report_file)
        part = load_part(part_request(args, args.part, pixel_size_mm=settings.pixel_size_mm))
        check_mass_for_safety(part, settings, min_safety=args.min_safety)
        if rrd is not None or args.spawn or args.connect:
            from ..recording import log_result, open_recording

            # Opened before the work, so that a viewer that cannot start fails fast.
            with open_recording(outputs, rrd, spawn=args.spawn, connect=args.connect) as rec:
                result = generate_grasps(part, grippers, settings)
                t0 = time.perf_counter()
                log_result(result, rec, detailed_grasps=args.rrd_grasps)
            _log.info("recording: logged and closed in %.3f s", time.perf_counter() - t0)
        else:
            result = generate_grasps(part, grippers, settings)
        files = render_part(result, picture=False, report=report is not None)
        if report is not None:
            outputs.stage_folder(report, files["report"])
        data = files["json"]
        if out is not None:
            outputs.stage(out, data)
        outputs.commit()
    if to_stdout:
        sys.stdout.write(data.decode("utf-8"))  # the JSON alone: the summary goes to stderr
        sys.stdout.flush()
    if not args.quiet:
        say = sys.stderr if to_stdout else sys.stdout
        summary = result_to_dict(result, max_grasps=args.show)
        holds = [[g.holds for g in r.grasps] for r in result.grippers]
        print_summary(
            summary, holds, show=args.show, out=None if to_stdout else args.out, file=say
        )
        if args.rrd:
            print(f"wrote {args.rrd}; look at every step with: {_viewer()} {args.rrd}", file=say)
        if args.report:
            print(f"wrote {len(files['report'])} PNGs to {args.report}", file=say)
    return 0


def _viewer() -> str:
    """How to call the Rerun viewer that came with rerun-sdk, from the user's shell."""
    import shutil
    from pathlib import Path

    beside = Path(sys.executable).with_name("rerun")
    if shutil.which("rerun") or not beside.is_file():
        return "rerun"
    try:
        return str(beside.relative_to(Path.cwd()))  # e.g. .venv/bin/rerun
    except ValueError:
        return str(beside)


def print_summary(
    doc: dict, holds: list[list[bool | None]], *, show: int, out: str | None, file=None
) -> None:
    """The short table a user reads: views, grippers with their scores, the best grasps.

    *doc* needs only each gripper's best *show* grasps (``result_to_dict(result,
    max_grasps=show)``); *holds* lists every grasp's ``holds``, per gripper, in its order.
    """
    file = file or sys.stdout

    def say(line: str = "") -> None:
        print(line, file=file)

    u, part = doc["units"], doc["part"]
    kind = "closed" if part["closed"] else "open"
    say(f"part: {part['path']} ({part['triangles']} triangles, {kind} mesh, units: {u})")
    kept = [v["name"] for v in doc["views"] if v["kept"]]
    dropped = [f"{v['name']} ({v['valid_pixels']} px)" for v in doc["views"] if not v["kept"]]
    say(
        f"views kept: {', '.join(kept)}" + (f"; discarded: {', '.join(dropped)}" if dropped else "")
    )
    if part["mass_kg"] is None:
        say("part mass unknown (open mesh): no safety factors; give --mass KG")
    else:
        say(f"part mass {part['mass_kg']:.3f} kg, weight {part['weight_n']:.2f} N")
    say("grippers (selection score = max of w_og*H_og + w_ow*H_ow):")
    for g, held in zip(doc["grippers"], holds, strict=True):
        mark = "*" if g["name"] == doc["selected_gripper"] else " "
        note = f"  - {g['note']}" if g.get("note") else ""
        say(
            f"  {mark} {g['name']:<16} {g['selection_score']:8.4f}  {len(held):4d} grasps,"
            f" {_count_holds(held)}{note}"
        )
    best = doc["grippers"][0]
    say(f"selected: {best['name']}")
    if not best["grasps"]:
        say("no grasp fits this part with the selected gripper")
    else:
        say(
            f"{'rank':>4}  {'score':>6}  {'view':<4}  {'position (' + u + ')':<30}  {'approach':<20}"
            f"  {'angle':>5}  {'overlap':>7}  {'sealed':>6}  {'safety':>6}  {'peel':>6}"
            f"  {'tol mm':>6}  holds"
        )
        for g in best["grasps"][:show]:
            pos = "(" + ", ".join(f"{x:8.3f}" for x in g["position"]) + ")"
            app = "(" + ", ".join(f"{x:5.2f}" for x in g["approach"]) + ")"
            pads = _sealed_text(g["pads"])
            say(
                f"{g['rank']:4d}  {g['score']:6.3f}  {g['view']:<4}  {pos:<30}  {app:<20}"
                f"  {g['angle_deg']:5.0f}  {g['overlap_gripper']:7.3f}  {pads:>6}"
                f"  {_number(g['safety_factor']):>6}  {_number(g['peel_safety']):>6}"
                f"  {_number(g.get('tolerance_mm')):>6}  {_yes_no(g['holds'])}"
            )
        more = len(holds[0]) - show
        if more > 0:
            say(f"  … {more} more" + (f" in {out}" if out else " (use --out FILE.json)"))
    if out:
        say(f"wrote {out}")


def _number(value: float | None) -> str:
    """A safety factor or tolerance in the table: two decimals, "–" when unknown."""
    return "–" if value is None else f"{value:.2f}"


def _yes_no(holds: bool | None) -> str:
    return "–" if holds is None else "yes" if holds else "NO"


def _sealed_text(pads: list[dict]) -> str:
    """Pads that seal, of the switched-on ones ("1/1"); a magnet's pads on ("on 1/1")."""
    on = [p for p in pads if p["on"]]
    if pads and pads[0]["sealed"] is None:
        return f"on {len(on)}/{len(pads)}"
    return f"{sum(bool(p['sealed']) for p in pads)}/{len(pads)}"


def _count_holds(holds: list[bool | None]) -> str:
    """How many grasps hold, in words ("963 hold", "holding unknown")."""
    known = [h for h in holds if h is not None]
    if len(known) < len(holds):
        return f"{sum(known)} hold, {len(holds) - len(known)} unknown (no mass)"
    return f"{sum(known)} hold"
