"""Benchmark o3dgrasp: per-stage and whole-process times, and peak memory.

Each configuration runs in a fresh subprocess (so its peak RSS is its own), repeats the
work ``--runs`` times and reports the median.  The whole-process figure times the real
``o3dgrasp grasp`` command, start-up and imports included.

    python tools/bench.py                    # print the table
    python tools/bench.py --write            # also update docs/performance.md
    python tools/bench.py --no-scan          # skip the 200 k-point scan section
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
PART = ROOT / "samples/parts/plate_holes.stl"
GRIPPERS = [ROOT / "samples/grippers/pad_small.toml", ROOT / "samples/grippers/pad_large.toml"]
DOC = ROOT / "docs/performance.md"
PLUGINS_DOC = ROOT / "docs/plugins.md"  # the scan section also goes there
BEGIN, END = "<!-- bench:begin -->", "<!-- bench:end -->"


def worker(pixel_size: float, runs: int) -> dict:
    """Run the pipeline stages in this process; return median stage times and peak RSS."""
    import resource

    from o3dgrasp import Settings, generate_grasps, load_gripper, load_part
    from o3dgrasp.io import result_to_dict, write_json

    stages: dict[str, list[float]] = {}
    out = Path(tempfile.mkdtemp()) / "grasps.json"
    grippers = [load_gripper(g) for g in GRIPPERS]
    settings = Settings(pixel_size_mm=pixel_size)
    load_part(PART)  # warm the imports so "load" measures reading the file
    generate_grasps(load_part(PART), grippers, settings)
    for _ in range(runs):
        t0 = time.perf_counter()
        part = load_part(PART)
        t1 = time.perf_counter()
        result = generate_grasps(part, grippers, settings)
        t2 = time.perf_counter()
        write_json(out, result_to_dict(result))
        t3 = time.perf_counter()
        for name, value in [("load", t1 - t0), *result.timings_s.items(), ("output", t3 - t2)]:
            stages.setdefault(name, []).append(value)
        stages.setdefault("generate_grasps", []).append(t2 - t1)
    return {
        "median_s": {k: statistics.median(v) for k, v in stages.items()},
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "grasps": [len(r.grasps) for r in result.grippers],
        "selected": result.selected.gripper.name,
    }


SCAN_POINTS = 200_000


def make_scan(path: Path) -> int:
    """Write a one-sided scan of PART with about SCAN_POINTS points (binary PLY)."""
    import numpy as np

    from o3dgrasp import load_part
    from o3dgrasp.scansim import synthetic_scan, write_cloud

    part = load_part(PART)
    v, t = part.vertices_mm, part.triangles
    normal = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
    seen_mm2 = 0.5 * float(np.clip(normal[:, 2], 0, None).sum())  # the top's area
    density = SCAN_POINTS * 0.99 / seen_mm2  # 1 % of the points are outliers
    points, _ = synthetic_scan(v, t, points_per_mm2=density)
    write_cloud(path, points)
    return len(points)


def scan_worker(path: str, runs: int) -> dict:
    """Load the scan and run the pipeline in this process; median stage times, peak RSS."""
    import resource

    from o3dgrasp import Settings, generate_grasps, load_gripper, load_part

    grippers = [load_gripper(g) for g in GRIPPERS]
    settings = Settings()
    generate_grasps(load_part(PART), grippers, settings)  # warm the imports
    stages: dict[str, list[float]] = {}
    for _ in range(runs):
        t0 = time.perf_counter()
        part = load_part(path, pixel_size_mm=settings.pixel_size_mm)
        t1 = time.perf_counter()
        result = generate_grasps(part, grippers, settings)
        t2 = time.perf_counter()
        stages.setdefault("scan load", []).append(t1 - t0)
        stages.setdefault("generate_grasps", []).append(t2 - t1)
    return {
        "median_s": {k: statistics.median(v) for k, v in stages.items()},
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "cells": int(result.views[0].valid_pixels),
        "grasps": [len(r.grasps) for r in result.grippers],
    }


def run_scan(runs: int) -> str:
    """The scan section: a 200 k-point scan of PART, in the worker and through the CLI."""
    folder = Path(tempfile.mkdtemp())
    scan = folder / "scan.ply"
    points = make_scan(scan)
    _, _, out = _child([sys.executable, __file__, "--scan-worker", str(scan), "--runs", str(runs)])
    r = json.loads(out)
    exe = [sys.executable, "-m", "o3dgrasp", "-q", "grasp", str(scan), "--out"]
    exe += [str(folder / "grasps.json")]
    for g in GRIPPERS:
        exe += ["--gripper", str(g)]
    cli = [_child(exe) for _ in range(runs)]
    m = r["median_s"]
    return "\n".join(
        [
            (
                f"Scan: a one-sided scan of `{PART.relative_to(ROOT)}` with {points:,} points "
                "(binary PLY; 0.3 mm noise, 1 % outliers), pixel 1 mm, same grippers; "
                f"median of {runs} runs."
            ),
            "",
            (
                "| points | scan load | generate_grasps | whole `o3dgrasp grasp` | peak RSS (stages) "
                "| peak RSS (CLI) | top-view px | grasps |"
            ),
            "|---|---|---|---|---|---|---|---|",
            (
                f"| {points:,} | {m['scan load']:.2f} s | {m['generate_grasps'] * 1000:.0f} ms "
                f"| {statistics.median(c[0] for c in cli):.2f} s | {r['peak_rss_mb']:.0f} MB "
                f"| {max(c[1] for c in cli):.0f} MB | {r['cells']} "
                f"| {' + '.join(map(str, r['grasps']))} |"
            ),
        ]
    )


def _child(args: list[str]) -> tuple[float, float, str]:
    """Run a command; return (wall seconds, peak RSS in MB, stdout)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    out, err = proc.stdout.read().decode(), proc.stderr.read().decode()
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"benchmark command failed: {' '.join(args)}\n{err}")
    return wall, usage.ru_maxrss / 1024, out


