"""Options shared by several subcommands, defined once so their help and defaults agree.

Defaults and choices come from :mod:`o3dgrasp.settings` (the library's own), and
:func:`settings_from_args` is the one place the CLI builds a
:class:`~o3dgrasp.settings.Settings`.  Nothing heavy is imported here: ``o3dgrasp --help``
imports this module.
"""

from __future__ import annotations

import argparse

from ..errors import InvalidInputError
from ..settings import (
    COG_MODES,
    DEFAULT_VIEWER_URL,
    OVERLAP_MODES,
    SMOOTHNESS_MODES,
    UNITS_TO_MM,
    VIEW_AXES,
    Settings,
    Weights,
)

__all__ = [
    "add_grasp_options",
    "add_heatmap_options",
    "add_mass_option",
    "add_motion_options",
    "add_projection_options",
    "add_source_options",
    "add_viewer_options",
    "grippers_with_motion",
    "part_request",
    "settings_from_args",
]

_DEFAULT = Settings()

#: option dest -> Settings field, for every option :func:`settings_from_args` reads.
_FIELDS = {
    "pixel_size": "pixel_size_mm",
    "grid": "grid_mm",
    "pick_tolerance": "pick_tolerance",
    "views": "view_axes",
    "min_view_fraction": "min_view_fraction",
    "cog": "cog_mode",
    "overlap": "overlap_mode",
    "smoothness": "smoothness_mode",
    "max_grasps": "max_grasps",
    "angle_step": "angle_step_deg",
    "density": "density_g_cm3",
    "mass": "mass_kg",
    "accel": "accel_m_s2",
    "min_safety": "min_safety",
    "min_tolerance": "min_tolerance_mm",
    "pose_error": "pose_error_mm",
}


def settings_from_args(args: argparse.Namespace) -> Settings:
    """The :class:`Settings` of the options a command defines; the others keep their defaults.

    Raises
    ------
    InvalidInputError
        A value out of range (one line naming the setting).
    """
    # An option left out (None) keeps the library's default.
    values = {
        field: getattr(args, dest)
        for dest, field in _FIELDS.items()
        if getattr(args, dest, None) is not None
    }
    try:
        weights = getattr(args, "weights", None)
        if weights:
            values["weights"] = Weights.parse(weights)
        return Settings(**values)
    except InvalidInputError as exc:
        # Say it in the words the user typed: `--max-grasps`, not the field `max_grasps`.
        text = str(exc).replace("`weights.", "`--weights ")
        for dest, field in _FIELDS.items():
            text = text.replace(f"`{field}`", f"`--{dest.replace('_', '-')}`")
        raise InvalidInputError(text) from None


def _weights_text(weights: Weights) -> str:
    return ",".join(f"{k}={v:g}" for k, v in weights.as_dict().items())


def add_projection_options(p: argparse.ArgumentParser, *, units_help: str) -> None:
    """How the part file is read and projected: --units, --body, --pixel-size, --views,
    --min-view-fraction."""
    # None: the unit a STEP file declares, else mm (o3dgrasp.part.load_part).
    p.add_argument("--units", choices=tuple(UNITS_TO_MM), default=None, help=units_help)
    p.add_argument(
        "--body",
        metavar="NAME|INDEX",
        help="which body of a part file that holds several (a STEP assembly's part by its "
        "name, or any file's body by its index, largest first); without it such a file is "
        "an error that lists its bodies",
    )
    p.add_argument(
        "--pixel-size",
        type=float,
        default=_DEFAULT.pixel_size_mm,
        metavar="MM",
        help=f"projection pixel size in mm (default {_DEFAULT.pixel_size_mm:g})",
    )
    p.add_argument(
        "--views",
        choices=VIEW_AXES,
        default=_DEFAULT.view_axes,
        help=f"view axes: the part's principal frame or the file's own axes "
        f"(default {_DEFAULT.view_axes})",
    )
    p.add_argument(
        "--min-view-fraction",
        type=float,
        default=_DEFAULT.min_view_fraction,
        metavar="F",
        help="discard views with fewer valid pixels than F x the largest view's "
        f"(default {_DEFAULT.min_view_fraction:g})",
    )


