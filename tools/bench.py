"""Benchmark o3dgrasp: per-stage and whole-process times, and peak memory.

Each configuration runs in a fresh subprocess (so its peak RSS is its own), repeats the
work ``--runs`` times and reports the median.  The whole-process figure times the real
``o3dgrasp grasp`` command, start-up and imports included.  Open3D's ray casting and
scipy.fft use every core (``os.cpu_count()``, printed with the table).

    python tools/bench.py                    # print the tables
    python tools/bench.py --write            # also update docs/performance.md
    python tools/bench.py --step             # only the STEP loading section

The STEP section loads two generated STEP files (tools/make_step_samples.py, cached in
/tmp): a single part of about 60 kB and a plate with 440 drilled holes (880 cylindrical
faces), each with ``load_part`` in a fresh process after the imports.

    python tools/bench.py --batch            # only the catalogue section (o3dgrasp batch)

The catalogue section builds a catalogue of the sample STL parts and generated variants
(in /tmp, not committed) and times, with two grippers: a shell loop of ``o3dgrasp grasp``
processes, ``o3dgrasp batch`` with 2 and 1 workers, a re-run with nothing changed, and the
engine's overhead per part against the same work in a plain loop in one process.

    python tools/bench.py --pick             # only the bin-picking section (o3dgrasp pick)

The bin-picking section drops 10 sample parts into a bin (o3dgrasp.testing.bins, cached in
/tmp), scans it at 1 point/mm², gives each part 1,000 grasps and times ``check_picks`` (every
grasp of every instance) in a process that has loaded the scene.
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
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PARTS = ROOT / "samples/parts"
GRIPPERS = ROOT / "samples/grippers"
DOC = ROOT / "docs/performance.md"
BEGIN, END = "<!-- bench:begin -->", "<!-- bench:end -->"
STEP_BEGIN, STEP_END = "<!-- bench-step:begin -->", "<!-- bench-step:end -->"
PANEL_BEGIN, PANEL_END = "<!-- bench-panel:begin -->", "<!-- bench-panel:end -->"
PANEL_DIR = Path(tempfile.gettempdir()) / "o3dgrasp-bench"
#: The big-panel sweep: 1.5 mm sheets with 30 mm holes on a 200 mm pitch, pad_small +
#: cups_4, whole `o3dgrasp grasp` processes; (width, height, pixel mm).
PANELS = ((300, 200, 1.0), (600, 400, 1.0), (1200, 800, 1.0), (1500, 1000, 1.0), (1500, 1000, 0.5))
#: STEP files of the STEP section: name -> (holes per row, rows) of a drilled plate.
STEP_FILES = {"single part, 9 holes": (3, 3), "plate with 440 holes": (22, 20)}
STEP_DIR = Path(tempfile.gettempdir()) / "o3dgrasp-bench"
BATCH_BEGIN, BATCH_END = "<!-- bench-batch:begin -->", "<!-- bench-batch:end -->"
#: The catalogue section: the sample STL parts plus this many generated variants.
BATCH_DIR = Path(tempfile.gettempdir()) / "o3dgrasp-bench" / "catalogue"
BATCH_VARIANTS = 40
BATCH_GRIPPERS = ("pad_small", "pad_large")
#: The catalogue section's pixel: small parts, where a shell loop's start-up (importing
#: Open3D, ~0.8 s a process) is most of each run, the case a catalogue engine is for.
BATCH_PIXEL_MM = 2.0
PICK_BEGIN, PICK_END = "<!-- bench-pick:begin -->", "<!-- bench-pick:end -->"
#: The bin-picking section: 10 random parts, 1,000 grasps each, for each of these grippers.
PICK_DIR = Path(tempfile.gettempdir()) / "o3dgrasp-bench"
PICK_GRIPPERS = ("pad_small", "cups_4")
PICK_PARTS = ("hex_plate", "rect_plate_slots", "ribbed_plate", "l_bracket")
PICK_BOX = "0,0,0,450,330,150"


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
SCAN_FILE = Path(tempfile.gettempdir()) / "o3dgrasp-bench" / f"plate_holes_scan_{SCAN_POINTS}.ply"


class Machine:
    """The machine line of a table: architecture, cores and how busy they were while the
    section ran (the load average, and the share of CPU time the hypervisor gave to other
    machines, "steal", which slows every figure down and is out of our hands)."""

    def __init__(self) -> None:
        self._start = self._cpu_times()
        self.load_start = os.getloadavg()[0]

    @staticmethod
    def _cpu_times() -> list[int]:
        try:
            with open("/proc/stat") as f:
                fields = f.readline().split()[1:9]  # user nice system idle iowait irq softirq steal
        except OSError:
            return []
        return [int(v) for v in fields]

    def steal(self) -> float | None:
        """Fraction of the CPU time since construction taken by the hypervisor (Linux only)."""
        end = self._cpu_times()
        if not end or not self._start:
            return None
        delta = [b - a for a, b in zip(self._start, end, strict=True)]
        return delta[7] / sum(delta) if sum(delta) else None

    def line(self, detail: str = "") -> str:
        steal = self.steal()
        busy = f"load average {self.load_start:.1f} at the start, {os.getloadavg()[0]:.1f} at the end"
        if steal is not None:
            busy += f", CPU steal {100 * steal:.0f} %"
        return f"Machine: {platform.machine()}, {os.cpu_count()} cores{detail} ({busy})"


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


def make_step_files() -> dict[str, Path]:
    """The STEP section's files (generated once, cached in /tmp)."""
    sys.path.insert(0, str(ROOT / "tools"))
    import make_step_samples as writer

    files = {}
    for name, (per_row, rows) in STEP_FILES.items():
        path = STEP_DIR / f"plate_{per_row}x{rows}_holes.step"
        if not path.exists():
            STEP_DIR.mkdir(exist_ok=True)
            plate = writer.many_holes_plate(per_row, rows)
            path.write_text(writer.part_step([plate], name=path.stem))
        files[name] = path
    return files


