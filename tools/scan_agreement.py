"""How well a scanned point cloud stands in for the CAD part: the agreement table.

For every sample part (samples/parts/*.stl) this synthesises a one-sided scan (what a
sensor above the part sees: about 1 point per mm², 0.3 mm Gaussian noise along the
normal, 1 % outliers, fixed seed), writes it as a PLY, loads it through the point-cloud
source exactly as ``o3dgrasp grasp scan.ply`` would, runs the pipeline on both and
prints the figures of docs/plugins.md:

* top-5 position / approach: over the scan's five best grasps of each gripper, the
  largest distance to a CAD grasp of the same gripper (one whose approach is within 3°)
  and the largest approach angle to it (required: 2 mm, 3°);
* H_og / H_c RMS: top view, over the CAD's part pixels where the gripper may grasp (required: 0.05);
* holes: CAD holes whose inside is still empty in the scan's mask (required: all);
* moved: the scan moved by a random rigid motion, grasps compared rank by rank with
  the first scan's grasps moved with it (position mm / approach deg).

    python tools/scan_agreement.py                 # print the table
    python tools/scan_agreement.py --write         # also update docs/plugins.md
    python tools/scan_agreement.py --methods       # height field vs Poisson vs ball pivoting

``--methods`` runs the same comparison on ``plate_holes.stl`` with the scan turned into a
mesh three ways: the point-cloud source's height field, Open3D's screened Poisson
reconstruction (depth 8, the 10 % least dense vertices trimmed) and ball pivoting
(radii 1.5 and 3 point spacings), after the same outlier removal and oriented normals.
"""

from __future__ import annotations

import argparse
import re
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PARTS = sorted((ROOT / "samples/parts").glob("*.stl"))
GRIPPERS = [ROOT / "samples/grippers/pad_small.toml", ROOT / "samples/grippers/pad_large.toml"]
DOC = ROOT / "docs/plugins.md"
# Moved scans: the same grasps up to float rounding, and a ray that lands on the other
# triangle of a cell's (slightly folded) quad.
LIMITS = {"position_mm": 2.0, "angle_deg": 3.0, "rms": 0.05, "moved_mm": 0.01, "moved_deg": 0.5}


def measure(
    part_path: Path, *, pixel_size: float, seed: int, workdir: Path, overlap: str = "contact"
) -> list[dict]:
    """All figures of one sample part, one row per gripper."""
    from o3dgrasp import Settings, generate_grasps, load_gripper, load_part
    from o3dgrasp.holding import part_mass_kg
    from o3dgrasp.testing import shapes
    from o3dgrasp.testing.scans import (
        cad_run_like,
        compare_motion,
        compare_runs,
        synthetic_scan,
        write_cloud,
    )

    grippers = [load_gripper(g) for g in GRIPPERS]
    cad = load_part(part_path)
    # A one-sided scan is an open mesh without a volume: both runs get the CAD part's mass.
    settings = Settings(
        pixel_size_mm=pixel_size,
        mass_kg=part_mass_kg(cad, density_g_cm3=7.85),
        overlap_mode=overlap,
    )
    points, normals = synthetic_scan(cad.vertices_mm, cad.triangles, seed=seed)
    scan_path = write_cloud(workdir / f"{part_path.stem}.ply", points)
    t0 = time.perf_counter()
    scan = load_part(scan_path, pixel_size_mm=pixel_size)
    load_s = time.perf_counter() - t0
    scan_result = generate_grasps(scan, grippers, settings)
    cad_result = cad_run_like(scan_result, cad, grippers, settings=settings)
    agreement = compare_runs(cad_result, scan_result)

    motion = shapes.random_rigid_transform(seed + 1)
    moved_points = shapes.transform_vertices(points, motion)
    moved_normals = normals @ motion[:3, :3].T  # the file's normals tell the sensor's side
    moved_path = write_cloud(workdir / f"{part_path.stem}_moved.ply", moved_points, moved_normals)
    moved = load_part(moved_path, pixel_size_mm=pixel_size)
    moved_result = generate_grasps(moved, grippers, settings)
    moved_p, moved_a = compare_motion(scan_result, moved_result, motion)
    return [
        {
            "part": part_path.name,
            "gripper": a.gripper,
            "points": len(points),
            "load_s": load_s,
            "position_mm": a.position_mm,
            "angle_deg": a.angle_deg,
            "strict_position_mm": a.strict_position_mm,
            "og_rms": a.og_rms,
            "combined_rms": a.combined_rms,
            "holes": a.holes,
            "holes_open": a.holes_open,
            "moved_position_mm": moved_p,
            "moved_angle_deg": moved_a,
        }
        for a in agreement
    ]


def passes(row: dict) -> bool:
    return not misses(row)


