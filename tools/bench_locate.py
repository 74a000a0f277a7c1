"""The locating section of tools/bench.py: ``o3dgrasp locate`` on synthetic sheet-metal bins
whose answers are known, and Open3D's documented registration recipe on the same bins.

Each bin is ``sheet_layout(instances, seed=s)`` scanned by ``pinhole_scan(..., seed=s)``
(o3dgrasp.testing.sheet_bins), written once with ``write_locate_scene`` to /tmp (the scan,
the parts' STL files, TRUTH.json) and read back by every process, so that the API, the
command and the recipe see the same points.  Per bin, in fresh processes:

* ``locate_parts`` on the scan, the parts' STL files (``load_part``), the sensor and the
  bin's box: the median wall time of ``--runs`` calls and of each stage
  (``timings_s``), and the process's peak RSS (imports, scene and runs, before scoring);
* the whole command, once: ``python -m o3dgrasp -q locate --scene scan.npy --part
  <each STL> --sensor X,Y,Z --bin 0,0,0,450,330,150 --out POSES.json`` in the scene's
  folder, wall time and peak RSS, and that wall time minus the start-up: the median wall
  time of a process that only imports what the command needs (see :data:`BARE_IMPORTS`);
* the recipe (tools/o3d_recipe.py), once, on the first ``recipe_bins`` bins.

Scoring is ``match_instances`` against TRUTH.json: an instance is found when a report
of its part lies within 2 mm of it (the largest distance from the reported surface to
the true one), recall counts the instances at least 60 % visible, precision all reports.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import statistics
import sys
import tempfile
import time
import traceback
from pathlib import Path

from bench_common import BENCH, CACHE, Machine

#: The section's defaults: bins (seeds 0, 1, ...), instances per bin, the bins (the
#: first ones) that the recipe also runs on, and its time budget per bin.
LOCATE_BINS = 10
LOCATE_INSTANCES = 10
RECIPE_BINS = 3
RECIPE_BUDGET_S = 90.0
LOCATE_BOX = "0,0,0,450,330,150"
#: What the whole command's start-up is taken to be: the interpreter, o3dgrasp's command
#: line, the locate modules with their imports (numpy, scipy.fft) and Open3D.
BARE_IMPORTS = (
    "import o3dgrasp.cli, o3dgrasp.locating.locate; "
    "from o3dgrasp._open3d import import_open3d; import_open3d()"
)


def _generator_tag() -> str:
    """A short hash of the modules that make the bins, so that a changed generator makes
    new bins instead of reading stale ones."""
    from o3dgrasp.testing import bins, sheet_bins

    digest = hashlib.sha256()
    for module in (bins, sheet_bins):
        digest.update(Path(module.__file__).read_bytes())
    return digest.hexdigest()[:8]


def make_locate_scene(seed: int, instances: int) -> Path:
    """The bin of *seed* with *instances* parts, written once (TRUTH.json is written last,
    so a folder without it is incomplete and is written again)."""
    folder = CACHE / f"sheet_bin_{instances}_s{seed}_{_generator_tag()}"
    if not (folder / "TRUTH.json").exists():
        from o3dgrasp.testing import sheet_bins

        placed = sheet_bins.sheet_layout(instances, seed=seed)
        scan = sheet_bins.pinhole_scan(placed, seed=seed)
        sheet_bins.write_locate_scene(folder, placed, scan)
    return folder


def _read_scene(folder: Path):
    """The scene as the command reads it: scan (mm), truth, meshes and header."""
    from o3dgrasp.picking.inputs import read_scan
    from o3dgrasp.testing.locating_score import load_truth

    truth, meshes, header = load_truth(folder / "TRUTH.json")
    return read_scan(folder / "scan.npy"), truth, dict(sorted(meshes.items())), header


def _score(reported, truth, meshes) -> dict:
    """The counts of ``match_instances``, and the errors of the found instances."""
    from o3dgrasp.testing.locating_score import match_instances

    score = match_instances(reported, truth, meshes)
    return {
        "instances": len(truth),
        "counted": score.counted,
        "found": score.found,
        "reported": score.reports,
        "correct": score.correct_reports,
        "recall": score.recall,
        "precision": score.precision,
        "median_error_mm": score.median_error_mm,
        "errors_mm": [i.error_mm for i in score.instances if i.found],
    }


def _peak_rss_mb() -> float:
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def locate_worker(seed: int, instances: int, runs: int) -> dict:
    """In a fresh process: read bin *seed*, call ``locate_parts`` *runs* times (median wall
    time, per-stage medians), peak RSS, then score the first run's answer.  An exception in
    ``locate_parts`` comes back as ``error`` (its traceback), not as a failed process."""
    folder = make_locate_scene(seed, instances)
    t0 = time.perf_counter()
    from o3dgrasp._open3d import import_open3d
    from o3dgrasp.locating import locate_parts
    from o3dgrasp.part import load_part
    from o3dgrasp.picking.inputs import parse_bin
    from o3dgrasp.results.locating import LocatePart, LocateSettings

    import_open3d()
    imports_s = time.perf_counter() - t0
    scan, truth, meshes, header = _read_scene(folder)
    parts = [LocatePart(Path(n).stem, load_part(folder / n), str(folder / n)) for n in meshes]
    settings = LocateSettings(sensor_mm=tuple(header["sensor_mm"]))
    box = parse_bin(LOCATE_BOX)
    walls, stages, first = [], {}, None
    for _ in range(runs):
        t0 = time.perf_counter()
        try:
            result = locate_parts(scan, parts, settings=settings, bin_geometry=box)
        except Exception:  # noqa: BLE001 - any failure of the API is a finding to report
            return {"seed": seed, "points": len(scan), "error": traceback.format_exc()}
        walls.append(time.perf_counter() - t0)
        for k, v in result.timings_s.items():
            stages.setdefault(k, []).append(v)
        if first is None:
            first = result  # scored; the others only timed
    peak = _peak_rss_mb()
    reported = [(Path(parts[i.part_index].path).name, i.world_from_object) for i in first.instances]
    from bench_holds import hold_scores

    holds = hold_scores(folder, scan, first, truth, meshes, sensor_mm=header["sensor_mm"],
                        box=LOCATE_BOX)  # fmt: skip
    return {
        "seed": seed,
        "points": len(scan),
        "imports_s": imports_s,
        "locate_s": statistics.median(walls),
        "stages_s": {k: statistics.median(v) for k, v in stages.items()},
        "peak_rss_mb": peak,
        "holds": holds,
        **_score(reported, truth, meshes),
    }


def recipe_worker(seed: int, instances: int, budget_s: float) -> dict:
    """In a fresh process: read bin *seed*, run the recipe once (its wall time, stages and
    the process's peak RSS), then score its answer."""
    import numpy as np
    from o3d_recipe import recipe_locate

    folder = make_locate_scene(seed, instances)
    from o3dgrasp._open3d import import_open3d

    import_open3d()
    scan, truth, meshes, header = _read_scene(folder)
    t0 = time.perf_counter()
    out = recipe_locate(scan, meshes, sensor_mm=header["sensor_mm"],
                        size_mm=np.asarray(header["bin"][3:]), budget_s=budget_s)  # fmt: skip
    wall = time.perf_counter() - t0
    peak = _peak_rss_mb()
    reported = [(name, pose) for name, pose, _ in out["instances"]]
    return {
        "seed": seed,
        "recipe_s": wall,
        "stages_s": out["timings_s"],
        "registrations": len(out["tried"]),
        "right": _right_registrations(out["tried"], truth, meshes),
        "rejected": out["rejected"],
        "out_of_time": out["out_of_time"],
        "peak_rss_mb": peak,
        **_score(reported, truth, meshes),
    }


def _right_registrations(tried, truth, meshes) -> int:
    """How many of the recipe's registrations (accepted or not) came within 2 mm of a true
    instance of their part: whether the acceptance rule, not the registration, lost any."""
    import numpy as np

    from o3dgrasp.testing.locating_score import pose_errors_mm

    right = 0
    for name, pose, *_ in tried:
        poses = [p for n, p, _ in truth if n == name]
        if poses:
            located = np.repeat(np.asarray(pose)[None], len(poses), axis=0)
            right += int(pose_errors_mm(*meshes[name], located, np.stack(poses)).min() <= 2.0)
    return right


def _child(args: list[str], *, cwd: Path | None = None) -> tuple[float, float, int, str, str]:
    """Run a command; return (wall seconds, peak RSS in MB, exit code, stdout, stderr)."""
    import subprocess

    t0 = time.perf_counter()
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        proc = subprocess.Popen(args, stdout=out, stderr=err, cwd=cwd)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        proc.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        text, error = out.read().decode(errors="replace"), err.read().decode(errors="replace")
    return wall, usage.ru_maxrss / 1024, proc.returncode, text, error


def _worker_json(args: list[str]) -> dict:
    _, _, rc, out, err = _child([sys.executable, str(BENCH), *args])
    lines = out.strip().splitlines()
    if rc != 0 or not lines:
        return {"error": f"{' '.join(args)} exited with {rc}:\n{err}"}
    return json.loads(lines[-1])  # the last line: a library may have printed before it


def run_locate_cli(folder: Path, bare_s: float) -> dict:
    """The whole command in the scene's folder (so that the ``o3dgrasp`` it imports is the
    one on ``PYTHONPATH`` or installed, as for the workers), scored from its POSES.json."""
    import numpy as np

    _, truth, meshes, header = _read_scene(folder)
    out = folder / "POSES.json"
    out.unlink(missing_ok=True)
    sensor = ",".join(f"{v:g}" for v in header["sensor_mm"])
    exe = [sys.executable, "-m", "o3dgrasp", "-q", "locate", "--scene", "scan.npy"]
    for name in meshes:
        exe += ["--part", name]
    exe += ["--sensor", sensor, "--bin", LOCATE_BOX, "--out", out.name]
    wall, peak, rc, _, err = _child(exe, cwd=folder)
    if rc != 0:
        return {"error": f"`o3dgrasp locate` exited with {rc}:\n{err}"}
    data = json.loads(out.read_text(encoding="utf-8"))
    reported = [(i["part"], np.asarray(i["world_from_object"])) for i in data["instances"]]
    score = _score(reported, truth, meshes)
    return {"wall_s": wall, "net_s": wall - bare_s, "peak_rss_mb": peak,
            "reported": score["reported"], "found": score["found"]}  # fmt: skip


def _ms(value: float) -> str:
    return f"{value * 1000:.0f} ms" if value < 1 else f"{value:.2f} s"


def _ratio(value: float) -> str:
    return "–" if math.isnan(value) else f"{value:.2f}"  # NaN: nothing to count


def _median_mm(errors: list[float]) -> str:
    return f"{statistics.median(errors):.2f} mm" if errors else "–"


def _pooled(rows: list[dict]) -> dict:
    counted = sum(r["counted"] for r in rows)
    reports = sum(r["reported"] for r in rows)
    return {
        "recall": sum(r["found"] for r in rows) / counted if counted else float("nan"),
        "precision": sum(r["correct"] for r in rows) / reports if reports else float("nan"),
        "errors": [e for r in rows for e in r["errors_mm"]],
        "found": sum(r["found"] for r in rows),
        "counted": counted,
        "correct": sum(r["correct"] for r in rows),
        "reports": reports,
    }


def _locate_table(rows: dict, cli: dict) -> list[str]:
    good = [r for r in rows.values() if "error" not in r]
    stages = list(good[0]["stages_s"]) if good else []
    lines = [
        "| seed | points | instances (≥ 60 % visible) | reported | recall | precision | "
        "median error |" + "".join(f" {k} |" for k in stages) + " `locate_parts` | peak RSS | "
        "whole `o3dgrasp locate` | minus start-up |",
        "|---|---|---|---|---|---|---|" + "---|" * len(stages) + "---|---|---|---|",
    ]
    for seed, r in rows.items():
        c = cli.get(seed, {})
        if "error" in r:
            last = r["error"].strip().splitlines()[-1]
            lines.append(f"| {seed} | {r.get('points', 0):,} | `locate_parts` failed: {last} |")
            continue
        whole = f"{c['wall_s']:.2f} s | {c['net_s']:.2f} s" if "wall_s" in c else "failed | –"
        lines.append(
            f"| {seed} | {r['points']:,} | {r['instances']} ({r['counted']}) | {r['reported']} | "
            f"{_ratio(r['recall'])} | {_ratio(r['precision'])} | {_median_mm(r['errors_mm'])} |"
            + "".join(f" {_ms(r['stages_s'][k])} |" for k in stages)
            + f" {r['locate_s']:.2f} s | {max(r['peak_rss_mb'], c.get('peak_rss_mb', 0)):.0f} MB"
            f" | {whole} |"
        )
    if good:
        total = _pooled(good)
        wholes = [c["wall_s"] for c in cli.values() if "wall_s" in c]
        nets = [c["net_s"] for c in cli.values() if "net_s" in c]
        whole = "– | – |"
        if wholes:
            whole = f"mean {statistics.mean(wholes):.2f} s | mean {statistics.mean(nets):.2f} s |"
        lines.append(
            f"| **all {len(good)}** | {sum(r['points'] for r in good):,} | "
            f"{sum(r['instances'] for r in good)} ({total['counted']}) | {total['reports']} | "
            f"**{_ratio(total['recall'])}** | **{_ratio(total['precision'])}** | "
            f"**{_median_mm(total['errors'])}** |"
            + "".join(f" {_ms(statistics.mean(r['stages_s'][k] for r in good))} |" for k in stages)
            + f" mean {statistics.mean(r['locate_s'] for r in good):.2f} s | "
            f"{max(r['peak_rss_mb'] for r in good):.0f} MB | " + whole
        )
    return lines


def _holds_table(rows: list[dict]) -> list[str]:
    """``pick --grasps``: the free grasps on the located poses that hold at the true ones
    (tools/bench_holds.py), and the control on the true poses."""
    intro = (
        "`pick --grasps` on the same bins (tools/bench_holds.py: each part's grasps at 1 mm for "
        "a 20 mm pad that seals only wholly covered and four 15 mm rim-sealed cups switched on "
        "only wholly on material; `check_picks` on the located instances, every free grasp "
        "judged at the true poses by o3dgrasp.testing.picking_score: each switched-on pad's "
        "centre and a ring at 0.9 of it meet that part within 1 mm of the TCP plane; on flat "
        "parts also the approach within 5° of the face's normal, the TCP within 1 mm of it and "
        "the pad, less 0.5 mm at its rim, wholly on material). The control: the same on the "
        "true poses."
    )
    header = ("| seed | free grasps (located) | hold | missed the part | off the normal | "
              "off material | free grasps (true poses) | hold |")  # fmt: skip
    lines = [intro, "", header, "|---|---|---|---|---|---|---|---|"]
    total = {"located": [0] * 5, "true": [0] * 5}
    keys = ("free", "holds", "missed_part", "off_normal", "off_material")
    for r in rows:
        h, t = r["holds"]["located"], r["holds"]["true"]
        for key, sums in total.items():
            total[key] = [a + r["holds"][key][k] for a, k in zip(sums, keys, strict=True)]
        lines.append(
            f"| {r['seed']} | {h['free']} | {_share(h['holds'], h['free'])} | {h['missed_part']} | "
            f"{h['off_normal']} | {h['off_material']} | {t['free']} | {_share(t['holds'], t['free'])} |"
        )
    a, b = total["located"], total["true"]
    lines.append(f"| **all** | {a[0]} | **{_share(a[1], a[0])}** | {a[2]} | {a[3]} | {a[4]} | {b[0]} | "
                 f"{_share(b[1], b[0])} |")  # fmt: skip
    return lines


def _share(part: int, whole: int) -> str:
    return f"{part / whole:.3f} ({part})" if whole else "–"


def _side_by_side(rows: dict, recipe: dict) -> list[str]:
    lines = [
        (
            "| seed | locate: recall | precision | median error | time | recipe: recall | "
            "precision | median error | time | registrations (rejected; right) | peak RSS |"
        ),
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    both = []
    for seed, q in recipe.items():
        r = rows[seed]
        if "error" in q:
            lines.append(f"| {seed} | recipe failed: {q['error'].strip().splitlines()[-1]} |")
            continue
        ours = (
            f"{_ratio(r['recall'])} | {_ratio(r['precision'])} | {_median_mm(r['errors_mm'])} | "
            f"{r['locate_s']:.2f} s"
            if "error" not in r
            else "failed | – | – | –"
        )
        late = " (budget spent)" if q["out_of_time"] else ""
        lines.append(
            f"| {seed} | {ours} | {_ratio(q['recall'])} | {_ratio(q['precision'])} | "
            f"{_median_mm(q['errors_mm'])} | {q['recipe_s']:.1f} s{late} | "
            f"{q['registrations']} ({q['rejected']}; {q['right']}) | {q['peak_rss_mb']:.0f} MB |"
        )
        if "error" not in r:
            both.append(seed)
    if both:
        ours, theirs = _pooled([rows[s] for s in both]), _pooled([recipe[s] for s in both])
        lines.append(
            f"| **all {len(both)}** | **{_ratio(ours['recall'])}** ({ours['found']}/{ours['counted']}) | "
            f"**{_ratio(ours['precision'])}** ({ours['correct']}/{ours['reports']}) | "
            f"**{_median_mm(ours['errors'])}** | "
            f"mean {statistics.mean(rows[s]['locate_s'] for s in both):.2f} s | "
            f"**{_ratio(theirs['recall'])}** ({theirs['found']}/{theirs['counted']}) | "
            f"**{_ratio(theirs['precision'])}** ({theirs['correct']}/{theirs['reports']}) | "
            f"**{_median_mm(theirs['errors'])}** | "
            f"mean {statistics.mean(recipe[s]['recipe_s'] for s in both):.1f} s | "
            f"{sum(recipe[s]['registrations'] for s in both)} "
            f"({sum(recipe[s]['rejected'] for s in both)}; "
            f"{sum(recipe[s]['right'] for s in both)}) | "
            f"{max(recipe[s]['peak_rss_mb'] for s in both):.0f} MB |"
        )
    return lines


def locate_section(
    *,
    runs: int,
    bins: int = LOCATE_BINS,
    instances: int = LOCATE_INSTANCES,
    recipe_bins: int = RECIPE_BINS,
    recipe_budget_s: float = RECIPE_BUDGET_S,
) -> tuple[str, bool]:
    """The section's text, and whether every bin gave numbers (no failure anywhere)."""
    import o3dgrasp

    started = time.perf_counter()
    machine = Machine()
    print(f"locate section: o3dgrasp from {Path(o3dgrasp.__file__).parent}", file=sys.stderr)
    seeds = list(range(bins))
    folders = {s: make_locate_scene(s, instances) for s in seeds}  # outside the timed processes
    bare_s = statistics.median(
        _child([sys.executable, "-c", BARE_IMPORTS], cwd=folders[seeds[0]])[0] for _ in range(runs)
    )
    rows, cli, recipe = {}, {}, {}
    common = ["--locate-instances", str(instances)]
    for s in seeds:
        rows[s] = _worker_json(["--locate-worker", str(s), "--runs", str(runs), *common])
        if "error" not in rows[s]:
            cli[s] = run_locate_cli(folders[s], bare_s)
        _progress(f"bin {s}", rows[s], cli.get(s))
    for s in seeds[:recipe_bins]:
        args = ["--recipe-worker", str(s), "--recipe-budget", str(recipe_budget_s), *common]
        recipe[s] = _worker_json(args)
        _progress(f"recipe, bin {s}", recipe[s], None)
    ok = all("error" not in r for r in (*rows.values(), *cli.values(), *recipe.values()))
    took_min = (time.perf_counter() - started) / 60
    lines = [
        (
            f"{machine.line()}; the section took {took_min:.1f} min. {len(seeds)} bins (seeds "
            f"0–{seeds[-1]}) of {instances} sheet-metal parts each (`sheet_layout` + "
            "`pinhole_scan` of o3dgrasp.testing.sheet_bins: 450 x 330 x 150 mm, one sensor 1 m "
            "above the floor, about 1 point/mm² on the floor, 0.2 mm noise), the parts given as "
            f"the STL files of the bin. `locate_parts`: median of {runs} runs (and of each stage) "
            "in a process that had imported Open3D and read the scene; peak RSS: the larger of "
            "that process (before scoring) and the command's. Whole `o3dgrasp locate`: one run "
            "of the command (`--sensor`, `--bin 0,0,0,450,330,150`, `--out POSES.json`), "
            "start-up included; minus start-up: less "
            f"{bare_s:.2f} s, the median wall time of `python -c` importing o3dgrasp.cli, "
            "o3dgrasp.locating.locate (numpy, scipy.fft) and Open3D. Found: within 2 mm (the "
            "largest distance from the reported surface to the true one); recall over the "
            "instances at least 60 % visible, precision over all reports; median error over "
            "the instances found."
        ),
        "",
        *_locate_table(rows, cli),
    ]
    good = [r for r in rows.values() if "error" not in r]
    if good:
        total = _pooled(good)
        times = [r["locate_s"] for r in good]
        lines += [
            "",
            (
                f"Totals over {len(good)} bins: recall {_ratio(total['recall'])} "
                f"({total['found']} of {total['counted']}), precision "
                f"{_ratio(total['precision'])} ({total['correct']} of {total['reports']}), "
                f"median error {_median_mm(total['errors'])}; `locate_parts` "
                f"{statistics.mean(times):.2f} s per bin on average, {max(times):.2f} s at most."
            ),
        ]
    if good:
        lines += ["", *_holds_table(good)]
    if recipe:
        lines += [
            "",
            (
                f"Open3D's registration recipe (tools/o3d_recipe.py) on the first {len(recipe)} "
                "bins, one run each (deterministic), same truths and scoring; its time is the "
                "whole recipe per bin (scene and models prepared, every registration), at most "
                f"{recipe_budget_s:g} s of it before a registration starts; registrations: "
                "RANSAC + ICP runs, those rejected by its acceptance rule, and those (accepted "
                "or not) within 2 mm of a true instance of their part:"
            ),
            "",
            *_side_by_side(rows, recipe),
        ]
    return "\n".join(lines), ok


def _progress(what: str, row: dict, cli: dict | None) -> None:
    """One line on stderr per process run, and the traceback of a failure."""
    if "error" in row:
        print(f"{what}: FAILED\n{row['error']}", file=sys.stderr)
        return
    took = row.get("locate_s", row.get("recipe_s", 0.0))
    text = (f"{what}: {row['reported']} reported, recall {_ratio(row['recall'])}, precision "
            f"{_ratio(row['precision'])}, {took:.1f} s")  # fmt: skip
    if cli:
        text += f"; command {cli['wall_s']:.1f} s" if "wall_s" in cli else "; command FAILED"
        if "error" in cli:
            text += "\n" + cli["error"]
        elif (cli["reported"], cli["found"]) != (row["reported"], row["found"]):
            text += f" (command: {cli['reported']} reported, {cli['found']} found)"
    print(text, file=sys.stderr, flush=True)
