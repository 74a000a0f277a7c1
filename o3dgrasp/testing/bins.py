"""Synthetic filled bins: sample parts dropped into a box, scanned from above.

For the tests of :mod:`o3dgrasp.picking`, ``tools/make_bin_scene.py`` and the benchmark.
World frame, mm, z up; the bin's inner box is ``[0, size] x [0, size] x [0, depth]``.

Parts are placed one after another (:func:`drop`): turned as asked, moved over their
spot, then lowered along -z until they rest on whatever lies below (the floor, parts
dropped before), so that no two parts interpenetrate.  :func:`demo_layout` places the
cases a pick check must get right: a part fully covered by another (which is upside down),
one partly under another, one leaning on the wall, and free ones; :func:`random_layout`
drops random sample parts in layers.  :func:`scan_bin` scans the result with
:func:`~o3dgrasp.testing.scans.synthetic_scan`, and :func:`write_scene` writes the scan,
``POSES.json`` (optionally with pose errors) and the grasps JSONs, made with the API.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from .._open3d import import_open3d
from . import meshes

__all__ = [
    "PlacedPart",
    "bin_shell",
    "demo_layout",
    "drop",
    "make_grasps",
    "random_layout",
    "scan_bin",
    "write_scene",
]

ROOT = Path(__file__).resolve().parents[2]
PARTS = ROOT / "samples" / "parts"
GRIPPERS = ROOT / "samples" / "grippers"
#: The demo bin's inner size, mm.
DEMO_BIN = (450.0, 330.0, 150.0)
#: Gap left between a dropped part and what it rests on, mm.
GAP_MM = 0.05


@dataclass(frozen=True, slots=True)
class PlacedPart:
    """A sample part in the bin: its id, file, object-frame mesh (mm) and pose."""

    id: str
    name: str
    vertices_mm: np.ndarray
    triangles: np.ndarray
    world_from_object: np.ndarray
    role: str = ""

    @property
    def world_vertices(self) -> np.ndarray:
        return meshes.transform_vertices(self.vertices_mm, self.world_from_object)

    @property
    def path(self) -> Path:
        return PARTS / f"{self.name}.stl"


def sample_part(name: str) -> tuple[np.ndarray, np.ndarray]:
    """A sample part's mesh as :func:`o3dgrasp.part.load_part` reads it (mm)."""
    from ..part import load_part

    part = load_part(PARTS / f"{name}.stl")
    return part.vertices_mm, part.triangles


def bin_shell(size=DEMO_BIN, *, wall_mm: float = 8.0) -> tuple[np.ndarray, np.ndarray]:
    """The bin as a solid: a floor slab under z = 0 and four walls around the inner box."""
    x, y, z = size
    w = wall_mm
    boxes = [
        ((x + 2 * w, y + 2 * w, w), (x / 2, y / 2, -w / 2)),
        ((w, y + 2 * w, z + w), (-w / 2, y / 2, (z - w) / 2)),
        ((w, y + 2 * w, z + w), (x + w / 2, y / 2, (z - w) / 2)),
        ((x, w, z + w), (x / 2, -w / 2, (z - w) / 2)),
        ((x, w, z + w), (x / 2, y + w / 2, (z - w) / 2)),
    ]
    vertices, triangles = [], []
    for s, c in boxes:
        v, t = meshes.box(s, center=c)
        triangles.append(t + sum(len(a) for a in vertices))
        vertices.append(v)
    return np.concatenate(vertices), np.concatenate(triangles)


def _surface_points(vertices: np.ndarray, triangles: np.ndarray, per_mm2: float) -> np.ndarray:
    """The vertices and points spread over every triangle (deterministic)."""
    rng = np.random.default_rng(1)
    tri = vertices[triangles]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    count = np.ceil(area * per_mm2).astype(np.int64)
    which = np.repeat(np.arange(len(tri)), count)
    points = meshes.random_triangle_points(tri, which, rng)
    return np.concatenate([vertices, points])


def _top_heights(scene, xy: np.ndarray) -> np.ndarray:
    """Height of the highest surface of *scene* above each (x, y) (-inf where none)."""
    o3d = import_open3d()
    top = 10_000.0
    rays = np.zeros((len(xy), 6), np.float32)
    rays[:, :2], rays[:, 2], rays[:, 5] = xy, top, -1.0
    t = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
    return np.where(np.isfinite(t), top - t, -np.inf)


def drop(
    vertices_mm: np.ndarray,
    triangles: np.ndarray,
    placed: list[tuple[np.ndarray, np.ndarray]],
    *,
    rotation: np.ndarray,
    xy_mm,
) -> np.ndarray:
    """The pose at which a part, turned by *rotation* and centred over *xy_mm*, rests.

    It is lowered along -z onto the meshes in *placed* (world frame, the bin's included)
    until one of its points (vertices and points all over its surface, about one per
    mm²) is :data:`GAP_MM` above them; no point of it then lies under theirs.
    """
    o3d = import_open3d()
    pose = np.eye(4)
    pose[:3, :3] = rotation
    turned = vertices_mm @ rotation.T
    lo, hi = turned.min(axis=0), turned.max(axis=0)
    pose[:2, 3] = np.asarray(xy_mm, float) - (lo[:2] + hi[:2]) / 2
    pose[2, 3] = -lo[2]
    scene = o3d.t.geometry.RaycastingScene()
    for v, t in placed:
        scene.add_triangles(v.astype(np.float32), t.astype(np.uint32))
    points = meshes.transform_vertices(_surface_points(vertices_mm, triangles, 1.0), pose)
    below = _top_heights(scene, points[:, :2])
    pose[2, 3] += float(np.max(below - points[:, 2])) + GAP_MM
    return pose


