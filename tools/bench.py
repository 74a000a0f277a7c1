"""Benchmark o3dgrasp: per-stage and whole-process times, and peak memory.

Each configuration runs in a fresh subprocess (so its peak RSS is its own), repeats the
work ``--runs`` times and reports the median.  The whole-process figure times the real
``o3dgrasp grasp`` command, start-up and imports included; it is timed again with a Rerun
recording (``--rrd``) at the ``--record-pixel`` sizes, for the cost of recording.

    python tools/bench.py                    # print the table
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
PART = ROOT / "samples/parts/plate_holes.stl"
GRIPPERS = [ROOT / "samples/grippers/pad_small.toml", ROOT / "samples/grippers/pad_large.toml"]
DOC = ROOT / "docs/performance.md"
BEGIN, END = "<!-- bench:begin -->", "<!-- bench:end -->"


def worker(pixel_size: float, runs: int, *, record: bool = False) -> dict:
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
    figures = {
        "median_s": {k: statistics.median(v) for k, v in stages.items()},
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "grasps": [len(r.grasps) for r in result.grippers],
        "selected": result.selected.gripper.name,
    }
    if record:  # after the peak RSS above, which is the pipeline's own
        figures.update(record_worker(part, grippers, settings, runs))
    return figures


def record_worker(part, grippers, settings, runs: int) -> dict:
    """Median in-process cost of a recording to a file (log_result and closing the file)."""
    from o3dgrasp import generate_grasps
    from o3dgrasp.recording import open_recording

    rrd = Path(tempfile.mkdtemp()) / "run.rrd"
    logged, closed = [], []
    for _ in range(runs):
        with open_recording(rrd) as rec:
            result = generate_grasps(part, grippers, settings, recording=rec)
            t1 = time.perf_counter()
        closed.append(time.perf_counter() - t1)
        logged.append(result.timings_s["recording"])
    return {
        "record_s": statistics.median(logged),
        "record_close_s": statistics.median(closed),
        "rrd_mb": rrd.stat().st_size / 1e6,
    }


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


def run_cli(pixel_size: float, runs: int, *, record: bool = False) -> dict:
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
    if record:
        exe += ["--rrd", str(out.with_suffix(".rrd"))]
    results = [_child(exe) for _ in range(runs)]
    return {
        "wall_s": statistics.median(r[0] for r in results),
        "peak_rss_mb": max(r[1] for r in results),
    }


def run_help(runs: int) -> float:
    return statistics.median(
        _child([sys.executable, "-m", "o3dgrasp", "--help"])[0] for _ in range(runs)
    )


def table(rows: dict, cli: dict, help_s: float, runs: int, recorded: dict | None = None) -> str:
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
    if recorded:
        lines += [
            "",
            "Rerun recording (`--rrd`, docs/recording.md), same part and grippers; allowed: +50 %.",
            "",
            (
                "| pixel | whole `o3dgrasp grasp` | with `--rrd` | overhead | `log_result` "
                "| closing the file | .rrd size | peak RSS (CLI, `--rrd`) |"
            ),
            "|---|---|---|---|---|---|---|---|",
        ]
        for px, rec in recorded.items():
            off, on, r = cli[px]["wall_s"], rec["wall_s"], rows[px]
            lines.append(
                f"| {px} mm | {off:.2f} s | {on:.2f} s | {100 * (on / off - 1):+.0f} % "
                f"| {r['record_s'] * 1000:.0f} ms | {r['record_close_s'] * 1000:.0f} ms "
                f"| {r['rrd_mb']:.1f} MB | {rec['peak_rss_mb']:.0f} MB |"
            )
        lines += [
            "",
            (
                "The whole-run overhead is mostly importing `rerun` (with pyarrow), which only "
                "a run that records does."
            ),
        ]
    return "\n".join(lines)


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
    parser.add_argument(
        "--record-pixel",
        type=float,
        action="append",
        help="pixel sizes at which to time a Rerun recording (default 1.0)",
    )
    parser.add_argument("--worker", type=float, help=argparse.SUPPRESS)
    parser.add_argument("--worker-record", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker is not None:
        print(json.dumps(worker(args.worker, args.runs, record=args.worker_record)))
        return 0
    pixels = args.pixel or [1.0, 0.5]
    record_pixels = [px for px in (args.record_pixel or [1.0]) if px in pixels]
    rows, cli, recorded = {}, {}, {}
    for px in pixels:
        flags = ["--worker-record"] if px in record_pixels else []
        _, _, out = _child(
            [sys.executable, __file__, "--worker", str(px), "--runs", str(args.runs), *flags]
        )
        rows[px] = json.loads(out)
        cli[px] = run_cli(px, args.runs)
        if px in record_pixels:
            recorded[px] = run_cli(px, args.runs, record=True)
    text = table(rows, cli, run_help(args.runs), args.runs, recorded)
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
