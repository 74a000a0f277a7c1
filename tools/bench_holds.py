"""The ``pick --grasps`` part of tools/bench.py's locating section: do the free grasps
``pick`` reports on the located poses hold the parts where they really lie?

Each part of a bin gets one grasps JSON (``o3dgrasp grasp`` at 1 mm with the two
grippers below, written once beside the bin's scan).  ``check_picks`` runs on the
instances ``locate_parts`` found, and every free grasp is judged at the true poses by
:func:`o3dgrasp.testing.picking_score.free_grasps_hold`; as a control, the same on the
true poses themselves (what is lost there is the judge's or the gripper model's, not
the locator's).

The judge asks every switched-on pad to lie wholly on its part.  The sample grippers
promise less (``pad_small`` seals over 25 % open, ``cups_4`` switches a cup on at 90 % of
it on material), so the benchmark's grippers promise exactly that: a 20 mm pad that
seals only when wholly covered, and four 15 mm rim-sealed cups switched on only when
wholly on material.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

#: The grippers of the benchmark (TOML, written beside the bin's parts).
GRIPPERS = {
    "sealed_pad": """name = "sealed_pad"
kind = "vacuum"
compliance = 2.0
vacuum_kpa = 60.0
seal = "foam"
max_open_fraction = 0.0
[[pads]]
shape = "circle"
diameter = 20.0
[[body]]
shape = "cylinder"
diameter = 20.0
z_min = 3.0
z_max = 60.0
""",
    "sealed_cups": """name = "sealed_cups"
kind = "vacuum"
compliance = 1.5
vacuum_kpa = 70.0
switchable = true
pad_min_overlap = 1.0
seal = "rim"
rim_width = 2.0
"""
    + "".join(
        f'[[pads]]\nshape = "circle"\ndiameter = 15.0\nx = {x:.1f}\ny = {y:.1f}\n'
        for x, y in ((-20, -20), (20, -20), (-20, 20), (20, 20))
    )
    + '[[body]]\nshape = "box"\nwidth = 60.0\nheight = 60.0\nz_min = 8.0\nz_max = 20.0\n',
}


def grasps_files(folder: Path, part_files: list[str]) -> dict[str, str]:
    """Per part file (in *folder*), its grasps JSON with both grippers, written once."""
    from o3dgrasp.cli import main

    grippers = []
    for name, text in GRIPPERS.items():
        path = folder / f"{name}.toml"
        if not path.exists() or path.read_text() != text:
            path.write_text(text)
        grippers += ["-g", str(path)]
    out = {}
    for name in part_files:
        target = folder / f"{Path(name).stem}.grasps.json"
        if not target.exists():
            partial = target.with_suffix(".partial.json")
            code = main(["-q", "grasp", str(folder / name), *grippers, "--out", str(partial)])
            if code != 0:
                raise RuntimeError(f"o3dgrasp grasp {name} exited with {code}")
            partial.replace(target)
        out[name] = str(target)
    return out


def hold_scores(folder: Path, scan, located, truth, meshes, *, sensor_mm, box: str) -> dict:
    """Free grasps that hold, at the located poses and (the control) at the true ones."""
    import numpy as np

    from o3dgrasp.locating.model import build_model
    from o3dgrasp.picking import check_picks
    from o3dgrasp.picking.inputs import located_scene, parse_bin, read_grasps
    from o3dgrasp.results.locating import LocatedInstance
    from o3dgrasp.results.picking import PickSettings
    from o3dgrasp.testing.locating_score import match_instances
    from o3dgrasp.testing.picking_score import free_grasps_hold

    files = grasps_files(folder, [Path(p.path).name for p in located.parts])
    parts = tuple(dataclasses.replace(p, grasps_path=files[Path(p.path).name]) for p in located.parts)
    grasps = {f: read_grasps(f) for f in files.values()}
    flat = {Path(p.path).name: not build_model(p.name, p.part).bent for p in parts}
    bin_geometry = parse_bin(box)
    settings = PickSettings(sensor_mm=tuple(sensor_mm))
    index = {Path(p.path).name: k for k, p in enumerate(parts)}
    out = {}
    truth_instances = tuple(
        LocatedInstance(
            id=f"true_{j}",
            part_index=index[name],
            world_from_object=np.asarray(pose, np.float64),
            symmetric_to=np.zeros((0, 4, 4)),
            fitness=1.0,
            rmse_mm=0.0,
            visible_fraction=float(visible),
            pixels=np.zeros(0, np.int64),
        )
        for j, (name, pose, visible) in enumerate(truth)
    )
    for key, instances in (("located", located.instances), ("true", truth_instances)):
        result = dataclasses.replace(located, parts=parts, instances=tuple(instances))
        scene = located_scene(scan, result, grasps, scan_path=str(folder / "scan.npy"), bin=bin_geometry,
                              poses_path="<located>")  # fmt: skip
        picks = check_picks(scene, settings)
        reported = [(Path(parts[i.part_index].path).name, i.world_from_object) for i in instances]
        score = match_instances(reported, truth, meshes)
        h = free_grasps_hold(picks, score, truth, meshes, flat=flat)
        out[key] = dataclasses.asdict(h)
    return out