def _yaw(deg: float) -> np.ndarray:
    return Rotation.from_euler("z", deg, degrees=True).as_matrix()


def demo_layout(*, seed: int = 0, size=DEMO_BIN) -> list[PlacedPart]:
    """The demo bin: six sample parts, each a case a pick check must get right.

    ``hex_covered`` lies on the floor, fully covered by ``ribbed_upside_down`` (the
    ribbed plate upside down, resting on it); ``slots_under`` lies partly under
    ``strip_over``; ``hex_leaning`` leans on the +x wall at about 60 degrees;
    ``bracket`` is an L-bracket lying free.  Yaw angles and spots jitter with *seed*.
    """
    rng = np.random.default_rng(seed)
    x, y, _ = size

    def jitter(mm: float) -> np.ndarray:
        return rng.uniform(-mm, mm, 2)

    flip = Rotation.from_euler("x", 180, degrees=True).as_matrix()
    lean = Rotation.from_euler("y", -60, degrees=True).as_matrix()
    plan = [
        ("hex_covered", "hex_plate", _yaw(rng.uniform(0, 60)), (112, 110) + jitter(3), "covered"),
        (
            "ribbed_upside_down",
            "ribbed_plate",
            _yaw(rng.uniform(-2, 2)) @ flip,
            None,
            "upside down",
        ),
        (
            "slots_under",
            "rect_plate_slots",
            _yaw(rng.uniform(3, 8)),
            (335, 95) + jitter(4),
            "under",
        ),
        ("strip_over", "narrow_strip", _yaw(rng.uniform(80, 100)), (330, 170) + jitter(5), "over"),
        ("hex_leaning", "hex_plate", lean @ _yaw(rng.uniform(0, 60)), None, "leaning"),
        ("bracket", "l_bracket", _yaw(90 + rng.uniform(-10, 10)), (115, 262) + jitter(4), "free"),
    ]
    shell = bin_shell(size)
    placed: list[tuple[np.ndarray, np.ndarray]] = [shell]
    out: list[PlacedPart] = []
    for ident, name, rotation, xy, role in plan:
        v, t = sample_part(name)
        if ident == "ribbed_upside_down":
            xy = out[0].world_vertices[:, :2].mean(axis=0)  # centred over the hexagon
        if ident == "hex_leaning":
            turned = v @ rotation.T
            width = float(np.ptp(turned[:, 0]))
            xy = (x - width / 2 - 1.0, y - 85 + rng.uniform(-5, 5))
        pose = drop(v, t, placed, rotation=rotation, xy_mm=xy)
        if ident == "hex_leaning":
            pose = _lean_on_wall((v, t), pose, placed, wall_x=x)
        part = PlacedPart(ident, name, v, t, pose, role)
        out.append(part)
        placed.append((part.world_vertices, t))
    return out


def _lean_on_wall(mesh, pose: np.ndarray, placed, *, wall_x: float) -> np.ndarray:
    """Slide a tilted part along +x until it is 1 mm from the wall, then drop it again."""
    v, t = mesh
    pose = pose.copy()
    pose[0, 3] += wall_x - 1.0 - float(meshes.transform_vertices(v, pose)[:, 0].max())
    rotation = pose[:3, :3]
    centre = meshes.transform_vertices(v, pose)[:, :2]
    mid = (centre.min(axis=0) + centre.max(axis=0)) / 2
    return drop(v, t, placed, rotation=rotation, xy_mm=mid)


def random_layout(count: int, *, seed: int = 0, size=DEMO_BIN, names=None) -> list[PlacedPart]:
    """*count* random sample parts dropped at random spots and yaws, some upside down."""
    rng = np.random.default_rng(seed)
    names = names or ("hex_plate", "rect_plate_slots", "narrow_strip", "ribbed_plate", "l_bracket")
    placed: list[tuple[np.ndarray, np.ndarray]] = [bin_shell(size)]
    out = []
    cache = {}
    for k in range(count):
        name = names[int(rng.integers(len(names)))]
        if name not in cache:
            cache[name] = sample_part(name)
        v, t = cache[name]
        rotation = _yaw(rng.uniform(0, 360))
        if rng.random() < 0.25:
            rotation = rotation @ Rotation.from_euler("x", 180, degrees=True).as_matrix()
        turned = v @ rotation.T
        half = np.ptp(turned[:, :2], axis=0) / 2
        room = np.maximum(np.asarray(size[:2]) / 2 - half - 1.0, 0.0)
        xy = np.asarray(size[:2]) / 2 + rng.uniform(-room, room)
        pose = drop(v, t, placed, rotation=rotation, xy_mm=xy)
        part = PlacedPart(f"{name}_{k + 1}", name, v, t, pose, "random")
        out.append(part)
        placed.append((part.world_vertices, t))
    return out


