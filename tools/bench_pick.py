"""The bin-picking section of tools/bench.py: ``check_picks`` on a bin of 10 sample parts
with 1,000 grasps each, in a process that has loaded the scene.
"""

from __future__ import annotations

import json
import statistics
import sys
import time
from pathlib import Path

from bench_common import BENCH, CACHE, Machine, run_child

#: The bin-picking section: 10 random parts, 1,000 grasps each, for each of these grippers.
PICK_GRIPPERS = ("pad_small", "cups_4")
PICK_PARTS = ("hex_plate", "rect_plate_slots", "ribbed_plate", "l_bracket")
PICK_BOX = "0,0,0,450,330,150"


def make_pick_scene(gripper: str) -> Path:
    """A bin of 10 random parts with 1,000 grasps each for *gripper* (made once, in /tmp)."""
    folder = CACHE / f"bin_10x1000_{gripper}"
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
        _, out = run_child([sys.executable, str(BENCH), "--pick-worker", g, "--runs", str(runs)])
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