def step_worker(runs: int) -> dict:
    """Time the imports, then ``load_part`` of each STEP file (median of *runs*)."""
    t0 = time.perf_counter()
    import cascadio  # noqa: F401 - what the step source imports to read the GLB
    import trimesh  # noqa: F401

    from o3dgrasp._open3d import import_open3d
    from o3dgrasp.part import load_part

    import_open3d()
    imports = time.perf_counter() - t0
    out = {"imports_s": imports, "files": {}}
    import resource

    def cpu() -> float:
        me, children = (
            resource.getrusage(w) for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)
        )
        return me.ru_utime + me.ru_stime + children.ru_utime + children.ru_stime

    for name, path in make_step_files().items():
        text = path.read_bytes()
        times, cpus = [], []
        for _ in range(runs):
            t0, c0 = time.perf_counter(), cpu()
            part = load_part(path)
            times.append(time.perf_counter() - t0)
            cpus.append(cpu() - c0)
        out["files"][name] = {
            "bytes": len(text),
            "cylinders": text.count(b"CYLINDRICAL_SURFACE"),
            "faces": text.count(b"ADVANCED_FACE"),
            "triangles": len(part.triangles),
            "load_s": statistics.median(times),
            "cpu_s": statistics.median(cpus),
        }
    return out


def step_table(step: dict, runs: int, machine: Machine) -> str:
    lines = [
        (
            f"{machine.line()}; median of {runs} loads, each "
            "in a process that had imported o3dgrasp, Open3D, cascadio and trimesh "
            f"({step['imports_s']:.2f} s). A load includes starting the converter's child "
            "process, Open CASCADE's reading and tessellation (0.02 mm, 0.25 rad), reading the "
            "GLB and splitting bodies. CPU: the process's and its child's, user + system (on a "
            "loaded machine the wall time grows, this does not)."
        ),
        "",
        "| STEP file | size | B-rep faces | cylindrical | triangles | `load_part` | CPU | required |",
        "|---|---|---|---|---|---|---|---|",
    ]
    limits = {"single part, 9 holes": "≤ 0.3 s", "plate with 440 holes": "≤ 10 s"}
    for name, f in step["files"].items():
        lines.append(
            f"| {name} | {f['bytes'] / 1000:.0f} kB | {f['faces']} | {f['cylinders']} | "
            f"{f['triangles']:,} | {f['load_s']:.2f} s | {f['cpu_s']:.2f} s | {limits.get(name, '')} |"
        )
    return "\n".join(lines)


