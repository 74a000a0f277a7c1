"""``o3dgrasp grasp``: grasps for a part and one or more grippers."""

from __future__ import annotations

import argparse
import sys

from ..errors import InvalidInputError
from ._options import add_heatmap_options, add_mass_option, add_projection_options

HELP = "generate and rank grasps on a part for one or more grippers"


def _grid(text: str) -> tuple[float, float]:
    parts = text.lower().replace("x", ",").split(",")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected MM or WxH in mm, got {text!r}") from None
    if len(values) == 1:
        values = values * 2
    if len(values) != 2:
        raise argparse.ArgumentTypeError(f"expected MM or WxH in mm, got {text!r}")
    return values


def _key_value(text: str) -> tuple[str, str]:
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    return key.strip(), value.strip()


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
        help="part file: a mesh (STL, OBJ, PLY, OFF, GLB, GLTF), a one-sided scan "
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
    p.add_argument("--out", "-o", metavar="FILE.json", help="write all grasps as JSON (atomically)")
    add_projection_options(p, units_help="the part file's length unit (default mm)")
    p.add_argument(
        "--source",
        metavar="NAME",
        help="read PART with this geometry source (default: the first that accepts the "
        "file; 'o3dgrasp sources' lists them)",
    )
    p.add_argument(
        "--source-option",
        metavar="KEY=VALUE",
        action="append",
        default=[],
        type=_key_value,
        help="option for the geometry source, e.g. sensor=-z for a scan (repeatable)",
    )
    p.add_argument(
        "--grid",
        type=_grid,
        default=(10.0, 10.0),
        metavar="MM|WxH",
        help="grasp grid cell in mm (default 10)",
    )
    p.add_argument(
        "--pick-tolerance",
        type=float,
        default=0.0025,
        metavar="FRACTION",
        help=(
            "a cell's grasp is the middle of its candidates within this fraction of the "
            "largest possible H_c of the cell's best (default 0.0025; 0: the best pixel)"
        ),
    )
    add_heatmap_options(p)
    p.add_argument("--max-grasps", type=int, metavar="N", help="keep at most N grasps per gripper")
    p.add_argument(
        "--angle-step",
        type=float,
        metavar="DEG",
        help="step between gripper orientations (default: the gripper's own angle_step, else 15)",
    )
    p.add_argument(
        "--density",
        type=float,
        default=7.85,
        metavar="G_CM3",
        help="part material density for its mass (default 7.85, steel)",
    )
    add_mass_option(p)
    p.add_argument(
        "--accel",
        type=float,
        default=0.0,
        metavar="M_S2",
        help="robot acceleration added to gravity in the safety factor (default 0)",
    )
    p.add_argument(
        "--min-safety",
        type=float,
        default=2.0,
        metavar="F",
        help="grasps with holding force / load below F are flagged and ranked last (default 2)",
    )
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
        "--spawn", action="store_true", help="start a local Rerun viewer and stream to it"
    )
    rec.add_argument(
        "--connect",
        nargs="?",
        const="rerun+http://127.0.0.1:9876/proxy",
        metavar="URL",
        help="stream to a running Rerun viewer (default URL rerun+http://127.0.0.1:9876/proxy)",
    )
    p.add_argument(
        "--report",
        metavar="DIR",
        help="write PNGs of the selected gripper's heatmaps and ranked grasps per kept view",
    )
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from ..gripper import load_gripper
    from ..io import check_writable, result_to_dict, write_json
    from ..part import load_part
    from ..pipeline import generate_grasps
    from ..settings import Settings, Weights

    weights = Weights.parse(args.weights) if args.weights else Weights()
    if args.max_grasps is not None and args.max_grasps < 1:
        raise InvalidInputError(f"--max-grasps must be >= 1, got {args.max_grasps}")
    settings = Settings(
        pixel_size_mm=args.pixel_size,
        grid_mm=args.grid,
        pick_tolerance=args.pick_tolerance,
        weights=weights,
        views=args.views,
        min_view_fraction=args.min_view_fraction,
        cog=args.cog,
        smoothness=args.smoothness,
        max_grasps=args.max_grasps,
        angle_step_deg=args.angle_step,
        density_g_cm3=args.density,
        mass_kg=args.mass,
        accel_m_s2=args.accel,
        min_safety=args.min_safety,
    )
    if args.out:
        check_writable(args.out)
    if args.rrd:
        check_writable(args.rrd)
    if args.connect:
        from ..recording import check_viewer_url

        check_viewer_url(args.connect)
    if args.report:
        from ..report import check_report_dir

        check_report_dir(args.report)
    grippers = [load_gripper(g) for g in args.gripper]
    names = [g.name for g in grippers]
    if len(set(names)) != len(names):
        raise InvalidInputError(
            f"two grippers share a name ({', '.join(names)}); names must be unique"
        )
    options = dict(args.source_option)
    if len(options) != len(args.source_option):
        raise InvalidInputError("--source-option: a key is given twice")
    part = load_part(
        args.part,
        units=args.units,
        source=args.source,
        pixel_size_mm=settings.pixel_size_mm,
        options=options,
    )
    if args.rrd or args.spawn or args.connect:
        from ..recording import open_recording

        with open_recording(args.rrd, spawn=args.spawn, connect=args.connect) as rec:
            result = generate_grasps(part, grippers, settings, recording=rec)
    else:
        result = generate_grasps(part, grippers, settings)
    document = result_to_dict(result)
    pictures = {}
    if args.report:
        from ..report import report_pngs

        pictures = report_pngs(result)  # drawn before anything is written
    if args.out:
        write_json(args.out, document)
    if args.report:
        from ..report import write_report

        write_report(args.report, pictures)
    if not args.quiet:
        print_summary(document, show=args.show, out=args.out)
        if args.rrd:
            print(f"wrote {args.rrd}; look at every step with: {_viewer()} {args.rrd}")
        if args.report:
            print(f"wrote {len(pictures)} PNGs to {args.report}")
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


