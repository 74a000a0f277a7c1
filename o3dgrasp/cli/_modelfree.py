"""``o3dgrasp pick --model-free``: grasps on the bin's scan itself, no poses and no CAD."""

from __future__ import annotations

import argparse
import logging
import math
import sys
import time

_log = logging.getLogger(__name__)

#: The options only --model-free reads, as the command line spells them.
_OWN = {"thickness": "--thickness", "density": "--density", "pixel_size": "--pixel-size", "grid": "--grid"}
_DENSITY = 7.85


def add_model_free_options(p: argparse.ArgumentParser) -> None:
    from ._options import _grid

    g = p.add_argument_group("model-free picking (--model-free)")
    g.add_argument(
        "--thickness",
        type=float,
        metavar="MM",
        help="the sheets' thickness (the thickest, with mixed parts): with --density the mass "
        "of a region; without it every region's mass is unknown (holds null)",
    )
    g.add_argument(
        "--density",
        type=float,
        metavar="G_CM3",
        help=f"the sheets' density (default {_DENSITY:g}, steel)",
    )
    g.add_argument(
        "--pixel-size",
        type=float,
        metavar="MM",
        help="grasp heatmaps' pixel on each region, as for 'o3dgrasp grasp' (default 1)",
    )
    g.add_argument(
        "--grid",
        type=_grid,
        metavar="MM|WxH",
        help="grasp grid cell, as for 'o3dgrasp grasp' (default 10)",
    )


def check_not_model_free(args: argparse.Namespace) -> None:
    """The model-free options are errors without --model-free."""
    from ..errors import InvalidInputError

    for name, option in _OWN.items():
        if getattr(args, name) is not None:
            raise InvalidInputError(f"`{option}` is an option of --model-free picking")


def _settings(args: argparse.Namespace, pick):
    from ..errors import InvalidInputError
    from ..picking.modelfree import ModelFreeSettings

    def positive(value, option):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise InvalidInputError(f"`{option}` must be a positive number, got {value:g}")
        return value

    thickness = positive(args.thickness, "--thickness")
    density = positive(args.density, "--density")
    pixel = positive(args.pixel_size, "--pixel-size")
    grid = args.grid or (10.0, 10.0)
    for value in grid:
        positive(value, "--grid")
    return ModelFreeSettings(
        pick, thickness_mm=thickness, density_g_cm3=density or _DENSITY,
        pixel_size_mm=pixel or 1.0, grid_mm=tuple(grid),
    )  # fmt: skip


def run_model_free(args: argparse.Namespace, pick) -> int:
    from .._files import STDOUT, Outputs
    from ..document import picks_bytes
    from ..errors import InvalidInputError
    from ..gripper import load_gripper
    from ..picking.inputs import parse_bin, read_scan
    from ..picking.modelfree import model_free_picks
    from ._options import finish_outputs, picks_recorder, say_written

    if args.poses_out:
        raise InvalidInputError("`--poses-out` writes what --grasps located: give --grasps")
    if not args.gripper:
        raise InvalidInputError("--model-free needs at least one gripper file: -g G.toml")
    if not args.bin:
        raise InvalidInputError(
            "--model-free needs --bin BOX|MESH: the floor is never grasped, and the scan "
            "misses the bin's inner walls"
        )
    settings = _settings(args, pick)
    grippers = [load_gripper(g) for g in args.gripper]
    names = [g.name for g in grippers]
    if len(set(names)) != len(names):
        raise InvalidInputError(f"two grippers share a name ({', '.join(names)}); names must be unique")
    units = args.scan_units or "mm"
    to_stdout = args.out == STDOUT
    inputs = [args.scene, *(f for g in grippers for f in g.files)]
    with Outputs(inputs=inputs) as outputs:
        out = outputs.file(args.out, "--out") if args.out and not to_stdout else None
        rrd = outputs.file(args.rrd, "--rrd") if args.rrd else None
        if args.connect:
            from ..recording import check_viewer_url

            check_viewer_url(args.connect)
        bin_geometry = parse_bin(args.bin, units=units)
        if bin_geometry.path:
            outputs.add_inputs([bin_geometry.path])
        scan = read_scan(args.scene, units=units)
        t0 = time.perf_counter()
        result = model_free_picks(scan, grippers, bin_geometry=bin_geometry, settings=settings,
                                  units=units, scan_path=args.scene)  # fmt: skip
        _log.info("model-free picking in %.3f s: %s", time.perf_counter() - t0,
                  ", ".join(f"{k} {v * 1000:.0f} ms" for k, v in result.timings_s.items()))  # fmt: skip
        data = picks_bytes(result)
        finish_outputs(outputs, args, out=out, rrd=rrd, data=data,
                       record=picks_recorder(result.pick))  # fmt: skip
    if to_stdout:
        sys.stdout.write(data.decode("utf-8"))
        sys.stdout.flush()
    if not args.quiet:
        say = sys.stderr if to_stdout else sys.stdout
        print_model_free_summary(result, settings, file=say)
        say_written(args, to_stdout=to_stdout, file=say)
    return 0



