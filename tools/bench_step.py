"""The STEP section of tools/bench.py: ``load_part`` of two generated STEP files (a single
part and a plate with 440 drilled holes) in a process that has done its imports.
"""

from __future__ import annotations

import json
import statistics
import sys
import time
from pathlib import Path

from bench_common import BENCH, CACHE, Machine, run_child

#: STEP files of the STEP section: name -> (holes per row, rows) of a drilled plate.
STEP_FILES = {"single part, 9 holes": (3, 3), "plate with 440 holes": (22, 20)}


def make_step_files() -> dict[str, Path]:
    """The STEP section's files (generated once, cached in /tmp)."""
    import make_step_samples as writer

    files = {}
    for name, (per_row, rows) in STEP_FILES.items():
        path = CACHE / f"plate_{per_row}x{rows}_holes.step"
        if not path.exists():
            CACHE.mkdir(exist_ok=True)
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


def step_section(runs: int) -> str:
    """The section's table; the files are generated outside the timed process."""
    machine = Machine()
    make_step_files()
    _, out = run_child([sys.executable, str(BENCH), "--step-worker", "--runs", str(runs)])
    return step_table(json.loads(out), runs, machine)