def print_summary(doc: dict, *, show: int, out: str | None, file=None) -> None:
    """The short table a user reads: views, grippers with their scores, the best grasps."""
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
    say(f"part mass {part['mass_kg']:.3f} kg, weight {part['weight_n']:.2f} N")
    say("grippers (selection score = max of w_og*H_og + w_ow*H_ow):")
    for g in doc["grippers"]:
        mark = "*" if g["name"] == doc["selected_gripper"] else " "
        holding = sum(x["holds"] for x in g["grasps"])
        note = f"  - {g['note']}" if g.get("note") else ""
        say(
            f"  {mark} {g['name']:<16} {g['selection_score']:8.4f}  {len(g['grasps']):4d} grasps,"
            f" {holding} hold{note}"
        )
    best = doc["grippers"][0]
    say(f"selected: {best['name']}")
    if not best["grasps"]:
        say("no grasp fits this part with the selected gripper")
    else:
        say(
            f"{'rank':>4}  {'score':>6}  {'view':<4}  {'position (' + u + ')':<30}  {'approach':<20}"
            f"  {'angle':>5}  {'overlap':>7}  {'pads on':>7}  {'safety':>6}  holds"
        )
        for g in best["grasps"][:show]:
            pos = "(" + ", ".join(f"{x:8.3f}" for x in g["position"]) + ")"
            app = "(" + ", ".join(f"{x:5.2f}" for x in g["approach"]) + ")"
            pads = f"{sum(p['on'] for p in g['pads'])}/{len(g['pads'])}"
            say(
                f"{g['rank']:4d}  {g['score']:6.3f}  {g['view']:<4}  {pos:<30}  {app:<20}"
                f"  {g['angle_deg']:5.0f}  {g['overlap_gripper']:7.3f}  {pads:>7}"
                f"  {g['safety_factor']:6.2f}  {'yes' if g['holds'] else 'NO'}"
            )
        more = len(best["grasps"]) - show
        if more > 0:
            say(f"  … {more} more" + (f" in {out}" if out else " (use --out FILE.json)"))
    if out:
        say(f"wrote {out}")