def add_heatmap_options(p: argparse.ArgumentParser, *, weights: bool = True) -> None:
    """How the heatmaps are computed and fused: --cog, --smoothness and (*weights*) --weights."""
    if weights:
        p.add_argument(
            "--weights",
            metavar="og=..,ow=..,cog=..,s=..",
            help=f"heatmap weights (default {_weights_text(_DEFAULT.weights)})",
        )
    p.add_argument(
        "--cog",
        choices=COG_MODES,
        default=_DEFAULT.cog_mode,
        help="centre of gravity: 3-D centre of mass or the paper's pixel centroid "
        f"(default {_DEFAULT.cog_mode})",
    )
    p.add_argument(
        "--overlap",
        choices=OVERLAP_MODES,
        default=_DEFAULT.overlap_mode,
        help="overlap H_o: material within the gripper's compliance of the contact height, "
        f"or at any height as in the paper (default {_DEFAULT.overlap_mode})",
    )
    p.add_argument(
        "--smoothness",
        choices=SMOOTHNESS_MODES,
        default=_DEFAULT.smoothness_mode,
        help="smoothness: RMS plane residual or the paper's mean height difference "
        f"(default {_DEFAULT.smoothness_mode})",
    )


def add_mass_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--mass",
        type=float,
        metavar="KG",
        help="part mass, instead of volume x density (needed for open meshes such as scans)",
    )


def add_motion_options(p: argparse.ArgumentParser) -> None:
    """--approach-distance and --retreat-distance: the straight moves, for every gripper."""
    # Not imported from o3dgrasp.gripper, which imports numpy: `o3dgrasp --help` stays light.
    for move, verb in (("approach", "before"), ("retreat", "after")):
        p.add_argument(
            f"--{move}-distance",
            type=float,
            metavar="MM",
            help=f"straight move along the approach axis {verb} each grasp, mm, for every "
            f"gripper (default: the gripper file's `{move}_distance`, else 50)",
        )


def grippers_with_motion(grippers: list, args: argparse.Namespace) -> list:
    """*grippers* with the approach and retreat distances the options give (if any).

    Raises
    ------
    InvalidInputError
        A distance that is negative or not finite.
    """
    import dataclasses

    from .. import _checks

    changes = {
        f"{move}_distance_mm": _checks.number(
            f"--{move}-distance", getattr(args, f"{move}_distance"), low=0.0
        )
        for move in ("approach", "retreat")
        if getattr(args, f"{move}_distance", None) is not None
    }
    return [dataclasses.replace(g, **changes) for g in grippers] if changes else grippers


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


