"""The main section of tools/bench.py: for each configuration, the pipeline's stage times
in one process (``--worker``), the whole ``o3dgrasp grasp`` process, peak memory, and the
transform counts of the orientation table.
"""

from __future__ import annotations

import json
import platform
import statistics
import sys
import tempfile
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from bench_common import BENCH, CACHE, GRIPPERS, PARTS, Machine, run_child, timed


@dataclass(frozen=True)
class Config:
    part: str  # a sample part's name, or "scan": a one-sided scan of plate_holes
    grippers: tuple[str, ...]
    pixel_mm: float = 1.0
    angle_step_deg: float | None = None
    cli: bool = False  # also time the whole `o3dgrasp grasp` process
    record: bool = False  # with a Rerun recording (--rrd)


PADS, CUPS_MAGNET = ("pad_small", "pad_large"), ("cups_4", "magnet_rect")
CONFIGS = {
    "plate, 2 pads, 1.0 mm": Config("plate_holes", PADS, cli=True),
    "plate, 2 pads, 1.0 mm, --rrd": Config("plate_holes", PADS, cli=True, record=True),
    "plate, 2 pads, 0.5 mm": Config("plate_holes", PADS, 0.5, cli=True),
    "plate, cups + magnet, 1.0 mm, 15°": Config("plate_holes", CUPS_MAGNET, 1.0, 15.0, cli=True),
    "plate, cups + magnet, 1.0 mm, 1 angle": Config("plate_holes", CUPS_MAGNET, 1.0, 360.0),
    "ribbed plate, cups + magnet, 1.0 mm, 15°": Config("ribbed_plate", CUPS_MAGNET, 1.0, 15.0),
    "ribbed plate, cups + magnet, 1.0 mm, 1 angle": Config("ribbed_plate", CUPS_MAGNET, 1.0, 360.0),
    "scan of plate (200 k points), 2 pads, 1.0 mm": Config("scan", PADS, cli=True),
}
SCAN_POINTS = 200_000
SCAN_FILE = CACHE / f"plate_holes_scan_{SCAN_POINTS}.ply"


def make_scan() -> Path:
    """A one-sided scan of plate_holes with about SCAN_POINTS points (cached in /tmp)."""
    import numpy as np

    from o3dgrasp import load_part
    from o3dgrasp.testing.scans import synthetic_scan, write_cloud

    if not SCAN_FILE.exists():
        part = load_part(PARTS / "plate_holes.stl")
        v, t = part.vertices_mm, part.triangles
        normal = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
        top_mm2 = 0.5 * float(np.clip(normal[:, 2], 0, None).sum())
        points, _ = synthetic_scan(
            v, t, points_per_mm2=SCAN_POINTS * 0.99 / top_mm2
        )  # +1 % outliers
        SCAN_FILE.parent.mkdir(exist_ok=True)
        write_cloud(SCAN_FILE, points)
    return SCAN_FILE


def _part_file_and_mass(part_name: str) -> tuple[Path, float | None]:
    """The file to load; a scan is an open mesh, so it gets the CAD part's mass."""
    if part_name != "scan":
        return PARTS / f"{part_name}.stl", None
    from o3dgrasp import load_part
    from o3dgrasp.holding import part_mass_kg

    return make_scan(), part_mass_kg(load_part(PARTS / "plate_holes.stl"), density_g_cm3=7.85)


def _counting(module, name: str, counts: dict) -> None:
    original = getattr(module, name)

    def wrapper(*args, **kwargs):
        counts[name] = counts.get(name, 0) + 1
        return original(*args, **kwargs)

    setattr(module, name, wrapper)


def worker(config: str, runs: int) -> dict:
    """Run the pipeline stages in this process; return median stage times and peak RSS."""
    import resource

    from o3dgrasp import Settings, generate_grasps, heatmaps, load_gripper, load_part, spectra
    from o3dgrasp._files import write_atomic
    from o3dgrasp.document import document_bytes

    c = CONFIGS[config]
    path, mass = _part_file_and_mass(c.part)
    pixel = c.pixel_mm
    grippers = [load_gripper(GRIPPERS / f"{g}.toml") for g in c.grippers]
    settings = Settings(pixel_size_mm=pixel, angle_step_deg=c.angle_step_deg, mass_kg=mass)
    out = Path(tempfile.mkdtemp()) / "grasps.json"
    generate_grasps(load_part(path, pixel_size_mm=pixel), grippers, settings)  # warm-up
    counts: dict[str, int] = {}
    # Each module's own calls (heatmaps' plane moments, the spectra module's correlations).
    for module in (heatmaps, spectra):
        for name in ("part_spectra", "_kernel_spectra", "_inverse_crop"):
            _counting(module, name, counts)
    stages: dict[str, list[float]] = {}
    rrd = out.with_suffix(".rrd")
    for _ in range(runs):
        counts.clear()
        t0 = time.perf_counter()
        part = load_part(path, pixel_size_mm=pixel)
        t1 = time.perf_counter()
        if c.record:
            from o3dgrasp._files import Outputs
            from o3dgrasp.recording import log_result, open_recording

            with Outputs() as outputs:
                with open_recording(outputs, outputs.file(rrd, "--rrd")) as rec:
                    result = generate_grasps(part, grippers, settings)
                    t_log = time.perf_counter()
                    log_result(result, rec)
                outputs.commit()  # closing wrote the file, this renames it: all in "recording"
            result.timings_s["recording"] = time.perf_counter() - t_log
        else:
            result = generate_grasps(part, grippers, settings)
        t2 = time.perf_counter()
        write_atomic(out, document_bytes(result))
        t3 = time.perf_counter()
        for name, value in [("load", t1 - t0), *result.timings_s.items(), ("output", t3 - t2)]:
            stages.setdefault(name, []).append(value)
        stages.setdefault("generate_grasps", []).append(t2 - t1)
        summary = {
            "grasps": [len(r.grasps) for r in result.grippers],
            "angles": sum(len(r.angles_deg) for r in result.grippers),
            "views": sum(v.kept for v in result.views),
        }
        del result  # one result alive at a time, as in the CLI
    return {
        **summary,
        "median_s": {k: statistics.median(v) for k, v in stages.items()},
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "part_transforms": counts.get("part_spectra", 0),
        "kernel_transforms": counts.get("_kernel_spectra", 0),
        "inverse_transforms": counts.get("_inverse_crop", 0),
    }


