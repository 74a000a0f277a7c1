"""Options and helpers shared by the lab commands (grid, evaluate, fit-weights).

Nothing heavy is imported at module level: ``o3dgrasp --help`` imports this module.
"""

from __future__ import annotations

import argparse

from ..errors import InvalidInputError
from ._options import add_heatmap_options, add_mass_option, add_projection_options

VIEW_NAMES = ("+z", "-z", "+x", "-x", "+y", "-y")  # o3dgrasp.projection.VIEW_NAMES


def add_geometry_options(
    p: argparse.ArgumentParser, *, weights: bool = True, heatmaps: bool = True
) -> None:
    """The options that decide how the part is projected and (*heatmaps*) its heatmaps
    computed, with (*weights*) or without --weights."""
    p.add_argument(
        "--view",
        choices=VIEW_NAMES,
        default="+z",
        help="the view the measurement points lie on (default +z, the top view)",
    )
    add_projection_options(
        p, units_help="the part file's length unit; CSV coordinates are in it too (default mm)"
    )
    add_mass_option(p)
    if heatmaps:
        add_heatmap_options(p, weights=weights)


def settings_from(args: argparse.Namespace, *, weights=None):
    from ..settings import Settings, Weights

    if weights is None:
        weights = Weights.parse(args.weights) if getattr(args, "weights", None) else Weights()
    return Settings(
        pixel_size_mm=args.pixel_size,
        weights=weights,
        views=args.views,
        min_view_fraction=args.min_view_fraction,
        cog=getattr(args, "cog", "mass"),
        smoothness=getattr(args, "smoothness", "plane"),
        mass_kg=args.mass,
    )


def add_set_arguments(p: argparse.ArgumentParser) -> None:
    """The measurement sets: PART with --gripper and --measurements, or PART:GRIPPER:CSV …
    (read back by :func:`parse_sets`)."""
    p.add_argument(
        "sets",
        nargs="+",
        metavar="PART | PART:GRIPPER:CSV",
        help="the part (with --gripper and --measurements), or measurement sets",
    )
    p.add_argument("--gripper", "-g", metavar="G.toml", help="gripper file (with one PART)")
    p.add_argument("--measurements", "-m", metavar="CSV", help="measurement file (with one PART)")


def parse_sets(args: argparse.Namespace, command: str) -> list[tuple[str, str, str]]:
    """``(part, gripper, csv)`` triples from ``PART --gripper G --measurements CSV`` or
    from ``PART:GRIPPER:CSV`` arguments."""
    single = args.gripper is not None or args.measurements is not None
    if single:
        if args.gripper is None or args.measurements is None:
            raise InvalidInputError(f"{command}: give both --gripper and --measurements")
        if len(args.sets) != 1:
            raise InvalidInputError(
                f"{command}: with --gripper and --measurements give one PART "
                f"(got {len(args.sets)}); for several use PART:GRIPPER:CSV"
            )
        return [(args.sets[0], args.gripper, args.measurements)]
    triples = []
    for text in args.sets:
        fields = text.split(":")
        if len(fields) != 3 or not all(fields):
            raise InvalidInputError(
                f"{command}: {text!r} is not PART:GRIPPER:CSV "
                "(or give one PART with --gripper and --measurements)"
            )
        triples.append(tuple(fields))
    return triples


class Loader:
    """Loads parts, grippers and grasp results once each (several sets may share them)."""

    def __init__(self, args: argparse.Namespace, settings) -> None:
        self.args = args
        self.settings = settings
        self._parts: dict = {}
        self._grippers: dict = {}
        self._views: dict = {}
        self._results: dict = {}

    def part(self, path: str):
        from ..part import load_part

        if path not in self._parts:
            self._parts[path] = load_part(path, units=self.args.units)
        return self._parts[path]

    def gripper(self, path: str):
        from ..gripper import load_gripper

        if path not in self._grippers:
            self._grippers[path] = load_gripper(path)
        return self._grippers[path]

    def result(self, part_path: str, gripper_path: str):
        """The grasp result of one part with one gripper (projections shared per part)."""
        from ..pipeline import generate_grasps
        from ..projection import project_part

        key = (part_path, gripper_path)
        if key not in self._results:
            part = self.part(part_path)
            if part_path not in self._views:
                s = self.settings
                self._views[part_path] = project_part(
                    part,
                    pixel_size_mm=s.pixel_size_mm,
                    views=s.views,
                    min_view_fraction=s.min_view_fraction,
                )
            self._results[key] = generate_grasps(
                part, [self.gripper(gripper_path)], self.settings, views=self._views[part_path]
            )
        return self._results[key]
