"""Options shared by several subcommands, defined once so their help and defaults agree.

Nothing heavy is imported here: ``o3dgrasp --help`` imports this module.
"""

from __future__ import annotations

import argparse


def add_projection_options(p: argparse.ArgumentParser, *, units_help: str) -> None:
    """How the part file is read and projected: --units, --pixel-size, --views, --min-view-fraction."""
    p.add_argument("--units", choices=("mm", "m", "in"), default="mm", help=units_help)
    p.add_argument(
        "--pixel-size",
        type=float,
        default=1.0,
        metavar="MM",
        help="projection pixel size in mm (default 1.0)",
    )
    p.add_argument(
        "--views",
        choices=("principal", "world"),
        default="principal",
        help="view axes: the part's principal frame (default) or the file's own axes",
    )
    p.add_argument(
        "--min-view-fraction",
        type=float,
        default=0.6,
        metavar="F",
        help="discard views with fewer valid pixels than F x the largest view's (default 0.6)",
    )


def add_heatmap_options(p: argparse.ArgumentParser, *, weights: bool = True) -> None:
    """How the heatmaps are computed and fused: --cog, --smoothness and (*weights*) --weights."""
    if weights:
        p.add_argument(
            "--weights",
            metavar="og=..,ow=..,cog=..,s=..",
            help="heatmap weights (default og=1.8,ow=0.01,cog=1.5,s=0.5)",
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


def add_mass_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--mass",
        type=float,
        metavar="KG",
        help="part mass, instead of volume x density (needed for open meshes such as scans)",
    )