def add_grasp_options(p: argparse.ArgumentParser) -> None:
    """The grasp grid, orientations, mass and safety options of every command that grasps."""
    d = _DEFAULT
    p.add_argument(
        "--grid",
        type=_grid,
        default=d.grid_mm,
        metavar="MM|WxH",
        help=f"grasp grid cell in mm (default {d.grid_mm[0]:g})",
    )
    p.add_argument(
        "--pick-tolerance",
        type=float,
        default=d.pick_tolerance,
        metavar="FRACTION",
        help=(
            "a cell's grasp is the middle of its candidates within this fraction of the "
            f"largest possible H_c of the cell's best (default {d.pick_tolerance:g}; 0: the "
            "best pixel)"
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
        default=d.density_g_cm3,
        metavar="G_CM3",
        help=f"part material density for its mass (default {d.density_g_cm3:g}, steel)",
    )
    add_mass_option(p)
    p.add_argument(
        "--accel",
        type=float,
        default=d.accel_m_s2,
        metavar="M_S2",
        help=f"robot acceleration added to gravity in the safety factor (default {d.accel_m_s2:g})",
    )
    p.add_argument(
        "--min-safety",
        type=float,
        metavar="F",
        help="grasps whose holding force / load or peel safety is below F do not hold and "
        f"are ranked last (default {d.min_safety:g}; needs the part's mass)",
    )
    p.add_argument(
        "--min-tolerance",
        type=float,
        metavar="MM",
        help="drop grasps whose pose tolerance (the TCP offset in any direction that keeps "
        f"the pads' overlap and no collision) is below MM (default {d.min_tolerance_mm:g})",
    )
    p.add_argument(
        "--pose-error",
        type=float,
        metavar="MM",
        help="how far the robot may place the TCP off the grasp: a grasp holds only if its "
        "pose tolerance is at least this (default "
        f"{d.pose_error_mm:g}; 0: the grasp's own verdict)",
    )


def _key_value(text: str) -> tuple[str, str]:
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    return key.strip(), value.strip()


#: The request's fields in the words of the command line, for its messages.
_REQUEST_OPTIONS = {
    "`options`": "--source-option",
    "`units`": "--units",
    "`source`": "--source",
    "`body`": "--body",
    "`pixel_size_mm`": "--pixel-size",
}


def part_request(args: argparse.Namespace, path: str, *, pixel_size_mm: float | None = None):
    """The :class:`~o3dgrasp.part.PartRequest` of *path* from a command's options (those it
    has of --units, --source, --source-option, --body), checked once; a bad one is one
    line in the options' words."""
    from ..part import PartRequest

    how = {
        "units": getattr(args, "units", None),
        "source": getattr(args, "source", None),
        "options": getattr(args, "source_option", None) or (),
        "body": getattr(args, "body", None),
        **({} if pixel_size_mm is None else {"pixel_size_mm": pixel_size_mm}),
    }
    try:
        return PartRequest(path, **how)
    except InvalidInputError as exc:
        text = str(exc)
        for field_name, option in _REQUEST_OPTIONS.items():
            text = text.replace(field_name, option)
        raise InvalidInputError(text) from None


def add_source_options(p: argparse.ArgumentParser, *, what: str) -> None:
    """--source and --source-option: how *what* (e.g. "PART", "every part") is read."""
    p.add_argument(
        "--source",
        metavar="NAME",
        help=f"read {what} with this geometry source (default: the first that accepts the "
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


def add_viewer_options(group) -> None:
    """--spawn and --connect: stream a recording to a live Rerun viewer."""
    group.add_argument(
        "--spawn", action="store_true", help="start a local Rerun viewer and stream to it"
    )
    group.add_argument(
        "--connect",
        nargs="?",
        const=DEFAULT_VIEWER_URL,
        metavar="URL",
        help=f"stream to a running Rerun viewer (default URL {DEFAULT_VIEWER_URL})",
    )


def xyz(text: str) -> tuple[float, float, float]:
    """``X,Y,Z``: three numbers (argparse type)."""
    try:
        values = tuple(float(w) for w in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 3:
        raise argparse.ArgumentTypeError(f"expected X,Y,Z, got {text!r}")
    return values  # type: ignore[return-value]


def finish_outputs(outputs, args: argparse.Namespace, *, out, rrd, record, data: bytes) -> None:
    """The end of a command that writes a document and may record: *record(rec)* into the
    recording (``--rrd``, ``--spawn``, ``--connect``), *data* staged at ``--out``, then
    everything written together (atomically)."""
    if rrd is not None or args.spawn or args.connect:
        from ..recording import open_recording

        with open_recording(outputs, rrd, spawn=args.spawn, connect=args.connect) as rec:
            record(rec)
    if out is not None:
        outputs.stage(out, data)
    outputs.commit()


def picks_recorder(result):
    """The recording of a pick check, for :func:`finish_outputs`."""

    def record(rec) -> None:
        from ..recording import log_picks

        log_picks(result, rec)

    return record


def say_written(args: argparse.Namespace, *, to_stdout: bool, file, also=()) -> None:
    """The lines naming what was written: ``--out``, the files *also* names, ``--rrd``."""
    if args.out and not to_stdout:
        print(f"wrote {args.out}", file=file)
    for path in also:
        print(f"wrote {path}", file=file)
    if args.rrd:
        print(f"wrote {args.rrd}; look at it with: rerun {args.rrd}", file=file)