def print_model_free_summary(result, settings, *, file=None) -> None:
    """The scan, the mass rule, then one line per region in pick order."""
    file = file or sys.stdout
    pick = result.pick
    scene = pick.scene

    def say(line: str = "") -> None:
        print(line, file=file)

    s = pick.settings
    where = "far above (orthographic)" if s.sensor_mm is None else (
        "at (" + ", ".join(f"{x:g}" for x in s.sensor_mm) + ") mm")  # fmt: skip
    say(f"scan: {scene.scan_path} ({len(scene.scan_mm)} points; range image "
        f"{pick.pixel_mm:.2g} mm pixels; sensor {where})")  # fmt: skip
    if settings.thickness_mm is None:
        say("mass: unknown (no --thickness): no grasp is free unless --allow-unknown-holds")
    else:
        say(f"mass: a bounded part is a sheet {settings.thickness_mm:g} mm thick of "
            f"{settings.density_g_cm3:g} g/cm³ (a bent one, regions joined at creases, twice its "
            "seen area)")  # fmt: skip
    bounded = sum(r.bounded for r in result.regions)
    parts = len({r.part for r in result.regions})
    say(f"regions: {len(result.regions)} in {parts} parts ({bounded} regions of bounded parts)")
    picked = {i: n + 1 for n, i in enumerate(pick.order)}
    rows = [*pick.order, *(i for i in range(len(scene.instances)) if i not in picked)]
    width = max([9, *(len(i.id) for i in scene.instances)])
    say(f"{'pick':>4}  {'region':<{width}}  {'area mm²':>8}  {'bounded':>7}  {'mass kg':>7}  "
        f"{'grasps':>6}  {'free':>5}  {'tilt':>5}  {'covered':>7}  {'collision':>9}  "
        f"{'holds':>5}  best free grasp")  # fmt: skip
    for i in rows:
        inst, p = scene.instances[i], pick.instances[i]
        region, mass = result.regions[i], result.mass_kg[i]
        r = p.rejected()
        if len(p.free):
            k = p.free[0]
            best = (f"#{inst.rank[k]} {inst.grippers[inst.gripper_index[k]].name} "
                    f"(score {inst.score[k]:.3f}, tilt {p.tilt_deg[k]:.0f}°)")  # fmt: skip
        else:
            best = "no free grasp" if inst.count or mass is not None else "mass unknown"
        m = "–" if mass is None else f"{mass:.3f}"
        say(f"{picked.get(i, '–'):>4}  {inst.id:<{width}}  {region.area_mm2:8.0f}  "
            f"{'yes' if region.bounded else 'no':>7}  {m:>7}  {inst.count:6d}  {len(p.free):5d}  "
            f"{r['tilt']:5d}  {r['covered']:7d}  {r['collision']:9d}  {r['holds']:5d}  {best}")  # fmt: skip
    if not pick.order:
        say("no region has a free grasp")