def run_cli(config: str, runs: int) -> dict:
    c = CONFIGS[config]
    path, mass = _part_file_and_mass(c.part)
    out = Path(tempfile.mkdtemp()) / "grasps.json"
    exe = [sys.executable, "-m", "o3dgrasp", "-q", "grasp", str(path)]
    exe += ["--pixel-size", str(c.pixel_mm), "--out", str(out)]
    if mass:
        exe += ["--mass", str(mass)]
    if c.angle_step_deg:
        exe += ["--angle-step", str(c.angle_step_deg)]
    if c.record:
        exe += ["--rrd", str(out.with_suffix(".rrd"))]
    for g in c.grippers:
        exe += ["--gripper", str(GRIPPERS / f"{g}.toml")]
    walls, peaks = [], []
    for _ in range(runs):
        wall, _, peak = timed(exe)
        walls.append(wall)
        peaks.append(peak)
    return {"wall_s": statistics.median(walls), "peak_rss_mb": max(peaks)}


def tables(rows: dict, cli: dict, help_s: float, runs: int, machine: Machine) -> str:
    stage_names = ["load", "raycast", "heatmaps", "grasps", "output", "generate_grasps"]
    lines = [
        (
            f"{machine.line(', all used by Open3D and scipy.fft')}, "
            f"Python {platform.python_version()}; median of {runs} runs. Parts from samples/parts/ "
            "(plate_holes: 300 x 200 x 2 mm, 6 holes; ribbed_plate: 200 x 150 mm, three 6 mm ribs)."
        ),
        "",
        "| configuration | "
        + " | ".join(stage_names)
        + " | whole `o3dgrasp grasp` | peak RSS | grasps |",
        "|---|" + "---|" * (len(stage_names) + 3),
    ]
    for name, r in rows.items():
        m = r["median_s"]
        cells = [f"{m[s] * 1000:.0f} ms" for s in stage_names]
        whole = f"{cli[name]['wall_s']:.2f} s" if name in cli else "–"
        peak = max(r["peak_rss_mb"], cli.get(name, {}).get("peak_rss_mb", 0))
        lines.append(
            f"| {name} | "
            + " | ".join(cells)
            + f" | {whole} | {peak:.0f} MB | {' + '.join(map(str, r['grasps']))} |"
        )
    off, on = cli.get("plate, 2 pads, 1.0 mm"), cli.get("plate, 2 pads, 1.0 mm, --rrd")
    if off and on:
        logged = rows["plate, 2 pads, 1.0 mm, --rrd"]["median_s"]["recording"]
        lines += [
            "",
            (
                f"Rerun recording (`--rrd`, docs/recording.md): whole run {off['wall_s']:.2f} s -> "
                f"{on['wall_s']:.2f} s ({100 * (on['wall_s'] / off['wall_s'] - 1):+.0f} %, allowed +50 %);"
                f" logging and writing the file take {logged * 1000:.0f} ms, the rest is importing rerun."
            ),
        ]
    lines += [
        "",
        "Orientation (cups_4: 90° symmetric, 6 angles; magnet_rect: 180°, 12 angles):",
        "",
    ]
    lines += [
        "| part | angles | views | part transforms | kernel transforms | inverse transforms | heatmaps | per extra angle |"
    ]
    lines += ["|---|---|---|---|---|---|---|---|"]
    for part in ("plate", "ribbed plate"):
        many, one = (
            rows.get(f"{part}, cups + magnet, 1.0 mm, 15°"),
            rows.get(f"{part}, cups + magnet, 1.0 mm, 1 angle"),
        )
        if not (many and one):
            continue
        extra = (many["median_s"]["heatmaps"] - one["median_s"]["heatmaps"]) / max(
            many["angles"] - one["angles"], 1
        )
        lines.append(
            f"| {part} | {many['angles']} | {many['views']} | {many['part_transforms']} | {many['kernel_transforms']}"
            f" | {many['inverse_transforms']} | {many['median_s']['heatmaps'] * 1000:.0f} ms"
            f" | {extra * 1000:.1f} ms ({extra / many['views'] * 1000:.1f} ms per view) |"
        )
    lines += ["", f"`o3dgrasp --help`: {help_s * 1000:.0f} ms."]
    return "\n".join(lines)


def stages_section(names: Iterable[str], runs: int) -> str:
    """The section's tables: each configuration of *names* in its own process."""
    machine = Machine()
    rows, cli = {}, {}
    for name in names:
        _, out = run_child([sys.executable, str(BENCH), "--worker", name, "--runs", str(runs)])
        rows[name] = json.loads(out)
        if CONFIGS[name].cli:
            cli[name] = run_cli(name, runs)
    help_s = statistics.median(
        run_child([sys.executable, "-m", "o3dgrasp", "--help"])[0] for _ in range(runs)
    )
    return tables(rows, cli, help_s, runs, machine)
