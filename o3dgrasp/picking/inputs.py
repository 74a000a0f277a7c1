"""Reading a bin-picking scene: the scan, ``POSES.json``, the grasps JSONs, the bin.

``POSES.json`` and the grasps JSONs are read by their readers in :mod:`o3dgrasp.document`.
Each instance names the grasps JSON that ``o3dgrasp grasp`` wrote for its part; that file
names the part file and the gripper files, whose relative paths are tried beside the
grasps JSON first, then from the current folder, and which must still be the files the
grasps were made for.
Everything is converted to mm: ``POSES.json``'s translations (and the scan and a box bin,
which are in its units unless told otherwise) by its ``units``, each grasps JSON's by its
own (the part file's).  A bad or inconsistent entry is a one-line error naming the file
and the entry.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import _checks
from ..errors import InvalidInputError, SourceError
from ..results.picking import BinGeometry, BinScene, InstanceGrasps
from ..settings import UNITS_TO_MM, check_units

__all__ = ["box_bin", "load_scene", "located_scene", "parse_bin", "read_grasps", "read_scan"]

#: Fewer scan points than this describe no bin.
MIN_SCAN_POINTS = 100


@dataclass(frozen=True, slots=True)
class GraspsFile:
    """A grasps JSON read back: the part, the grippers and every grasp's arrays (mm)."""

    path: str
    part: object
    grippers: tuple
    gripper_index: np.ndarray
    rank: np.ndarray
    score: np.ndarray
    object_from_tcp: np.ndarray
    pads_on: np.ndarray
    holds: np.ndarray


def _resolve(name: str, base: Path, *, where: str, what: str) -> Path:
    p = Path(name)
    if p.is_absolute():
        candidates = [p]
    else:
        candidates = [base / p, Path.cwd() / p]
    for c in candidates:
        if c.exists():
            return c
    tried = " nor ".join(str(c) for c in dict.fromkeys(candidates))
    raise SourceError(f"{where}: its {what} {name!r} is not found ({tried})")


def read_grasps(
    path: str | os.PathLike[str], *, grippers: tuple[str, ...] | None = None
) -> GraspsFile:
    """Read a grasps JSON, its part file and its gripper files; check they still agree.

    *grippers* keeps only the grasps of the grippers of those names (each must be there).
    """
    from ..document.grasps import read_grasps_document
    from ..gripper import load_gripper
    from ..part import PartRequest, load_part

    p = Path(path)
    where = str(p)
    doc = read_grasps_document(p)
    if not doc.part_path:
        raise InvalidInputError(f"{where}: `part.path` is missing")
    scale = doc.mm_per_unit
    part_path = _resolve(doc.part_path, p.parent, where=where, what="part file")
    request = PartRequest(
        str(part_path), units=doc.units, body=doc.part_body, pixel_size_mm=doc.pixel_size or 1.0
    )
    part = load_part(request)
    _check_part(part, doc, where=where, part_path=part_path)
    wanted = doc.grippers
    if grippers is not None:
        for name in grippers:
            doc.gripper(name)  # each must be there
        wanted = tuple(g for g in wanted if g.name in grippers)
    loaded, blocks = [], []
    for entry in wanted:
        at = f"{where}: gripper {entry.name!r}"
        if not entry.path:
            raise InvalidInputError(f"{at}: `path` is missing")
        gripper = load_gripper(_resolve(entry.path, p.parent, where=at, what="gripper file"))
        if gripper.name != entry.name:
            raise InvalidInputError(
                f"{at}: its file {entry.path} now names the gripper {gripper.name!r}; "
                "rerun o3dgrasp grasp"
            )
        if not len(entry):
            continue
        if entry.pads_on.shape[1] != gripper.pad_count:
            raise InvalidInputError(
                f"{at}: its grasps have {entry.pads_on.shape[1]} pads, the gripper file "
                f"{gripper.pad_count}: the file changed since; rerun o3dgrasp grasp"
            )
        blocks.append((len(loaded), entry, gripper))
        loaded.append(gripper)
    if not loaded:
        raise InvalidInputError(f"{where}: holds no grasps")
    width = max(g.pad_count for g in loaded)
    on = np.zeros((sum(len(e) for _, e, _ in blocks), width), bool)
    row = 0
    for _, entry, gripper in blocks:
        # no valves: every pad of a gripper that is not switchable works, whatever its overlap
        on[row : row + len(entry), : gripper.pad_count] = entry.pads_on | (not gripper.switchable)
        row += len(entry)
    matrices = np.concatenate([e.object_from_tcp for _, e, _ in blocks])
    matrices[:, :3, 3] *= scale
    return GraspsFile(
        where,
        part,
        tuple(loaded),
        np.concatenate([np.full(len(e), i, np.int64) for i, e, _ in blocks]),
        np.concatenate([e.ranks for _, e, _ in blocks]),
        np.concatenate([e.scores for _, e, _ in blocks]),
        matrices,
        on,
        np.concatenate(
            [np.array([-1 if h is None else int(h) for h in e.holds], np.int8) for _, e, _ in blocks]
        ),
    )


def _check_part(part, doc, *, where: str, part_path: Path) -> None:
    """The part file must still be the one the grasps were made for."""
    lo, hi = part.bbox_mm
    have = np.concatenate([lo, hi]) / doc.mm_per_unit
    want = doc.part_bbox
    if want is None:
        return  # an older or hand-made file: nothing to compare with
    extent = max(1.0, float(np.abs(want).max()))
    triangles = doc.part_triangles
    if float(np.abs(have - want).max()) > 1e-6 * extent or (
        triangles is not None and triangles != len(part.triangles)
    ):
        raise InvalidInputError(
            f"{where}: the part file {part_path} no longer matches its grasps (bounding box "
            f"{_fmt(have)} vs {_fmt(want)}, {len(part.triangles)} vs {triangles} triangles); "
            "rerun o3dgrasp grasp"
        )