def _child(args: list[str], *, env: dict | None = None) -> tuple[float, float, str]:
    """Run a command; return (wall seconds, peak RSS in MB, stdout)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(
        args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT,
        env=None if env is None else {**os.environ, **env},
    )
    out, err = proc.communicate()
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"benchmark command failed: {' '.join(args)}\n{err.decode()}")
    return wall, 0.0, out.decode()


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


def make_panel(width_mm: int, height_mm: int) -> Path:
    """A sheet panel with 30 mm holes on a 200 mm pitch, as STL (generated once, in /tmp)."""
    path = PANEL_DIR / f"panel_{width_mm}x{height_mm}.stl"
    if not path.exists():
        sys.path.insert(0, str(ROOT / "tools"))
        from make_samples import write_stl

        from o3dgrasp.testing import shapes

        holes = [
            (float(x), float(y), 30.0)
            for x in range(100, width_mm, 200)
            for y in range(100, height_mm, 200)
        ]
        v, t = shapes.plate_with_holes(
            (float(width_mm), float(height_mm)), thickness_mm=1.5, holes=holes, segments=32
        )
        PANEL_DIR.mkdir(exist_ok=True)
        write_stl(path, v, t)
    return path


def panel_sweep(runs: int) -> str:
    """Whole-process time and peak memory of `o3dgrasp grasp` on growing panels."""
    machine = Machine()
    rows = []
    for w, h, px in PANELS:
        path = make_panel(w, h)
        out = PANEL_DIR / "panel.json"
        exe = [sys.executable, "-m", "o3dgrasp", "-q", "grasp", str(path), "--pixel-size", str(px),
               "-g", str(GRIPPERS / "pad_small.toml"), "-g", str(GRIPPERS / "cups_4.toml"),
               "--out", str(out)]
        walls, peaks = [], []
        for _ in range(runs if px >= 1.0 else 1):
            t0 = time.perf_counter()
            proc = subprocess.Popen(exe, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
            _, status, usage = os.wait4(proc.pid, 0)
            walls.append(time.perf_counter() - t0)
            if os.waitstatus_to_exitcode(status) != 0:
                raise SystemExit(f"benchmark command failed: {' '.join(exe)}")
            peaks.append(usage.ru_maxrss / 1024)
        pixels = (w / px) * (h / px)
        rows.append((w, h, px, pixels, statistics.median(walls), max(peaks)))
    per_px_600 = next(r[4] / r[3] for r in rows if r[:3] == (600, 400, 1.0))
    lines = [
        (
            f"{machine.line()}; whole `o3dgrasp grasp` "
            f"processes (imports and the JSON of every grasp included), pad_small + cups_4; "
            f"median of {runs} runs (one at 0.5 mm)."
        ),
        "",
        "| panel (mm) | pixel | top-view pixels | whole process | peak RSS | time per pixel vs 600 x 400 |",
        "|---|---|---|---|---|---|",
    ]
    for w, h, px, pixels, wall, peak in rows:
        lines.append(
            f"| {w} x {h} | {px:g} mm | {pixels / 1e6:.2f} M | {wall:.1f} s | {peak:.0f} MB | "
            f"{wall / pixels / per_px_600:.2f}x |"
        )
    return "\n".join(lines)


def make_catalogue() -> Path:
    """The catalogue section's folder: the sample STL parts and BATCH_VARIANTS variants of
    them (plates with holes, brackets, ribbed plates, strips of other sizes), in /tmp."""
    import numpy as np

    stamp = BATCH_DIR / f".made-{BATCH_VARIANTS}"
    if stamp.exists():
        return BATCH_DIR
    sys.path.insert(0, str(ROOT / "tools"))
    from make_samples import write_stl

    from o3dgrasp.testing import shapes

    BATCH_DIR.mkdir(parents=True, exist_ok=True)
    for f in sorted(PARTS.glob("*.stl")):
        (BATCH_DIR / f.name).write_bytes(f.read_bytes())
    rng = np.random.default_rng(14)
    for k in range(BATCH_VARIANTS):
        kind = ("plate", "bracket", "ribbed", "strip")[k % 4]
        w, h = float(rng.uniform(120, 320)), float(rng.uniform(80, 220))
        if kind == "plate":
            holes = [(w * fx, h * fy, float(rng.uniform(8, 0.25 * min(w, h))))
                     for fx, fy in ((0.25, 0.3), (0.7, 0.65), (0.45, 0.75))[: 1 + k % 3]]
            mesh = shapes.plate_with_holes((w, h), holes=holes, segments=32)
        elif kind == "bracket":
            mesh = shapes.l_bracket(length_mm=h, base_mm=0.4 * w, flange_mm=float(rng.uniform(30, 70)))
        elif kind == "ribbed":
            mesh = shapes.ribbed_plate(size_xy=(w, h), rib_positions_mm=(0.3 * w, 0.7 * w))
        else:
            mesh = shapes.narrow_strip(size_xy=(w, float(rng.uniform(20, 40))))
        write_stl(BATCH_DIR / f"variant_{k:02d}_{kind}.stl", *mesh)
    stamp.write_text("")
    return BATCH_DIR


def _batch_parts() -> list[Path]:
    return sorted(make_catalogue().glob("*.stl"))


def batch_loop_worker(pixel_mm: float) -> dict:
    """The plain loop: every part through the pipeline in this process, with the outputs
    `o3dgrasp batch` makes (JSON, index picture), imports included as a worker's are."""
    t0 = time.perf_counter()
    from o3dgrasp._files import write_atomic
    from o3dgrasp.cli.batch import render_part
    from o3dgrasp.gripper import load_gripper
    from o3dgrasp.part import load_part
    from o3dgrasp.pipeline import generate_grasps
    from o3dgrasp.settings import Settings

    grippers = [load_gripper(GRIPPERS / f"{g}.toml") for g in BATCH_GRIPPERS]
    out = Path(tempfile.mkdtemp(prefix="o3dgrasp-bench-loop-"))
    parts = _batch_parts()
    for f in parts:
        part = load_part(str(f), pixel_size_mm=pixel_mm)
        result = generate_grasps(part, grippers, Settings(pixel_size_mm=pixel_mm))
        files = render_part(result)
        write_atomic(out / f"{f.stem}.json", files["json"])
        write_atomic(out / f"{f.stem}.png", files["picture"])
    return {"loop_s": time.perf_counter() - t0, "parts": len(parts)}


