"""``tools/bench.py --model-free``: ``pick --model-free`` judged on the true scene.

Bins of ``o3dgrasp.testing.sheet_bins`` (10 sheet-metal parts, one pinhole sensor 1 m
above), three grippers (a Ø20 mm pad that seals only wholly covered, four Ø12 mm cups,
a 40 x 20 mm magnet), each offered grasp judged by ``o3dgrasp.testing.modelfree_score``
against the meshes at their true poses: p@1 and p@10 per gripper, and the time.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from normal_std import normal_std_grasps

from o3dgrasp.testing.modelfree_score import GRIPPERS

BIN = ((0.0, 0.0, 0.0), (450.0, 330.0, 150.0))
SENSOR = (225.0, 165.0, 1000.0)
THICKNESS_MM = 3.0
DENSITY = 7.85
#: A part nothing lies on shows at least this share of its up-facing surface.
BARE = 0.98


def load_grippers(folder: Path):
    from o3dgrasp.gripper import load_gripper

    out = []
    for name, text in GRIPPERS.items():
        path = folder / f"{name}.toml"
        path.write_text(text, encoding="utf-8")
        out.append(load_gripper(path))
    return out


def run_bin(seed: int, grippers, *, instances: int = 10) -> dict:
    from o3dgrasp.picking.inputs import box_bin
    from o3dgrasp.picking.modelfree import ModelFreeSettings, model_free_picks
    from o3dgrasp.results.picking import PickSettings
    from o3dgrasp.testing import modelfree_score as judge
    from o3dgrasp.testing import sheet_bins as sb

    placed = sb.sheet_layout(instances, seed=seed)
    scan = sb.pinhole_scan(placed, seed=seed)
    truth = judge.true_scene(placed, *BIN, density_g_cm3=DENSITY)
    # A (p@10's denominator) counts on the parts nothing lies on, at the mass the command
    # is told.
    bare = np.flatnonzero(sb.visible_fractions(placed, sensor_mm=SENSOR) >= BARE)
    at_told = judge.told(truth, thickness_mm=THICKNESS_MM, density_g_cm3=DENSITY)
    t0 = time.perf_counter()
    result = model_free_picks(
        scan, grippers, bin_geometry=box_bin(*BIN),
        settings=ModelFreeSettings(PickSettings(sensor_mm=SENSOR), thickness_mm=THICKNESS_MM,
                                   density_g_cm3=DENSITY),
    )  # fmt: skip
    seconds = time.perf_counter() - t0
    row = {"seed": seed, "points": len(scan), "seconds": seconds, "grippers": {}}
    scene = result.pick.scene
    for g in grippers:
        poses = []
        for i in result.pick.order:
            inst, picks = scene.instances[i], result.pick.instances[i]
            k = picks.free[[inst.grippers[j].name == g.name for j in inst.gripper_index[picks.free]]]
            poses.append(picks.world_from_tcp[k])
        offered = np.concatenate(poses) if poses else np.zeros((0, 4, 4))
        holds = judge.judge(offered, g, truth)
        available = judge.holding_grasps(g, at_told, parts=bare)
        p1, _p10, good, den = judge.precision_at(holds, offered[:, :3, 3], available)
        base = normal_std_grasps(scan, g, sensor_mm=SENSOR, box=BIN)
        b1, _b10, bgood, bden = judge.precision_at(judge.judge(base, g, truth), base[:, :3, 3], available)
        row["grippers"][g.name] = {"offered": len(offered), "held": int(holds.sum()),
                                   "available": available, "p1": p1,
                                   "good10": good, "den10": den, "std_p1": b1, "std_good10": bgood,
                                   "std_den10": bden}  # fmt: skip
    return row


def section(bins: int) -> str:
    """The benchmark's block for docs/performance.md (progress on stderr)."""
    import os
    import sys

    with tempfile.TemporaryDirectory() as tmp:
        grippers = load_grippers(Path(tmp))
        rows = []
        for seed in range(bins):
            row = run_bin(seed, grippers)
            rows.append(row)
            print(f"bin {seed}: {row['points']} points, {row['seconds']:.1f} s; " + "; ".join(
                f"{n} p@1 {v['p1']:.0f} p@10 {v['good10']}/{v['den10']} (offered {v['offered']}, "
                f"A {v['available']}; Normal-STD {v['std_p1']:.0f}, {v['std_good10']}/{v['std_den10']})"
                for n, v in row["grippers"].items()), file=sys.stderr, flush=True)  # fmt: skip
        whole, start = command_seconds(Path(tmp))
    load = os.getloadavg()[0]
    head = (
        f"Machine: {os.cpu_count()} cores (load average {load:.1f} at the end). {bins} bins (seeds "
        f"0–{bins - 1}) of `sheet_layout(10)` + `pinhole_scan` (o3dgrasp.testing.sheet_bins: 450 x 330 x "
        f"150 mm, one sensor 1 m above the floor), `pick --model-free` told {THICKNESS_MM:g} mm and "
        f"{DENSITY:g} g/cm³ (the thickest sheet is 3 mm), each offered grasp judged on the true scene "
        "(o3dgrasp.testing.modelfree_score). p@1: the first grasp in pick order holds (none offered: "
        "right only when A is 0); p@10: of the first ten 20 mm apart, pooled, over max(offered, min(10, A)) "
        f"per bin, A the holding grasps 20 mm apart on the parts at least {BARE:.0%} visible, at the "
        "mass the command was told. Normal-STD: SuctionNet's baseline (tools/normal_std.py), judged "
        "the same way with the same A. Time: `model_free_picks` per bin, all three grippers, in one "
        "process."
    )
    speed = (
        f"Whole `o3dgrasp pick --model-free` (bin 0, {rows[0]['points']:,} points, the Ø20 pad and the "
        f"cups, `--out`): best of 3 {whole:.2f} s, less the best of 3 `python -c \"import o3dgrasp, "
        f"open3d, scipy\"` ({start:.2f} s), interleaved: **{whole - start:.2f} s**."
    )
    return "\n\n".join([head, table(rows), speed])