def table(rows: list[dict], *, pixel_size: float, seed: int, overlap: str = "contact") -> str:
    import os
    import platform

    caption = (
        f"Scans: 1 point/mm² of the outline seen from +z, 0.3 mm noise along the normal, "
        f"1 % outliers, seed {seed}; pixel {pixel_size:g} mm; grid 10 mm; {overlap} overlap; "
        f"machine: {platform.machine()}, {os.cpu_count()} cores."
    )
    header = (
        "| part | gripper | points | scan load | top-5 position (own picks) | top-5 approach "
        "| H_og RMS | H_c RMS | holes open | moved: position / approach | all met |"
    )
    lines = [caption, "", header, "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(
            f"| `{r['part']}` | {r['gripper']} | {r['points']:,} | {r['load_s']:.2f} s "
            f"| {r['position_mm']:.2f} mm ({_mm(r['strict_position_mm'])}) "
            f"| {r['angle_deg']:.2f}° | {r['og_rms']:.4f} | {r['combined_rms']:.4f} "
            f"| {r['holes_open']} / {r['holes']} "
            f"| {r['moved_position_mm']:.1e} mm / {r['moved_angle_deg']:.2f}° "
            f"| {'yes' if passes(r) else '**no**'} |"
        )
    required = (
        f"Required: position ≤ {LIMITS['position_mm']:g} mm and approach ≤ "
        f"{LIMITS['angle_deg']:g}° (against every near-best CAD position in "
        f"its grid cell; in brackets: against the CAD's own picks only), RMS ≤ "
        f"{LIMITS['rms']:g}, every hole open; a moved scan gives the same grasps "
        f"(≤ {LIMITS['moved_mm']:g} mm, ≤ {LIMITS['moved_deg']:g}°)."
    )
    lines += ["", required]
    return "\n".join(lines)


def misses(row: dict) -> list[str]:
    """The figures of *row* beyond their limits, as ``name value``."""
    checks = [
        ("position", row["position_mm"], LIMITS["position_mm"], "{:.2f} mm"),
        ("approach", row["angle_deg"], LIMITS["angle_deg"], "{:.2f}°"),
        ("H_og RMS", row["og_rms"], LIMITS["rms"], "{:.3f}"),
        ("H_c RMS", row["combined_rms"], LIMITS["rms"], "{:.3f}"),
        ("moved position", row["moved_position_mm"], LIMITS["moved_mm"], "{:.1e} mm"),
        ("moved approach", row["moved_angle_deg"], LIMITS["moved_deg"], "{:.2f}°"),
    ]
    out = [f"{name} {fmt.format(value)}" for name, value, limit, fmt in checks if value > limit]
    if row["holes_open"] != row["holes"]:
        out.append(f"holes {row['holes_open']} / {row['holes']}")
    return out


def seed_summary(rows: list[dict], *, overlap: str) -> str:
    """Rows over several seeds: how many meet every figure, and each miss."""
    seeds = sorted({r["seed"] for r in rows})
    failed = [r for r in rows if not passes(r)]
    lines = [
        (
            f"{overlap} overlap, seeds {seeds[0]}–{seeds[-1]}: {len(rows) - len(failed)} of "
            f"{len(rows)} rows meet every figure."
        ),
        "",
        "| seed | part | gripper | beyond the limits |",
        "|---|---|---|---|",
    ]
    lines += [
        f"| {r['seed']} | `{r['part']}` | {r['gripper']} | {', '.join(misses(r))} |"
        for r in failed
    ]
    worst = {}
    for r in rows:
        key = (r["part"], r["gripper"])
        worst[key] = max(worst.get(key, 0.0), r["combined_rms"])
    lines += ["", "Largest H_c RMS over the seeds: " + ", ".join(
        f"{p.removesuffix('.stl')}/{g} {v:.3f}" for (p, g), v in sorted(worst.items())
    ) + "."]
    return "\n".join(lines)


def _mm(value: float) -> str:
    return "none within 3°" if value == float("inf") else f"{value:.2f} mm"


