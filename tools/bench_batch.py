"""The catalogue section of tools/bench.py: a shell loop of ``o3dgrasp grasp`` against
``o3dgrasp batch`` on a catalogue of sample and generated parts, a re-run with nothing
changed, and the batch engine's overhead per part.
"""

from __future__ import annotations

import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

from bench_common import BENCH, CACHE, GRIPPERS, PARTS, Machine, run_child, timed

#: The catalogue section: the sample STL parts plus this many generated variants.
BATCH_DIR = CACHE / "catalogue"
BATCH_VARIANTS = 40
BATCH_GRIPPERS = ("pad_small", "pad_large")
#: The catalogue section's pixel: small parts, where a shell loop's start-up (importing
#: Open3D, ~0.8 s a process) is most of each run, the case a catalogue engine is for.
BATCH_PIXEL_MM = 2.0


def make_catalogue() -> Path:
    """The catalogue section's folder: the sample STL parts and BATCH_VARIANTS variants of
    them (plates with holes, brackets, ribbed plates, strips of other sizes), in /tmp."""
    import numpy as np

    stamp = BATCH_DIR / f".made-{BATCH_VARIANTS}"
    if stamp.exists():
        return BATCH_DIR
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
    from o3dgrasp.gripper import load_gripper
    from o3dgrasp.outputs import render_part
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
    from o3dgrasp.outputs import render_part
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
        wall, cpu, _ = timed([sys.executable, "-m", "o3dgrasp", "-q", "grasp", str(f), *grippers,
                              "--out", str(scratch / f"{f.stem}.json")])
        shell_s, shell_cpu = shell_s + wall, shell_cpu + cpu

    def batch(workers: int, *extra: str) -> tuple[float, float]:
        wall, cpu, _ = timed([sys.executable, "-m", "o3dgrasp", "-q", "batch", str(BATCH_DIR),
                              *grippers, "--out-dir", str(scratch / "out"),
                              "--workers", str(workers), *extra])
        return wall, cpu

    pixel = ["--batch-pixel", str(pixel_mm)]
    worker_env = local_worker_environ()  # what the local cluster's workers run with
    twos, ones, reruns, loops, single, apis = [], [], [], [], [], []
    loop_cmd = [sys.executable, str(BENCH), "--batch-loop", *pixel]
    for _ in range(runs):
        twos.append(batch(2, "--force"))
        reruns.append(batch(2)[0])
        ones.append(batch(1, "--force"))
        loops.append(json.loads(run_child(loop_cmd)[1])["loop_s"])
        single.append(json.loads(run_child(loop_cmd, env=worker_env)[1])["loop_s"])
        apis.append(json.loads(run_child([sys.executable, str(BENCH), "--batch-api", *pixel])[1]))
    (two_s, two_cpu), (one_s, one_cpu), rerun_s = min(twos), min(ones), min(reruns)
    loop_s, single_s = min(loops), min(single)
    api = min(apis, key=lambda r: r["batch_s"])
    help_s = statistics.median(timed([sys.executable, "-m", "o3dgrasp", "--help"])[0]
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
