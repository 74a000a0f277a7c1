"""Options and helpers shared by the lab commands (grid, evaluate, fit-weights).

Nothing heavy is imported at module level: ``o3dgrasp --help`` imports this module.
"""

from __future__ import annotations

import argparse

from ..errors import InvalidInputError
from ..settings import VIEW_NAMES
from ._options import (
    add_heatmap_options,
    add_mass_option,
    add_projection_options,
    part_request,
    settings_from_args,
)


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
        p,
        units_help="the part file's length unit; CSV coordinates are in it too (default: the "
        "unit a STEP file declares, else mm)",
    )
    add_mass_option(p)
    if heatmaps:
        add_heatmap_options(p, weights=weights)


def settings_from(args: argparse.Namespace, *, weights=None):
    """The run's Settings (:func:`settings_from_args`), with *weights* instead of --weights."""
    import dataclasses

    settings = settings_from_args(args)
    return dataclasses.replace(settings, weights=weights) if weights is not None else settings


def add_set_arguments(p: argparse.ArgumentParser) -> None:
    """The measurement sets: PART with --gripper and --measurements, --set PART GRIPPER CSV
    (repeatable), or PART:GRIPPER:CSV … (read back by :func:`parse_sets`)."""
    p.add_argument(
        "sets",
        nargs="*",
        metavar="PART | PART:GRIPPER:CSV",
        help="the part (with --gripper and --measurements), or measurement sets",
    )
    p.add_argument("--gripper", "-g", metavar="G.toml", help="gripper file (with one PART)")
    p.add_argument("--measurements", "-m", metavar="CSV", help="measurement file (with one PART)")
    p.add_argument(
        "--set",
        nargs=3,
        action="append",
        dest="measurement_sets",
        metavar=("PART", "GRIPPER", "CSV"),
        help="a measurement set: part, gripper file and measurement CSV (repeat for more); "
        "paths may hold ':'",
    )


def split_colon_set(text: str, command: str) -> tuple[str, str, str]:
    """``PART:GRIPPER:CSV`` as three paths, each of which may start with a Windows drive.

    A one-letter field followed by a field that starts with ``\\`` or ``/`` is a drive
    (``C:\\parts\\a.stl``), not two fields; anything that does not then come out as three
    non-empty paths is refused with a pointer to ``--set``, never guessed at.
    """
    pieces = text.split(":")
    fields: list[str] = []
    k = 0
    while k < len(pieces):
        piece = pieces[k]
        is_drive = len(piece) == 1 and piece.isascii() and piece.isalpha()
        if is_drive and k + 1 < len(pieces) and pieces[k + 1][:1] in ("\\", "/"):
            fields.append(f"{piece}:{pieces[k + 1]}")
            k += 2
        else:
            fields.append(piece)
            k += 1
    if len(fields) != 3 or not all(fields):
        raise InvalidInputError(
            f"{command}: {text!r} is not PART:GRIPPER:CSV (for paths that hold ':' use "
            "--set PART GRIPPER CSV, or give one PART with --gripper and --measurements)"
        )
    return fields[0], fields[1], fields[2]


def parse_sets(args: argparse.Namespace, command: str) -> list[tuple[str, str, str]]:
    """``(part, gripper, csv)`` triples from ``PART --gripper G --measurements CSV``, from
    ``PART:GRIPPER:CSV`` arguments and from ``--set PART GRIPPER CSV`` options, in that order."""
    single = args.gripper is not None or args.measurements is not None
    if single:
        if args.gripper is None or args.measurements is None:
            raise InvalidInputError(f"{command}: give both --gripper and --measurements")
        if len(args.sets) != 1:
            raise InvalidInputError(
                f"{command}: with --gripper and --measurements give one PART "
                f"(got {len(args.sets)}); for several use --set PART GRIPPER CSV"
            )
        triples = [(args.sets[0], args.gripper, args.measurements)]
    else:
        triples = [split_colon_set(text, command) for text in args.sets]
    for fields in args.measurement_sets or ():
        if not all(fields):
            raise InvalidInputError(f"{command}: --set needs three non-empty paths, got {fields}")
        triples.append((fields[0], fields[1], fields[2]))
    if not triples:
        raise InvalidInputError(
            f"{command}: give a PART with --gripper and --measurements, or measurement sets "
            "(--set PART GRIPPER CSV or PART:GRIPPER:CSV)"
        )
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
            self._parts[path] = load_part(part_request(self.args, path))
        return self._parts[path]

    def mm_per_unit(self, path: str) -> float:
        """Millimetres per unit of the part file (its CSV files are in its unit)."""
        from ..settings import UNITS_TO_MM

        if self.args.units is not None:
            return UNITS_TO_MM[self.args.units]
        return self.part(path).mm_per_unit  # the unit the file declares, else mm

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
                    view_axes=s.view_axes,
                    min_view_fraction=s.min_view_fraction,
                )
            self._results[key] = generate_grasps(
                part, [self.gripper(gripper_path)], self.settings, views=self._views[part_path]
            )
        return self._results[key]