def scene_mesh(parts: list[PlacedPart], size=DEMO_BIN) -> tuple[np.ndarray, np.ndarray]:
    """Every placed part and the bin's shell as one mesh (world, mm)."""
    vertices, triangles = [], []
    for v, t in [bin_shell(size)] + [(p.world_vertices, p.triangles) for p in parts]:
        triangles.append(t + sum(len(a) for a in vertices))
        vertices.append(v)
    return np.concatenate(vertices), np.concatenate(triangles)


def scan_bin(
    parts: list[PlacedPart],
    *,
    size=DEMO_BIN,
    points_per_mm2: float = 0.5,
    noise_mm: float = 0.2,
    outlier_fraction: float = 0.002,
    seed: int = 0,
) -> np.ndarray:
    """A scan of the filled bin from straight above (first hits only, noise, outliers)."""
    from .scans import synthetic_scan

    v, t = scene_mesh(parts, size)
    points, _ = synthetic_scan(
        v,
        t,
        towards_sensor=(0.0, 0.0, 1.0),
        points_per_mm2=points_per_mm2,
        noise_mm=noise_mm,
        outlier_fraction=outlier_fraction,
        seed=seed,
    )
    return points


def make_grasps(name: str, folder: Path, *, settings=None, grippers=("pad_small",)) -> bytes:
    """The grasps JSON of a sample part, as ``o3dgrasp grasp`` writes it, with the part's and
    grippers' paths relative to *folder* (where the JSON goes).  *grippers* are sample
    grippers' names or gripper files."""
    from ..document import document_bytes
    from ..gripper import load_gripper
    from ..part import load_part
    from ..pipeline import generate_grasps
    from ..settings import Settings

    settings = settings or Settings(pixel_size_mm=2.0)
    part_file = PARTS / f"{name}.stl"
    files = [Path(g) if str(g).endswith(".toml") else GRIPPERS / f"{g}.toml" for g in grippers]
    result = generate_grasps(load_part(part_file), [load_gripper(f) for f in files], settings)

    def rel(p: Path) -> str:
        return Path(os.path.relpath(p, folder)).as_posix()

    result = replace(
        result,
        part=replace(result.part, path=rel(part_file)),
        grippers=tuple(
            replace(r, gripper=replace(r.gripper, path=rel(Path(r.gripper.path).resolve())))
            for r in result.grippers
        ),
    )
    return document_bytes(result)


def perturbed(pose: np.ndarray, *, error_mm: float, error_deg: float, rng) -> np.ndarray:
    """*pose* moved by N(0, error_mm) along each axis and turned N(0, error_deg) about a
    random axis through the object's origin."""
    out = pose.copy()
    if error_deg > 0:
        axis = rng.normal(size=3)
        turn = Rotation.from_rotvec(
            axis / np.linalg.norm(axis) * math.radians(rng.normal(0, error_deg))
        )
        out[:3, :3] = pose[:3, :3] @ turn.as_matrix()
    if error_mm > 0:
        out[:3, 3] += rng.normal(0, error_mm, 3)
    return out


def write_scene(
    folder: str | os.PathLike[str],
    parts: list[PlacedPart],
    scan: np.ndarray,
    *,
    settings=None,
    grippers=("pad_small",),
    pose_error_mm: float = 0.0,
    pose_error_deg: float = 0.0,
    seed: int = 0,
    scan_name: str = "scan.npy",
) -> dict[str, Path]:
    """Write ``scan`` (float32 .npy, or .ply), ``POSES.json`` and one grasps JSON per part.

    Returns the paths written, by kind (``scan``, ``poses``, and each part's name).
    """
    from .scans import write_cloud

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    written: dict[str, Path] = {}
    for name in dict.fromkeys(p.name for p in parts):
        path = folder / f"{name}.json"
        path.write_bytes(make_grasps(name, folder, settings=settings, grippers=grippers))
        written[name] = path
    scan_path = folder / scan_name
    if scan_name.endswith(".npy"):
        np.save(scan_path, scan.astype(np.float32))
    else:
        write_cloud(scan_path, scan)
    written["scan"] = scan_path
    instances = []
    for p in parts:
        pose = perturbed(
            p.world_from_object, error_mm=pose_error_mm, error_deg=pose_error_deg, rng=rng
        )
        instances.append(
            {
                "id": p.id,
                "grasps": f"{p.name}.json",
                "world_from_object": np.round(pose, 6).tolist(),
            }
        )
    lines = ",\n".join("  " + json.dumps(i) for i in instances)
    text = '{"units": "mm",\n "instances": [\n' + lines + "\n ]}\n"
    (folder / "POSES.json").write_text(text, encoding="utf-8")
    written["poses"] = folder / "POSES.json"
    return written
