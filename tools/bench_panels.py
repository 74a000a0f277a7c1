"""The big-panel sweep of tools/bench.py: whole ``o3dgrasp grasp`` processes on sheet
panels growing from 300 x 200 to 1500 x 1000 mm, their time and peak memory.
"""

from __future__ import annotations

import statistics
import sys
from pathlib import Path

from bench_common import CACHE, GRIPPERS, Machine, timed

#: The big-panel sweep: 1.5 mm sheets with 30 mm holes on a 200 mm pitch, pad_small +
#: cups_4, whole `o3dgrasp grasp` processes; (width, height, pixel mm).
PANELS = ((300, 200, 1.0), (600, 400, 1.0), (1200, 800, 1.0), (1500, 1000, 1.0), (1500, 1000, 0.5))


def make_panel(width_mm: int, height_mm: int) -> Path:
    """A sheet panel with 30 mm holes on a 200 mm pitch, as STL (generated once, in /tmp)."""
    path = CACHE / f"panel_{width_mm}x{height_mm}.stl"
    if not path.exists():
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
        CACHE.mkdir(exist_ok=True)
        write_stl(path, v, t)
    return path


def panel_sweep(runs: int) -> str:
    """Whole-process time and peak memory of `o3dgrasp grasp` on growing panels."""
    machine = Machine()
    rows = []
    for w, h, px in PANELS:
        path = make_panel(w, h)
        out = CACHE / "panel.json"
        exe = [sys.executable, "-m", "o3dgrasp", "-q", "grasp", str(path), "--pixel-size", str(px),
               "-g", str(GRIPPERS / "pad_small.toml"), "-g", str(GRIPPERS / "cups_4.toml"),
               "--out", str(out)]
        walls, peaks = [], []
        for _ in range(runs if px >= 1.0 else 1):
            wall, _, peak = timed(exe)
            walls.append(wall)
            peaks.append(peak)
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