def run_cli(pixel_size: float, runs: int) -> dict:
    out = Path(tempfile.mkdtemp()) / "grasps.json"
    exe = [
        sys.executable,
        "-m",
        "o3dgrasp",
        "-q",
        "grasp",
        str(PART),
        "--pixel-size",
        str(pixel_size),
        "--out",
        str(out),
    ]
    for g in GRIPPERS:
        exe += ["--gripper", str(g)]
    results = [_child(exe) for _ in range(runs)]
    return {
        "wall_s": statistics.median(r[0] for r in results),
        "peak_rss_mb": max(r[1] for r in results),
    }


def run_help(runs: int) -> float:
    return statistics.median(
        _child([sys.executable, "-m", "o3dgrasp", "--help"])[0] for _ in range(runs)
    )


def table(rows: dict, cli: dict, help_s: float, runs: int) -> str:
    stage_names = ["load", "raycast", "heatmaps", "grasps", "output", "generate_grasps"]
    lines = [
        (
            f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
            f"Python {platform.python_version()}; median of {runs} runs; part "
            f"`{PART.relative_to(ROOT)}` (300 x 200 mm, 6 holes), grippers pad_small + pad_large."
        ),
        "Open3D ray casting and scipy.fft use all cores (2 here).",
        "",
        "| pixel | "
        + " | ".join(stage_names)
        + " | whole `o3dgrasp grasp` | peak RSS (stages) | peak RSS (CLI) | views kept px | grasps |",
        "|---|" + "---|" * (len(stage_names) + 5),
    ]
    for px, r in rows.items():
        m = r["median_s"]
        cells = [f"{m[s] * 1000:.0f} ms" for s in stage_names]
        lines.append(
            f"| {px} mm | "
            + " | ".join(cells)
            + f" | {cli[px]['wall_s']:.2f} s | {r['peak_rss_mb']:.0f} MB | {cli[px]['peak_rss_mb']:.0f} MB"
            + f" | {r.get('pixels', '')} | {' + '.join(map(str, r['grasps']))} |"
        )
    lines += ["", f"`o3dgrasp --help`: {help_s * 1000:.0f} ms."]
    return "\n".join(lines)


def _write_block(doc: Path, begin: str, end: str, text: str) -> None:
    content = doc.read_text() if doc.exists() else ""
    pattern = re.compile(re.escape(begin) + ".*?" + re.escape(end), re.DOTALL)
    if not pattern.search(content):
        raise SystemExit(f"{doc}: no {begin} … {end} block to update")
    doc.write_text(pattern.sub(lambda _: f"{begin}\n{text}\n{end}", content))
    print(f"updated {doc.relative_to(ROOT)}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--runs", type=int, default=5, help="repeats per figure (median)")
    parser.add_argument(
        "--pixel", type=float, action="append", help="pixel sizes (default 1.0 and 0.5)"
    )
    parser.add_argument(
        "--write", action="store_true", help=f"update the table in {DOC.relative_to(ROOT)}"
    )
    parser.add_argument("--no-scan", action="store_true", help="skip the 200 k-point scan section")
    parser.add_argument("--worker", type=float, help=argparse.SUPPRESS)
    parser.add_argument("--scan-worker", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker is not None:
        print(json.dumps(worker(args.worker, args.runs)))
        return 0
    if args.scan_worker is not None:
        print(json.dumps(scan_worker(args.scan_worker, args.runs)))
        return 0
    pixels = args.pixel or [1.0, 0.5]
    rows, cli = {}, {}
    for px in pixels:
        _, _, out = _child(
            [sys.executable, __file__, "--worker", str(px), "--runs", str(args.runs)]
        )
        rows[px] = json.loads(out)
        cli[px] = run_cli(px, args.runs)
    text = table(rows, cli, run_help(args.runs), args.runs)
    scan_text = "" if args.no_scan else run_scan(args.runs)
    if scan_text:
        text += "\n\n" + scan_text
    print(text)
    if args.write:
        if scan_text and PLUGINS_DOC.exists():
            _write_block(
                PLUGINS_DOC, "<!-- bench-scan:begin -->", "<!-- bench-scan:end -->", scan_text
            )
        _write_block(DOC, BEGIN, END, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
