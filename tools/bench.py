"""Benchmark o3dgrasp: per-stage and whole-process times, and peak memory.

Each configuration runs in a fresh subprocess (so its peak RSS is its own), repeats the
work ``--runs`` times and reports the median.  The whole-process figure times the real
``o3dgrasp grasp`` command, start-up and imports included.  Open3D's ray casting and
scipy.fft use every core (``os.cpu_count()``, printed with the table).

    python tools/bench.py                    # print the tables
    python tools/bench.py --write            # also update docs/performance.md
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PARTS = ROOT / "samples/parts"
GRIPPERS = ROOT / "samples/grippers"
DOC = ROOT / "docs/performance.md"
BEGIN, END = "<!-- bench:begin -->", "<!-- bench:end -->"

# name: (part, grippers, pixel size, angle step or None, whole-process CLI timing too,
#        record to Rerun too)
CONFIGS = {
    "plate, 2 pads, 1.0 mm": ("plate_holes", ["pad_small", "pad_large"], 1.0, None, True),
    "plate, 2 pads, 1.0 mm, --rrd": (
        "plate_holes",
        ["pad_small", "pad_large"],
        1.0,
        None,
        True,
        True,
    ),
    "plate, 2 pads, 0.5 mm": ("plate_holes", ["pad_small", "pad_large"], 0.5, None, True),
    "plate, cups + magnet, 1.0 mm, 15°": (
        "plate_holes",
        ["cups_4", "magnet_rect"],
        1.0,
        15.0,
        True,
    ),
    "plate, cups + magnet, 1.0 mm, 1 angle": (
        "plate_holes",
        ["cups_4", "magnet_rect"],
        1.0,
        360.0,
        False,
    ),
    "ribbed plate, cups + magnet, 1.0 mm, 15°": (
        "ribbed_plate",
        ["cups_4", "magnet_rect"],
        1.0,
        15.0,
        False,
    ),
    "ribbed plate, cups + magnet, 1.0 mm, 1 angle": (
        "ribbed_plate",
        ["cups_4", "magnet_rect"],
        1.0,
        360.0,
        False,
    ),
}


def _counting(module, name: str, counts: dict) -> None:
    original = getattr(module, name)

    def wrapper(*args, **kwargs):
        counts[name] = counts.get(name, 0) + 1
        return original(*args, **kwargs)

    setattr(module, name, wrapper)


def worker(config: str, runs: int) -> dict:
    """Run the pipeline stages in this process; return median stage times and peak RSS."""
    import resource

    from o3dgrasp import Settings, generate_grasps, heatmaps, load_gripper, load_part
    from o3dgrasp.io import result_to_dict, write_json

    part_name, gripper_names, pixel, step, _, *record = CONFIGS[config]
    path = PARTS / f"{part_name}.stl"
    grippers = [load_gripper(GRIPPERS / f"{g}.toml") for g in gripper_names]
    settings = Settings(pixel_size_mm=pixel, angle_step_deg=step)
    out = Path(tempfile.mkdtemp()) / "grasps.json"
    generate_grasps(load_part(path), grippers, settings)  # warm-up: imports, caches
    counts: dict[str, int] = {}
    for name in ("part_spectra", "_kernel_spectra", "_inverse_crop"):
        _counting(heatmaps, name, counts)
    stages: dict[str, list[float]] = {}
    rrd = out.with_suffix(".rrd")
    for _ in range(runs):
        counts.clear()
        t0 = time.perf_counter()
        part = load_part(path)
        t1 = time.perf_counter()
        if record:
            from o3dgrasp.recording import open_recording

            with open_recording(rrd) as rec:  # closing writes the file: counted in "recording"
                result = generate_grasps(part, grippers, settings, recording=rec)
                t_close = time.perf_counter()
            result.timings_s["recording"] += time.perf_counter() - t_close
        else:
            result = generate_grasps(part, grippers, settings)
        t2 = time.perf_counter()
        write_json(out, result_to_dict(result))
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


def _child(args: list[str]) -> tuple[float, float, str]:
    """Run a command; return (wall seconds, peak RSS in MB, stdout)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT)
    out, err = proc.communicate()
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"benchmark command failed: {' '.join(args)}\n{err.decode()}")
    return wall, 0.0, out.decode()


def run_cli(config: str, runs: int) -> dict:
    part_name, gripper_names, pixel, step, _, *record = CONFIGS[config]
    out = Path(tempfile.mkdtemp()) / "grasps.json"
    exe = [sys.executable, "-m", "o3dgrasp", "-q", "grasp", str(PARTS / f"{part_name}.stl")]
    exe += ["--pixel-size", str(pixel), "--out", str(out)]
    if step:
        exe += ["--angle-step", str(step)]
    if record:
        exe += ["--rrd", str(out.with_suffix(".rrd"))]
    for g in gripper_names:
        exe += ["--gripper", str(GRIPPERS / f"{g}.toml")]
    walls, peaks = [], []
    for _ in range(runs):
        t0 = time.perf_counter()
        proc = subprocess.Popen(exe, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, cwd=ROOT)
        _, status, usage = os.wait4(proc.pid, 0)
        walls.append(time.perf_counter() - t0)
        if os.waitstatus_to_exitcode(status) != 0:
            raise SystemExit(
                f"benchmark command failed: {' '.join(exe)}\n{proc.stderr.read().decode()}"
            )
        peaks.append(usage.ru_maxrss / 1024)
    return {"wall_s": statistics.median(walls), "peak_rss_mb": max(peaks)}


def tables(rows: dict, cli: dict, help_s: float, runs: int) -> str:
    stage_names = ["load", "raycast", "heatmaps", "grasps", "output", "generate_grasps"]
    lines = [
        (
            f"Machine: {platform.machine()}, {os.cpu_count()} cores (all used by Open3D and scipy.fft), "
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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--runs", type=int, default=5, help="repeats per figure (median)")
    parser.add_argument(
        "--only", action="append", choices=list(CONFIGS), help="run only these configurations"
    )
    parser.add_argument(
        "--write", action="store_true", help=f"update the table in {DOC.relative_to(ROOT)}"
    )
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker is not None:
        print(json.dumps(worker(args.worker, args.runs)))
        return 0
    rows, cli = {}, {}
    for name in args.only or CONFIGS:
        _, _, out = _child([sys.executable, __file__, "--worker", name, "--runs", str(args.runs)])
        rows[name] = json.loads(out)
        if CONFIGS[name][4]:
            cli[name] = run_cli(name, args.runs)
    help_s = statistics.median(
        _child([sys.executable, "-m", "o3dgrasp", "--help"])[0] for _ in range(args.runs)
    )
    text = tables(rows, cli, help_s, args.runs)
    print(text)
    if args.write:
        doc = DOC.read_text()
        pattern = re.compile(re.escape(BEGIN) + ".*?" + re.escape(END), re.DOTALL)
        if not pattern.search(doc):
            raise SystemExit(f"{DOC}: no {BEGIN} … {END} block to update")
        DOC.write_text(pattern.sub(lambda _: f"{BEGIN}\n{text}\n{END}", doc))
        print(f"updated {DOC.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
