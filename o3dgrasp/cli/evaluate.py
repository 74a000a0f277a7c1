"""``o3dgrasp evaluate``: heatmaps against measured vacuum pressure (paper 5.2, Table 1)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ._lab import Loader, add_geometry_options, add_set_arguments, parse_sets, settings_from

HELP = "correlate a heatmap with measured vacuum pressure (the paper's Table 1)"
# The keys of o3dgrasp.lab.HEATMAPS (not imported here: it needs numpy).
HEATMAP_NAMES = (
    "overlap",
    "overlap_gripper",
    "overlap_workpiece",
    "cog",
    "smoothness",
    "roughness",
    "combined",
)
TABLE_FORMATS = {".md": "md", ".csv": "csv", ".json": "json"}


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "evaluate",
        help=HELP,
        description=(
            "Sample a heatmap (bilinear) at the measured points and correlate it with the "
            "mean measured pressure: n, Pearson r with its p-value, Spearman rho, maximum "
            "pressure and maximum overlap, as in the paper's Table 1. Give one PART with "
            "--gripper and --measurements, or several PART:GRIPPER:CSV sets for the whole "
            "table with its average row. The measurement CSV has x, y (optionally z) in "
            "the part file's frame and units and one or more pressure columns p1, p2, ... "
            "(the repeats, averaged). See docs/lab.md."
        ),
        epilog=(
            "example: o3dgrasp evaluate samples/parts/hex_plate.stl "
            "--gripper samples/grippers/pad_small.toml "
            "--measurements samples/measurements/hex_plate_pad_small.csv"
        ),
    )
    add_set_arguments(p)
    p.add_argument(
        "--heatmap",
        choices=HEATMAP_NAMES,
        default="overlap",
        help="the heatmap to correlate (default overlap, H_o, as in the paper)",
    )
    p.add_argument(
        "--out",
        "-o",
        metavar="TABLE.md|.csv|.json",
        help="write the table (format from the suffix, atomically)",
    )
    plots = p.add_mutually_exclusive_group()
    plots.add_argument(
        "--plots",
        metavar="DIR",
        help="write the scatter plots here (default: beside each measurement file)",
    )
    plots.add_argument("--no-plots", action="store_true", help="write no scatter plots")
    add_geometry_options(p)
    p.set_defaults(run=run)


def _plot_paths(triples, plots_dir: str | None) -> list[Path]:
    paths = []
    for _, gripper, csv_path in triples:
        csv_p = Path(csv_path)
        folder = Path(plots_dir) if plots_dir else csv_p.parent
        paths.append(folder / f"{csv_p.stem}_scatter.png")
    if len(set(paths)) != len(paths):  # the same file measured with two grippers, say
        paths = [
            p.with_name(f"{p.stem.removesuffix('_scatter')}_{i}_{Path(t[1]).stem}_scatter.png")
            for i, (p, t) in enumerate(zip(paths, triples, strict=True), start=1)
        ]
    return paths


def run(args: argparse.Namespace) -> int:
    from .. import lab
    from ..errors import InvalidInputError
    from ..io import check_writable, write_atomic
    from ..settings import UNITS_TO_MM

    triples = parse_sets(args, "evaluate")
    settings = settings_from(args)
    table_format = None
    if args.out:
        suffix = Path(args.out).suffix.lower()
        if suffix not in TABLE_FORMATS:
            raise InvalidInputError(
                f"{args.out}: the table format comes from the suffix: .md, .csv or .json"
            )
        table_format = TABLE_FORMATS[suffix]
        check_writable(args.out)
    plot_paths = [] if args.no_plots else _plot_paths(triples, args.plots)
    for path in plot_paths:
        check_writable(path)
    if plot_paths:
        from ..report import require_matplotlib

        require_matplotlib()

    # The measurement files first: a bad one fails in a moment, before any projection.
    measured = [lab.read_measurements(t[2], mm_per_unit=UNITS_TO_MM[args.units]) for t in triples]
    loader = Loader(args, settings)
    evaluations = [
        lab.evaluate(
            loader.result(part_path, gripper_path), m, view=args.view, heatmap=args.heatmap
        )
        for (part_path, gripper_path, _), m in zip(triples, measured, strict=True)
    ]

    # Everything is computed before the first file is written: no partial output.
    files: list[tuple[Path, bytes]] = []
    if plot_paths:
        from ..report import scatter_png

        files += [(p, scatter_png(e)) for p, e in zip(plot_paths, evaluations, strict=True)]
    rows = [e.row() for e in evaluations]
    if table_format:
        files.append((Path(args.out), lab.format_table(rows, table_format).encode("utf-8")))
    for path, data in files:
        write_atomic(path, data)

    if not args.quiet:
        label = lab.HEATMAPS[args.heatmap].label
        print(f"heatmap: {label}, view {args.view}; pressure = mean of the repeats")
        print(lab.format_table(rows, "text"), end="")
        print(
            "max overlap: 255 x max(w_og*H_og + w_ow*H_ow) over the part, Table 1's scale "
            f"(255 x {settings.weights.og:g} = {255 * settings.weights.og:g}: full fit)"
        )
        for path, _ in files:
            print(f"wrote {path}")
    return 0
