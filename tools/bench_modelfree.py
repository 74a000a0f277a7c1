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

#: The bench's grippers (TOML), named as in the table.
GRIPPERS = {
    "pad_20": """name = "pad_20"
kind = "vacuum"
compliance = 1.0
vacuum_kpa = 60.0
max_open_fraction = 0.0
[[pads]]
shape = "circle"
diameter = 20.0
x = 0.0
y = 0.0
""",
    "cups_12": """name = "cups_12"
kind = "vacuum"
compliance = 1.0
vacuum_kpa = 60.0
max_open_fraction = 0.0
"""
    + "".join(
        f'[[pads]]\nshape = "circle"\ndiameter = 12.0\nx = {x:g}\ny = {y:g}\n'
        for x, y in ((-15, -15), (15, -15), (-15, 15), (15, 15))
    ),
    "magnet_40x20": """name = "magnet_40x20"
kind = "magnetic"
compliance = 0.5
holding_n_per_cm2 = 12.0
[[pads]]
shape = "rect"
width = 40.0
height = 20.0
x = 0.0
y = 0.0
""",
}
BIN = ((0.0, 0.0, 0.0), (450.0, 330.0, 150.0))
SENSOR = (225.0, 165.0, 1000.0)
THICKNESS_MM = 3.0
DENSITY = 7.85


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
        available = judge.holding_grasps(g, truth)
        p1, _p10, good, den = judge.precision_at(holds, offered[:, :3, 3], available)
        row["grippers"][g.name] = {"offered": len(offered), "available": available, "p1": p1,
                                   "good10": good, "den10": den}  # fmt: skip
    return row


def main(bins: int) -> list[dict]:
    with tempfile.TemporaryDirectory() as tmp:
        grippers = load_grippers(Path(tmp))
        rows = []
        for seed in range(bins):
            row = run_bin(seed, grippers)
            rows.append(row)
            print(f"bin {seed}: {row['points']} points, {row['seconds']:.1f} s; " + "; ".join(
                f"{n} p@1 {v['p1']:.0f} p@10 {v['good10']}/{v['den10']} (offered {v['offered']}, A {v['available']})"
                for n, v in row["grippers"].items()), flush=True)  # fmt: skip
    print(table(rows))
    return rows


def table(rows: list[dict]) -> str:
    lines = ["| gripper | bins | p@1 | p@10 | offered | median time per bin |", "|---|---|---|---|---|---|"]
    for name in GRIPPERS:
        p1 = [r["grippers"][name]["p1"] for r in rows]
        good = sum(r["grippers"][name]["good10"] for r in rows)
        den = sum(r["grippers"][name]["den10"] for r in rows)
        offered = sum(r["grippers"][name]["offered"] for r in rows)
        lines.append(f"| {name} | {len(rows)} | **{statistics.mean(p1):.2f}** | "
                     f"**{good / den if den else 1.0:.2f}** ({good}/{den}) | {offered} | "
                     f"{statistics.median(r['seconds'] for r in rows):.1f} s |")  # fmt: skip
    return "\n".join(lines)


if __name__ == "__main__":
    import sys

    main(int(sys.argv[1]) if len(sys.argv) > 1 else 20)