def compare_methods(*, pixel_size: float, seed: int) -> str:
    """The agreement of three ways to mesh the same scan of plate_holes.stl."""
    import numpy as np

    from o3dgrasp import Settings, generate_grasps, load_gripper, load_part
    from o3dgrasp._open3d import import_open3d
    from o3dgrasp.holding import part_mass_kg
    from o3dgrasp.part import make_part
    from o3dgrasp.sources.pointcloud import point_spacing_mm, points_to_geometry
    from o3dgrasp.testing.scans import cad_run_like, compare_runs, synthetic_scan

    o3d = import_open3d()
    grippers = [load_gripper(g) for g in GRIPPERS]
    cad = load_part(ROOT / "samples/parts/plate_holes.stl")
    settings = Settings(pixel_size_mm=pixel_size, mass_kg=part_mass_kg(cad, density_g_cm3=7.85))
    points, _ = synthetic_scan(cad.vertices_mm, cad.triangles, seed=seed)
    up = np.array([0.0, 0.0, 1.0])

    def cleaned():
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
        cloud, _ = cloud.remove_statistical_outlier(nb_neighbors=20, std_ratio=2.0)
        d = point_spacing_mm(np.asarray(cloud.points))
        cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=3 * d, max_nn=30))
        cloud.orient_normals_to_align_with_direction(up)
        return cloud, d

    def heightfield():
        g = points_to_geometry(points, pixel_size_mm=pixel_size)
        return g.vertices, g.triangles

    def poisson():
        cloud, _ = cleaned()
        mesh, density = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(cloud, depth=8)
        density = np.asarray(density)
        mesh.remove_vertices_by_mask(density < np.quantile(density, 0.1))
        return np.asarray(mesh.vertices), np.asarray(mesh.triangles)

    def ball_pivoting():
        cloud, d = cleaned()
        radii = o3d.utility.DoubleVector([1.5 * d, 3.0 * d])
        mesh = o3d.geometry.TriangleMesh.create_from_point_cloud_ball_pivoting(cloud, radii)
        return np.asarray(mesh.vertices), np.asarray(mesh.triangles)

    lines = [
        (
            f"`plate_holes.stl`, {len(points):,} points (seed {seed}), pixel {pixel_size:g} mm; "
            "worst of pad_small and pad_large."
        ),
        "",
        "| method | mesh time | top-5 position | top-5 approach | H_og RMS | H_c RMS | holes open |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, build in (
        ("height field (this source)", heightfield),
        ("Poisson depth 8, 10 % trimmed", poisson),
        ("ball pivoting 1.5 / 3 spacings", ball_pivoting),
    ):
        t0 = time.perf_counter()
        vertices, triangles = build()
        seconds = time.perf_counter() - t0
        part = make_part(vertices, triangles, path=name, seen_from=up)
        scan_run = generate_grasps(part, grippers, settings)
        a = compare_runs(cad_run_like(scan_run, cad, grippers, settings=settings), scan_run)
        lines.append(
            f"| {name} | {seconds:.1f} s | {max(x.position_mm for x in a):.2f} mm "
            f"| {max(x.angle_deg for x in a):.2f}° | {max(x.og_rms for x in a):.4f} "
            f"| {max(x.combined_rms for x in a):.4f} | {a[0].holes_open} / {a[0].holes} |"
        )
    return "\n".join(lines)


def write_block(name: str, text: str, doc: Path = DOC) -> None:
    """Replace the text between ``<!-- NAME:begin -->`` and ``<!-- NAME:end -->`` in *doc*."""
    begin, end = f"<!-- {name}:begin -->", f"<!-- {name}:end -->"
    content = doc.read_text()
    pattern = re.compile(re.escape(begin) + ".*?" + re.escape(end), re.DOTALL)
    if not pattern.search(content):
        raise SystemExit(f"{doc}: no {begin} … {end} block to update")
    doc.write_text(pattern.sub(lambda _: f"{begin}\n{text}\n{end}", content))
    print(f"updated {doc.relative_to(ROOT)} ({name})", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--pixel-size", type=float, default=1.0, metavar="MM")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--seeds", type=int, metavar="N",
        help="instead of the table: a summary over seeds 0 … N-1 (what misses, where)",
    )
    parser.add_argument(
        "--overlap", choices=("contact", "paper"), default="contact",
        help="the heatmaps' overlap rule (Settings.overlap_mode; default contact)",
    )
    parser.add_argument("--part", action="append", help="only these sample parts (file names)")
    parser.add_argument(
        "--write", action="store_true", help=f"update the table in {DOC.relative_to(ROOT)}"
    )
    parser.add_argument(
        "--methods", action="store_true", help="compare ways to mesh a scan (plate_holes.stl)"
    )
    args = parser.parse_args(argv)
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    if args.methods:
        text = compare_methods(pixel_size=args.pixel_size, seed=args.seed)
        print(text)
        if args.write:
            write_block("scan-methods", text)
        return 0
    parts = [p for p in PARTS if not args.part or p.name in args.part]
    seeds = range(args.seeds) if args.seeds else [args.seed]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in seeds:
            for part in parts:
                found = measure(part, pixel_size=args.pixel_size, seed=seed, workdir=Path(tmp),
                                overlap=args.overlap)
                rows += [dict(r, seed=seed) for r in found]
                print(f"  seed {seed}, {part.name}: done", file=sys.stderr)
    if args.seeds:
        print(seed_summary(rows, overlap=args.overlap))
        return 0 if all(passes(r) for r in rows) else 1
    text = table(rows, pixel_size=args.pixel_size, seed=args.seed, overlap=args.overlap)
    print(text)
    if args.write:
        write_block("scan-agreement", text)
    return 0 if all(passes(r) for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
