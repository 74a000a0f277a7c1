"""``o3dgrasp evaluate``: heatmaps against measured vacuum pressure (paper 5.2, Table 1)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ._lab import Loader, add_geometry_options, add_set_arguments, parse_sets, settings_from

HELP = "correlate a heatmap with measured vacuum pressure (the paper's Table 1)"
# The keys of o3dgrasp.lab.HEATMAPS (not imported here: it needs numpy).
HEATMAP_NAMES = ("H_o", "H_og", "H_ow", "H_cog", "H_s", "roughness_mm", "H_c")
#: The names --heatmap took before the heatmaps had one name each; still accepted.
FORMER_HEATMAP_NAMES = {
    "overlap": "H_o",
    "overlap_gripper": "H_og",
    "overlap_workpiece": "H_ow",
    "cog": "H_cog",
    "smoothness": "H_s",
    "roughness": "roughness_mm",
    "combined": "H_c",
}
TABLE_FORMATS = {".md": "md", ".csv": "csv", ".json": "json"}


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "evaluate",
        help=HELP,
        description=(
            "Sample a heatmap (bilinear) at the measured points and correlate it with the "
            "mean measured pressure: n, Pearson r with its p-value, Spearman rho, maximum "
            "pressure and maximum overlap, as in the paper's Table 1. Give one PART with "
            "--gripper and --measurements, or several sets (--set PART GRIPPER CSV, or "
            "PART:GRIPPER:CSV) for the whole table with its average row. The measurement CSV has x, y (optionally z) in "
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
        type=_heatmap_name,
        choices=HEATMAP_NAMES,
        default="H_o",
        help="the heatmap to correlate (default H_o, the overlap, as in the paper)",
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


def _heatmap_name(text: str) -> str:
    return FORMER_HEATMAP_NAMES.get(text, text)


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
    from .._files import Outputs

    triples = parse_sets(args, "evaluate")
    settings = settings_from(args)
    with Outputs(inputs=[path for triple in triples for path in triple]) as outputs:
        written = _evaluate(args, triples, settings=settings, outputs=outputs)
        outputs.commit()
    if not args.quiet:
        for path in written:
            print(f"wrote {path}")
    return 0


def _evaluate(args: argparse.Namespace, triples, *, settings, outputs) -> list[Path]:
    """Check the outputs, evaluate every set, print the table and stage the files."""
    from .. import lab
    from ..errors import InvalidInputError

    table_path, table_format = None, None
    if args.out:
        suffix = Path(args.out).suffix.lower()
        if suffix not in TABLE_FORMATS:
            raise InvalidInputError(
                f"{args.out}: the table format comes from the suffix: .md, .csv or .json"
            )
        table_format = TABLE_FORMATS[suffix]
        table_path = outputs.file(args.out, "--out")
    plot_paths = [] if args.no_plots else _plot_paths(triples, args.plots)
    plot_paths = [outputs.file(path, "--plots") for path in plot_paths]
    if plot_paths:
        from ..figures import require_matplotlib

        require_matplotlib()

    # The measurement files first: a bad one fails in a moment, before any projection.
    loader = Loader(args, settings)
    measured = [lab.read_measurements(t[2], mm_per_unit=loader.mm_per_unit(t[0])) for t in triples]
    evaluations = [
        lab.evaluate(
            loader.result(part_path, gripper_path), m, view=args.view, heatmap=args.heatmap
        )
        for (part_path, gripper_path, _), m in zip(triples, measured, strict=True)
    ]

    # Everything is staged, and committed together by the caller: no partial output.
    if plot_paths:
        from ..figures import scatter_png

        for path, e in zip(plot_paths, evaluations, strict=True):
            outputs.stage(path, scatter_png(e))
    rows = [e.row() for e in evaluations]
    if table_path is not None:
        outputs.stage(table_path, lab.format_table(rows, table_format).encode("utf-8"))

    if not args.quiet:
        label = lab.HEATMAPS[args.heatmap].label
        print(f"heatmap: {label}, view {args.view}; pressure = mean of the repeats")
        print(lab.format_table(rows, "text"), end="")
        print(
            "max overlap: 255 x max(w_og*H_og + w_ow*H_ow) over the part, Table 1's scale "
            f"(255 x {settings.weights.og:g} = {255 * settings.weights.og:g}: full fit)"
        )
    return [*plot_paths, *([table_path] if table_path is not None else [])]