def batch_api_worker(pixel_mm: float) -> dict:
    """The engine's cost: a 1-worker cluster started and stopped with nothing to do, then the
    same catalogue through `run_catalogue` on a 1-worker cluster, files written."""
    from o3dgrasp.batch import CatalogueWriter, ClusterOptions, Engine, run_catalogue
    from o3dgrasp.batch.engine import Call
    from o3dgrasp.cli.batch import render_part
    from o3dgrasp.settings import Settings

    t0 = time.perf_counter()
    with Engine(ClusterOptions(workers=1)) as engine:
        list(engine.run([Call(0, int, ("1",))]))
    empty_s = time.perf_counter() - t0
    writer = CatalogueWriter(tempfile.mkdtemp(prefix="o3dgrasp-bench-api-"))
    grippers = [str(GRIPPERS / f"{g}.toml") for g in BATCH_GRIPPERS]
    t0 = time.perf_counter()
    n, work_s = 0, 0.0
    for o in run_catalogue(str(make_catalogue()), grippers, Settings(pixel_size_mm=pixel_mm),
                           render=render_part, cluster=ClusterOptions(workers=1)):
        writer.write_part(o.row.part, o.files)
        n += o.row.status == "ok"
        work_s += o.row.seconds  # on the worker: reading, the pipeline, drawing
    return {"empty_s": empty_s, "batch_s": time.perf_counter() - t0, "ok": n, "work_s": work_s}