def command_seconds(folder: Path) -> tuple[float, float]:
    """Best of 3 of the whole ``pick --model-free`` command on bin 0 with the pad and the
    cups, and best of 3 of a Python that imports o3dgrasp, Open3D and scipy, interleaved."""
    import subprocess
    import sys

    from o3dgrasp.testing import sheet_bins as sb

    placed = sb.sheet_layout(10, seed=0)
    np.save(folder / "scan.npy", sb.pinhole_scan(placed, seed=0))
    command = [sys.executable, "-m", "o3dgrasp", "pick", "--scene", str(folder / "scan.npy"),
               "--model-free", "-g", str(folder / "pad_20.toml"), "-g", str(folder / "cups_12.toml"),
               "--bin", ",".join(f"{x:g}" for x in (*BIN[0], *BIN[1])), "--sensor",
               ",".join(f"{x:g}" for x in SENSOR), "--thickness", f"{THICKNESS_MM:g}", "--out",
               str(folder / "picks.json"), "--quiet"]  # fmt: skip
    imports = [sys.executable, "-c", "import o3dgrasp, open3d, scipy"]
    whole, start = [], []
    for _ in range(3):
        for runs, argv in ((whole, command), (start, imports)):
            t0 = time.perf_counter()
            subprocess.run(argv, check=True, capture_output=True)
            runs.append(time.perf_counter() - t0)
    return min(whole), min(start)


def table(rows: list[dict]) -> str:
    lines = [
        "| gripper | bins | p@1 | p@10 | offered (holding) | Normal-STD p@1 | Normal-STD p@10 | median time per bin |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name in GRIPPERS:
        v = [r["grippers"][name] for r in rows]
        good, den = sum(x["good10"] for x in v), sum(x["den10"] for x in v)
        sgood, sden = sum(x["std_good10"] for x in v), sum(x["std_den10"] for x in v)
        lines.append(
            f"| {name} | {len(rows)} | **{statistics.mean(x['p1'] for x in v):.2f}** | "
            f"**{good / den if den else 1.0:.2f}** ({good}/{den}) | {sum(x['offered'] for x in v)} "
            f"({sum(x['held'] for x in v)}) | "
            f"{statistics.mean(x['std_p1'] for x in v):.2f} | {sgood / sden if sden else 1.0:.2f} "
            f"({sgood}/{sden}) | {statistics.median(r['seconds'] for r in rows):.1f} s |"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    import sys

    print(section(int(sys.argv[1]) if len(sys.argv) > 1 else 20))
