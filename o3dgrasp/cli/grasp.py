"""``o3dgrasp grasp``: grasps for a part and one or more grippers."""

from __future__ import annotations

import argparse
import sys

from ..errors import InvalidInputError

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
    p.add_argument(
        "--units",
        choices=("mm", "m", "in"),
        default="mm",
        help="the part file's length unit (default mm)",
    )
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
        "--pixel-size",
        type=float,
        default=1.0,
        metavar="MM",
        help="projection pixel size in mm (default 1.0)",
    )
    p.add_argument(
        "--grid",
        type=_grid,
        default=(10.0, 10.0),
        metavar="MM|WxH",
        help="grasp grid cell in mm (default 10)",
    )
    p.add_argument(
        "--views",
        choices=("principal", "world"),
        default="principal",
        help="view axes: the part's principal frame (default) or the file's own axes",
    )
    p.add_argument(
        "--weights",
        metavar="og=..,ow=..,cog=..,s=..",
        help="heatmap weights (default og=1.8,ow=0.01,cog=1.5,s=0.5)",
    )
    p.add_argument("--max-grasps", type=int, metavar="N", help="keep at most N grasps per gripper")
    p.add_argument(
        "--min-view-fraction",
        type=float,
        default=0.6,
        metavar="F",
        help="discard views with fewer valid pixels than F x the largest view's (default 0.6)",
    )
    p.add_argument(
        "--cog",
        choices=("mass", "projection"),
        default="mass",
        help="centre of gravity: 3-D centre of mass (default) or the paper's pixel centroid",
    )
    p.add_argument(
        "--smoothness",
        choices=("plane", "paper"),
        default="plane",
        help="smoothness: RMS plane residual (default) or the paper's mean height difference",
    )
    p.add_argument(
        "--show", type=int, default=10, metavar="N", help="grasps shown in the table (default 10)"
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
        weights=weights,
        views=args.views,
        min_view_fraction=args.min_view_fraction,
        cog=args.cog,
        smoothness=args.smoothness,
        max_grasps=args.max_grasps,
    )
    if args.out:
        check_writable(args.out)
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
    result = generate_grasps(part, grippers, settings)
    document = result_to_dict(result)
    if args.out:
        write_json(args.out, document)
    if not args.quiet:
        print_summary(document, show=args.show, out=args.out)
    return 0


def print_summary(doc: dict, *, show: int, out: str | None, file=None) -> None:
    file = file or sys.stdout
    u = doc["units"]
    part = doc["part"]
    w = print
    w(
        f"part: {part['path']} ({part['triangles']} triangles, {'closed' if part['closed'] else 'open'} mesh, units: {u})",
        file=file,
    )
    kept = [v["name"] for v in doc["views"] if v["kept"]]
    dropped = [f"{v['name']} ({v['valid_pixels']} px)" for v in doc["views"] if not v["kept"]]
    w(
        f"views kept: {', '.join(kept)}"
        + (f"; discarded: {', '.join(dropped)}" if dropped else ""),
        file=file,
    )
    w("grippers (selection score = max of w_og*H_og + w_ow*H_ow):", file=file)
    for g in doc["grippers"]:
        mark = "*" if g["name"] == doc["selected_gripper"] else " "
        note = f"  - {g['note']}" if g.get("note") else ""
        w(
            f"  {mark} {g['name']:<16} {g['selection_score']:8.4f}  {len(g['grasps']):4d} grasps{note}",
            file=file,
        )
    best = doc["grippers"][0]
    w(f"selected: {best['name']}", file=file)
    if not best["grasps"]:
        w("no grasp fits this part with the selected gripper", file=file)
    else:
        w(
            f"{'rank':>4}  {'score':>6}  {'view':<4}  {'position (' + u + ')':<30}  {'approach':<22}  {'overlap':>7}",
            file=file,
        )
        for g in best["grasps"][:show]:
            pos = "(" + ", ".join(f"{x:8.3f}" for x in g["position"]) + ")"
            app = "(" + ", ".join(f"{x:5.2f}" for x in g["approach"]) + ")"
            w(
                f"{g['rank']:4d}  {g['score']:6.3f}  {g['view']:<4}  {pos:<30}  {app:<22}  {g['overlap_gripper']:7.3f}",
                file=file,
            )
        more = len(best["grasps"]) - show
        if more > 0:
            w(f"  … {more} more" + (f" in {out}" if out else " (use --out FILE.json)"), file=file)
    if out:
        w(f"wrote {out}", file=file)