def _timed(args: list[str]) -> tuple[float, float]:
    """Run a command; return (wall seconds, CPU seconds of it and its waited-for children)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, cwd=ROOT)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    if os.waitstatus_to_exitcode(status) != 0:
        err = proc.stderr.read().decode()
        raise SystemExit(f"benchmark command failed: {' '.join(args)}\n{err}")
    return wall, usage.ru_utime + usage.ru_stime


def batch_section(pixel_mm: float = BATCH_PIXEL_MM, runs: int = 2) -> str:
    """Catalogue runs: shell loop vs `o3dgrasp batch` (2 and 1 workers), re-run, overhead.

    The batch and overhead runs are repeated *runs* times, taking turns, and the fastest of
    each is kept (other jobs on the machine only ever make a run slower); the shell loop,
    the longest, runs once.
    """
    from o3dgrasp.batch.engine import local_worker_environ

    parts = _batch_parts()
    n = len(parts)
    machine = Machine()
    grippers = [a for g in BATCH_GRIPPERS for a in ("-g", str(GRIPPERS / f"{g}.toml"))]
    grippers += ["--pixel-size", str(pixel_mm)]
    scratch = Path(tempfile.mkdtemp(prefix="o3dgrasp-bench-batch-"))
    shell_s = shell_cpu = 0.0
    for f in parts:
        wall, cpu = _timed([sys.executable, "-m", "o3dgrasp", "-q", "grasp", str(f), *grippers,
                            "--out", str(scratch / f"{f.stem}.json")])
        shell_s, shell_cpu = shell_s + wall, shell_cpu + cpu

    def batch(workers: int, *extra: str) -> tuple[float, float]:
        return _timed([sys.executable, "-m", "o3dgrasp", "-q", "batch", str(BATCH_DIR),
                       *grippers, "--out-dir", str(scratch / "out"), "--workers", str(workers),
                       *extra])

    pixel = ["--batch-pixel", str(pixel_mm)]
    worker_env = local_worker_environ()  # what the local cluster's workers run with
    twos, ones, reruns, loops, single, apis = [], [], [], [], [], []
    loop_cmd = [sys.executable, __file__, "--batch-loop", *pixel]
    for _ in range(runs):
        twos.append(batch(2, "--force"))
        reruns.append(batch(2)[0])
        ones.append(batch(1, "--force"))
        loops.append(json.loads(_child(loop_cmd)[2])["loop_s"])
        single.append(json.loads(_child(loop_cmd, env=worker_env)[2])["loop_s"])
        apis.append(json.loads(_child([sys.executable, __file__, "--batch-api", *pixel])[2]))
    (two_s, two_cpu), (one_s, one_cpu), rerun_s = min(twos), min(ones), min(reruns)
    loop_s, single_s = min(loops), min(single)
    api = min(apis, key=lambda r: r["batch_s"])
    help_s = statistics.median(_timed([sys.executable, "-m", "o3dgrasp", "--help"])[0]
                               for _ in range(3))
    by_loop = (api["batch_s"] - api["empty_s"] - single_s) / n
    by_work = (api["batch_s"] - api["empty_s"] - api["work_s"]) / n
    note = (
        f"{machine.line()}; the fastest of {runs} "
        "runs of each (the shell loop: one). "
        f"Catalogue: {n} parts (the {n - BATCH_VARIANTS} sample STL parts and {BATCH_VARIANTS} "
        f"generated variants, which `tools/bench.py` writes to {BATCH_DIR}) x 2 grippers "
        f"({', '.join(BATCH_GRIPPERS)}), {pixel_mm:g} mm pixels. The batch also draws each part's index "
        "picture (matplotlib, at 55 dpi); the shell loop writes the JSON only. CPU: "
        "user + system time of the processes and their workers."
    )
    rows = [
        (f"shell loop of `o3dgrasp grasp` ({n} processes)", shell_s, shell_cpu, ""),
        ("`o3dgrasp batch --workers 2`", two_s, two_cpu, "≥ 4x"),
        ("`o3dgrasp batch --workers 1`", one_s, one_cpu,
         f"2 workers ≥ 1.6x faster than 1: {one_s / two_s:.2f}x"),
    ]
    lines = [note, "", "| run | wall | per part | CPU | shell loop / this (wall) | required |",
             "|---|---|---|---|---|---|"]
    for name, wall, cpu, required in rows:
        lines.append(f"| {name} | {wall:.1f} s | {wall / n:.2f} s | {cpu:.0f} s | "
                     f"{shell_s / wall:.1f}x | {required} |")
    lines.append(f"| re-run, nothing changed | {rerun_s:.2f} s | – | – | – | ≤ 2 s + start-up "
                 f"(`o3dgrasp --help`: {help_s:.2f} s) |")
    lines += ["", (
        f"Engine overhead per part (required ≤ 50 ms): `run_catalogue` on one worker took "
        f"{api['batch_s']:.1f} s for the {n} parts, of which {api['empty_s']:.1f} s start and "
        f"stop the cluster and {api['work_s']:.1f} s are the parts' own work on the worker "
        f"(reading, pipeline, drawing): {by_work * 1000:.0f} ms per part left for the engine "
        f"(hashing, sending, scheduling, writing). Against the same work in a plain loop in one "
        f"process with a worker's one-thread settings ({single_s:.1f} s, imports included): "
        f"{by_loop * 1000:+.0f} ms per part; the loop with every core for Open3D and the "
        f"libraries' threads took {loop_s:.1f} s."
    )]
    return "\n".join(lines)


def make_pick_scene(gripper: str) -> Path:
    """A bin of 10 random parts with 1,000 grasps each for *gripper* (made once, in /tmp)."""
    folder = PICK_DIR / f"bin_10x1000_{gripper}"
    if not (folder / "POSES.json").exists():
        from o3dgrasp.settings import Settings
        from o3dgrasp.testing import bins

        parts = bins.random_layout(10, seed=1, names=PICK_PARTS)
        scan = bins.scan_bin(parts, points_per_mm2=1.0, seed=1)
        settings = Settings(pixel_size_mm=1.0, grid_mm=(4.0, 4.0), max_grasps=1000)
        bins.write_scene(folder, parts, scan, settings=settings, grippers=(gripper,))
    return folder


def pick_worker(gripper: str, runs: int) -> dict:
    """Load the scene, then time ``check_picks`` *runs* times (median, wall and CPU)."""
    import resource

    folder = make_pick_scene(gripper)
    t0 = time.perf_counter()
    from o3dgrasp._open3d import import_open3d
    from o3dgrasp.picking import check_picks, load_scene

    import_open3d()
    imports_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    scene = load_scene(folder / "scan.npy", folder / "POSES.json", bin=PICK_BOX)
    load_s = time.perf_counter() - t0

    def cpu() -> float:
        me = resource.getrusage(resource.RUSAGE_SELF)
        return me.ru_utime + me.ru_stime

    walls, cpus, stages = [], [], {}
    for _ in range(runs):
        t0, c0 = time.perf_counter(), cpu()
        result = check_picks(scene)
        walls.append(time.perf_counter() - t0)
        cpus.append(cpu() - c0)
        for k, v in result.timings_s.items():
            stages.setdefault(k, []).append(v)
    return {
        "instances": len(scene.instances),
        "grasps": sum(i.count for i in scene.instances),
        "points": len(scene.scan_mm),
        "pixel_mm": result.pixel_mm,
        "free": sum(len(p.free) for p in result.instances),
        "imports_s": imports_s,
        "load_s": load_s,
        "check_s": statistics.median(walls),
        "cpu_s": statistics.median(cpus),
        "stages_s": {k: statistics.median(v) for k, v in stages.items()},
    }


def pick_section(runs: int) -> str:
    machine = Machine()
    rows = {}
    for g in PICK_GRIPPERS:
        make_pick_scene(g)  # generated outside the timed process
        _, _, out = _child([sys.executable, __file__, "--pick-worker", g, "--runs", str(runs)])
        rows[g] = json.loads(out)
    first = next(iter(rows.values()))
    stages = list(first["stages_s"])
    lines = [
        (
            f"{machine.line()}; median of {runs} runs of "
            "`check_picks` in a process that had imported Open3D and loaded the scene (the "
            "scan, POSES.json, the grasps JSONs, part and gripper files: `load`). Scene: 10 "
            f"random sample parts dropped into a 450 x 330 x 150 mm bin, scanned at 1 point/mm² "
            f"({first['points']:,} points, range image {first['pixel_mm']:.2g} mm), 1,000 grasps "
            "per part (1 mm pixels, 4 mm grid); every grasp is checked. CPU: user + system."
        ),
        "",
        "| gripper | instances x grasps | load | "
        + " | ".join(stages)
        + " | `check_picks` | CPU | free | required |",
        "|---|---|---|" + "---|" * len(stages) + "---|---|---|---|",
    ]
    for g, r in rows.items():
        cells = " | ".join(f"{r['stages_s'][k] * 1000:.0f} ms" for k in stages)
        lines.append(
            f"| {g} | {r['instances']} x {r['grasps'] // r['instances']:,} | "
            f"{r['load_s']:.2f} s | {cells} | {r['check_s']:.2f} s | {r['cpu_s']:.2f} s | "
            f"{r['free']:,} | ≤ 1 s |"
        )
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
    parser.add_argument("--step", action="store_true", help="only the STEP loading section")
    parser.add_argument("--panels", action="store_true", help="only the big-panel sweep")
    parser.add_argument("--batch", action="store_true", help="only the catalogue section")
    parser.add_argument(
        "--batch-pixel", type=float, default=BATCH_PIXEL_MM, metavar="MM",
        help=f"pixel size of the catalogue section (default {BATCH_PIXEL_MM:g})",
    )
    parser.add_argument(
        "--batch-runs", type=int, default=2, metavar="N",
        help="repeats of the catalogue section's batch runs, the fastest kept (default 2)",
    )
    parser.add_argument("--pick", action="store_true", help="only the bin-picking section")
    parser.add_argument("--pick-worker", help=argparse.SUPPRESS)
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    parser.add_argument("--step-worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--batch-loop", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--batch-api", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.batch_loop:
        print(json.dumps(batch_loop_worker(args.batch_pixel)))
        return 0
    if args.pick_worker:
        print(json.dumps(pick_worker(args.pick_worker, args.runs)))
        return 0
    if args.pick:
        section = pick_section(args.runs)
        print(section)
        if args.write:
            _write_block(section, PICK_BEGIN, PICK_END)
        return 0
    if args.batch_api:
        print(json.dumps(batch_api_worker(args.batch_pixel)))
        return 0
    if args.batch:
        section = batch_section(args.batch_pixel, runs=args.batch_runs)
        print(section)
        if args.write:
            _write_block(section, BATCH_BEGIN, BATCH_END)
        return 0
    if args.worker is not None:
        print(json.dumps(worker(args.worker, args.runs)))
        return 0
    if args.step_worker:
        print(json.dumps(step_worker(args.runs)))
        return 0
    if args.panels:
        panels = panel_sweep(args.runs)
        print(panels)
        if args.write:
            _write_block(panels, PANEL_BEGIN, PANEL_END)
        return 0
    machine = Machine()
    make_step_files()  # generated outside the timed process
    _, _, out = _child([sys.executable, __file__, "--step-worker", "--runs", str(args.runs)])
    step = step_table(json.loads(out), args.runs, machine)
    print(step)
    if args.write:
        _write_block(step, STEP_BEGIN, STEP_END)
    if args.step:
        return 0
    machine = Machine()
    rows, cli = {}, {}
    for name in args.only or CONFIGS:
        _, _, out = _child([sys.executable, __file__, "--worker", name, "--runs", str(args.runs)])
        rows[name] = json.loads(out)
        if CONFIGS[name].cli:
            cli[name] = run_cli(name, args.runs)
    help_s = statistics.median(
        _child([sys.executable, "-m", "o3dgrasp", "--help"])[0] for _ in range(args.runs)
    )
    text = tables(rows, cli, help_s, args.runs, machine)
    print(text)
    if args.write:
        _write_block(text, BEGIN, END)
    return 0


def _write_block(text: str, begin: str, end: str) -> None:
    doc = DOC.read_text()
    pattern = re.compile(re.escape(begin) + ".*?" + re.escape(end), re.DOTALL)
    if not pattern.search(doc):
        raise SystemExit(f"{DOC}: no {begin} … {end} block to update")
    DOC.write_text(pattern.sub(lambda _: f"{begin}\n{text}\n{end}", doc))
    print(f"updated {DOC.relative_to(ROOT)}")


if __name__ == "__main__":
    sys.exit(main())