def _fmt(v: np.ndarray) -> str:
    return "(" + ", ".join(f"{x:.6g}" for x in v) + ")"


def read_scan(path: str | os.PathLike[str], *, units: str = "mm") -> np.ndarray:
    """The scan's points in mm, ``(N, 3)`` float64 (any point-cloud format the source reads)."""
    from ..sources.pointcloud import drop_nan_points, read_points

    points, _ = drop_nan_points(*read_points(path), where=str(path))
    if len(points) < MIN_SCAN_POINTS:
        raise InvalidInputError(
            f"{path}: {len(points)} points are too few for a bin (at least {MIN_SCAN_POINTS})"
        )
    _checks.finite_rows(points, where=str(path), what="points")
    return points * UNITS_TO_MM[check_units(units)]


def box_bin(lo_mm, hi_mm) -> BinGeometry:
    """An open box's inside as triangles: the floor and four walls up to the rim."""
    lo, hi = np.asarray(lo_mm, np.float64), np.asarray(hi_mm, np.float64)
    x0, y0, z0 = lo
    x1, y1, z1 = hi
    corners = np.array(
        [[x0, y0, z0], [x1, y0, z0], [x1, y1, z0], [x0, y1, z0],
         [x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]]
    )  # fmt: skip
    quads = [(0, 1, 2, 3), (0, 4, 5, 1), (1, 5, 6, 2), (2, 6, 7, 3), (3, 7, 4, 0)]
    triangles = np.array([t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))], np.int64)
    return BinGeometry(corners, triangles, (lo, hi))


def parse_bin(spec: str, *, units: str = "mm") -> BinGeometry:
    """``--bin``: ``xmin,ymin,zmin,xmax,ymax,zmax`` (an inner box) or a mesh file, in *units*."""
    from ..sources.mesh import read_mesh

    scale = UNITS_TO_MM[check_units(units)]
    words = [w.strip() for w in str(spec).split(",")]
    if len(words) == 6:
        try:
            values = np.array([float(w) for w in words])
        except ValueError:
            values = None
        if values is not None:
            lo, hi = values[:3], values[3:]
            if not np.isfinite(values).all() or not (hi > lo).all():
                raise InvalidInputError(
                    f"`--bin` {spec}: a box needs finite xmin < xmax, ymin < ymax, zmin < zmax"
                )
            return box_bin(lo * scale, hi * scale)
    if len(words) > 1 and not Path(spec).exists():
        raise InvalidInputError(
            f"`--bin` {spec!r}: expected six numbers xmin,ymin,zmin,xmax,ymax,zmax or a mesh file"
        )
    vertices, triangles = read_mesh(spec)
    _checks.finite_rows(vertices, where=str(spec), what="vertices")
    return BinGeometry(vertices * scale, np.asarray(triangles, np.int64), None, str(spec))


def load_scene(
    scan: str | os.PathLike[str],
    poses: str | os.PathLike[str],
    *,
    bin: str | BinGeometry | None = None,
    scan_units: str | None = None,
    grippers: tuple[str, ...] | None = None,
) -> BinScene:
    """Read everything a pick check needs.

    Parameters
    ----------
    scan : path-like
        The bin's point cloud, world frame, in *scan_units* (default: the poses' units).
    poses : path-like
        ``POSES.json``.
    bin : str or BinGeometry, optional
        ``--bin`` as text (a box in the poses' units, or a mesh file), or geometry in mm.
    grippers : tuple of str, optional
        Only the grasps of grippers of these names.
    """
    from ..document.poses import read_poses

    poses_doc = read_poses(poses)
    units, entries = poses_doc.units, poses_doc.entries
    points = read_scan(scan, units=scan_units or units)
    cache: dict[str, GraspsFile] = {}
    instances = []
    for e in entries:
        if e.grasps_path is None:
            raise InvalidInputError(
                f"{poses}: instance {e.id!r} names only its part file, no grasps JSON: give "
                "`o3dgrasp locate` the grasps JSON of each part (--part PART.json)"
            )
        key = os.path.realpath(e.grasps_path)
        if key not in cache:
            cache[key] = read_grasps(e.grasps_path, grippers=grippers)
        instances.append(_instance(e.id, e.world_from_object, cache[key]))
    if isinstance(bin, str):
        bin = parse_bin(bin, units=units)
    return BinScene(points, tuple(instances), units, bin, str(scan), str(poses))


def located_scene(
    scan_mm: np.ndarray,
    located,
    grasps: dict[str, GraspsFile],
    *,
    scan_path: str,
    bin: BinGeometry | None,
    poses_path: str,
) -> BinScene:
    """The scene of the instances ``locate`` found (``pick --grasps``): *grasps* holds each
    part's grasps JSON read back, by its path."""
    instances = tuple(
        _instance(i.id, i.world_from_object, grasps[located.parts[i.part_index].grasps_path])
        for i in located.instances
    )
    return BinScene(scan_mm, instances, located.units, bin, scan_path, poses_path)


def _instance(ident: str, world_from_object: np.ndarray, g: GraspsFile) -> InstanceGrasps:
    return InstanceGrasps(
        ident,
        g.part,
        world_from_object,
        g.path,
        g.grippers,
        g.gripper_index,
        g.rank,
        g.score,
        g.object_from_tcp,
        g.pads_on,
        g.holds,
    )
