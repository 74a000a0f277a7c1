"""Reading a bin-picking scene: the scan, ``POSES.json``, the grasps JSONs, the bin.

``POSES.json`` (docs/formats.md)::

    {"units": "mm",
     "instances": [{"id": "a1", "grasps": "hex_plate.json",
                    "world_from_object": [[1, 0, 0, 120], [0, 1, 0, 80], [0, 0, 1, 2], [0, 0, 0, 1]]}]}

Each instance names the grasps JSON that ``o3dgrasp grasp`` wrote for its part (a path
relative to ``POSES.json``); that file names the part file and the gripper files, whose
relative paths are tried beside the grasps JSON first, then from the current folder.
Everything is converted to mm: ``POSES.json``'s translations (and the scan and a box bin,
which are in its units unless told otherwise) by its ``units``, each grasps JSON's by its
own (the part file's).  A bad or inconsistent entry is a one-line error naming the file
and the entry.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import _checks
from ..errors import InvalidInputError, SourceError
from ..settings import UNITS_TO_MM, check_units
from ..results.picking import BinGeometry, BinScene, InstanceGrasps

__all__ = ["box_bin", "load_scene", "parse_bin", "read_grasps", "read_poses", "read_scan"]

#: A pose's rotation may be this far from orthonormal (float32 estimators).
_RIGID_TOLERANCE = 1e-4
#: Fewer scan points than this describe no bin.
MIN_SCAN_POINTS = 100
_POSES_KEYS = {"units", "instances"}
_INSTANCE_KEYS = {"id", "grasps", "world_from_object"}


@dataclass(frozen=True, slots=True)
class PoseEntry:
    """One detection of ``POSES.json``: its id, grasps JSON and pose (translation in mm)."""

    id: str
    grasps_path: Path
    world_from_object: np.ndarray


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


def _read_json(path: Path, what: str):
    from ..sources.mesh import check_readable

    p = check_readable(path)
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise SourceError(f"{p}: not a {what} (not UTF-8 text)") from None
    except json.JSONDecodeError as exc:
        raise SourceError(
            f"{p}: not a {what} (invalid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg})"
        ) from None


def _rigid(value, *, where: str, name: str) -> np.ndarray:
    """A 4 x 4 rigid transform (rotation and translation, last row 0 0 0 1)."""
    try:
        m = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{where}: `{name}` must be a 4 x 4 matrix of numbers") from None
    if m.shape != (4, 4):
        raise InvalidInputError(f"{where}: `{name}` must be a 4 x 4 matrix, got shape {m.shape}")
    if not np.isfinite(m).all():
        raise InvalidInputError(f"{where}: `{name}` has NaN or infinite entries")
    if np.abs(m[3] - (0, 0, 0, 1)).max() > 1e-9:
        raise InvalidInputError(
            f"{where}: `{name}`'s last row must be 0 0 0 1, got {m[3].tolist()}"
        )
    r = m[:3, :3]
    error = float(np.abs(r.T @ r - np.eye(3)).max())
    if error > _RIGID_TOLERANCE:
        raise InvalidInputError(
            f"{where}: `{name}` is not a rigid transform: its rotation is not orthonormal "
            f"(|R^T R - I| = {error:.2g})"
        )
    if np.linalg.det(r) < 0:
        raise InvalidInputError(f"{where}: `{name}` is a mirror (its rotation has determinant -1)")
    return m


def read_poses(path: str | os.PathLike[str]) -> tuple[str, list[PoseEntry]]:
    """Read ``POSES.json``: its units and entries (translations converted to mm)."""
    p = Path(path)
    doc = _read_json(p, "poses file")
    if not isinstance(doc, dict):
        raise InvalidInputError(f"{p}: expected a JSON object with `units` and `instances`")
    _checks.known_keys(doc, _POSES_KEYS, where=str(p), what="the poses file")
    if "units" not in doc:
        raise InvalidInputError(f"{p}: `units` is missing (the unit of the poses: mm, m or in)")
    try:
        units = check_units(doc["units"])
    except InvalidInputError as exc:
        raise InvalidInputError(f"{p}: `units`: {exc}") from None
    instances = doc.get("instances")
    if not isinstance(instances, list):
        raise InvalidInputError(f"{p}: `instances` must be a list of detections")
    scale = UNITS_TO_MM[units]
    entries, seen = [], {}
    for i, item in enumerate(instances):
        where = f"{p}: instances[{i}]"
        if not isinstance(item, dict):
            raise InvalidInputError(
                f"{where}: expected an object with {', '.join(sorted(_INSTANCE_KEYS))}"
            )
        ident = item.get("id")
        if isinstance(ident, str) and ident:
            where += f" (id {ident!r})"
        _checks.known_keys(item, _INSTANCE_KEYS, where=where, what="a detection")
        missing = sorted(_INSTANCE_KEYS - set(item))
        if missing:
            raise InvalidInputError(f"{where}: `{missing[0]}` is missing")
        if not isinstance(ident, str) or not ident.strip():
            raise InvalidInputError(f"{where}: `id` must be a non-empty string, got {ident!r}")
        if ident in seen:
            raise InvalidInputError(
                f"{where}: the id is used twice (also instances[{seen[ident]}])"
            )
        seen[ident] = i
        grasps = item["grasps"]
        if not isinstance(grasps, str) or not grasps:
            raise InvalidInputError(f"{where}: `grasps` must be the path of a grasps JSON")
        matrix = _rigid(item["world_from_object"], where=where, name="world_from_object")
        matrix[:3, 3] *= scale
        grasps_path = Path(grasps) if os.path.isabs(grasps) else p.parent / grasps
        if not grasps_path.is_file():
            raise SourceError(f"{where}: the grasps file {grasps_path} does not exist")
        entries.append(PoseEntry(ident, grasps_path, matrix))
    return units, entries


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


def _grasp_field(grasps: list, key: str, *, where: str):
    try:
        return [g[key] for g in grasps]
    except (KeyError, TypeError):
        bad = next(i for i, g in enumerate(grasps) if not isinstance(g, dict) or key not in g)
        raise InvalidInputError(f"{where}, grasp {bad}: `{key}` is missing") from None


def read_grasps(
    path: str | os.PathLike[str], *, grippers: tuple[str, ...] | None = None
) -> GraspsFile:
    """Read a grasps JSON, its part file and its gripper files; check they still agree.

    *grippers* keeps only the grasps of the grippers of those names (each must be there).
    """
    from ..gripper import load_gripper
    from ..part import load_part

    p = Path(path)
    where = str(p)
    doc = _read_json(p, "grasps JSON")
    if not isinstance(doc, dict) or not isinstance(doc.get("grippers"), list):
        raise InvalidInputError(
            f"{where}: not a grasps JSON of `o3dgrasp grasp` (no `grippers` list)"
        )
    part_doc = doc.get("part")
    if not isinstance(part_doc, dict) or not isinstance(part_doc.get("path"), str):
        raise InvalidInputError(f"{where}: `part.path` is missing")
    try:
        units = check_units(doc.get("units"))
    except InvalidInputError as exc:
        raise InvalidInputError(f"{where}: `units`: {exc}") from None
    scale = UNITS_TO_MM[units]
    part_path = _resolve(part_doc["path"], p.parent, where=where, what="part file")
    pixel = (doc.get("settings") or {}).get("pixel_size", 1.0)
    part = load_part(
        part_path,
        units=units,
        body=part_doc.get("body"),
        pixel_size_mm=pixel if isinstance(pixel, int | float) and pixel > 0 else 1.0,
    )
    _check_part(part, part_doc, scale=scale, where=where, part_path=part_path)
    names = [g.get("name") for g in doc["grippers"] if isinstance(g, dict)]
    wanted = [g for g in doc["grippers"] if isinstance(g, dict)]
    if grippers is not None:
        absent = [n for n in grippers if n not in names]
        if absent:
            raise InvalidInputError(
                f"{where}: no gripper named {absent[0]!r} (it has {', '.join(map(str, names))})"
            )
        wanted = [g for g in wanted if g.get("name") in grippers]
    loaded, columns = [], {k: [] for k in ("index", "rank", "score", "matrix", "on", "holds")}
    for entry in wanted:
        name = entry.get("name")
        at = f"{where}: gripper {name!r}"
        if not isinstance(entry.get("path"), str) or not isinstance(entry.get("grasps"), list):
            raise InvalidInputError(f"{at}: `path` or `grasps` is missing")
        gripper = load_gripper(_resolve(entry["path"], p.parent, where=at, what="gripper file"))
        if gripper.name != name:
            raise InvalidInputError(
                f"{at}: its file {entry['path']} now names the gripper {gripper.name!r}; "
                "rerun o3dgrasp grasp"
            )
        grasps = entry["grasps"]
        if not grasps:
            continue
        matrices = _array(_grasp_field(grasps, "matrix", where=at), (4, 4), where=at, key="matrix")
        matrices[:, :3, 3] *= scale
        pads = _grasp_field(grasps, "pads", where=at)
        counts = {len(x) if isinstance(x, list) else -1 for x in pads}
        if counts != {gripper.pad_count}:
            raise InvalidInputError(
                f"{at}: its grasps have {sorted(counts)} pads, the gripper file "
                f"{gripper.pad_count}: the file changed since; rerun o3dgrasp grasp"
            )
        try:
            on = np.array([[bool(d["on"]) for d in x] for x in pads], dtype=bool)
        except (KeyError, TypeError):
            raise InvalidInputError(f"{at}: a grasp's pad has no `on`") from None
        if not gripper.switchable:
            on[:] = True  # no valves: every pad works, whatever its overlap
        holds = _grasp_field(grasps, "holds", where=at)
        if any(h not in (True, False, None) for h in holds):
            raise InvalidInputError(f"{at}: `holds` must be true, false or null")
        columns["index"].append(np.full(len(grasps), len(loaded)))
        columns["rank"].append(
            _array(_grasp_field(grasps, "rank", where=at), (), where=at, key="rank")
        )
        columns["score"].append(
            _array(_grasp_field(grasps, "score", where=at), (), where=at, key="score")
        )
        columns["matrix"].append(matrices)
        columns["on"].append(on)
        columns["holds"].append(np.array([-1 if h is None else int(h) for h in holds], np.int8))
        loaded.append(gripper)
    if not loaded:
        raise InvalidInputError(f"{where}: holds no grasps")
    width = max(g.pad_count for g in loaded)
    on = np.zeros((sum(len(x) for x in columns["on"]), width), bool)
    row = 0
    for block in columns["on"]:
        on[row : row + len(block), : block.shape[1]] = block
        row += len(block)
    return GraspsFile(
        where,
        part,
        tuple(loaded),
        np.concatenate(columns["index"]).astype(np.int64),
        np.concatenate(columns["rank"]).astype(np.int64),
        np.concatenate(columns["score"]).astype(np.float64),
        np.concatenate(columns["matrix"]),
        on,
        np.concatenate(columns["holds"]),
    )


def _array(values: list, shape: tuple, *, where: str, key: str) -> np.ndarray:
    try:
        a = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        a = None
    if a is None or a.shape[1:] != shape or not np.isfinite(a).all():
        bad = 0
        for i, v in enumerate(values):
            try:
                if np.asarray(v, dtype=np.float64).shape != shape or not np.isfinite(v).all():
                    bad = i
                    break
            except (TypeError, ValueError):
                bad = i
                break
        what = "a number" if shape == () else " x ".join(map(str, shape)) + " finite numbers"
        raise InvalidInputError(f"{where}, grasp {bad}: `{key}` must be {what}")
    return a


def _check_part(part, part_doc: dict, *, scale: float, where: str, part_path: Path) -> None:
    """The part file must still be the one the grasps were made for."""
    lo, hi = part.bbox_mm
    have = np.concatenate([lo, hi]) / scale
    try:
        want = np.array(list(part_doc["bbox_min"]) + list(part_doc["bbox_max"]), np.float64)
    except (KeyError, TypeError, ValueError):
        return  # an older or hand-made file: nothing to compare with
    extent = max(1.0, float(np.abs(want).max()) if want.size else 1.0)
    triangles = part_doc.get("triangles")
    if (
        want.shape != (6,)
        or float(np.abs(have - want).max()) > 1e-6 * extent
        or (isinstance(triangles, int) and triangles != len(part.triangles))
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
    from ..sources.pointcloud import read_points

    points, _ = read_points(path)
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
    units, entries = read_poses(poses)
    points = read_scan(scan, units=scan_units or units)
    cache: dict[str, GraspsFile] = {}
    instances = []
    for e in entries:
        key = os.path.realpath(e.grasps_path)
        if key not in cache:
            cache[key] = read_grasps(e.grasps_path, grippers=grippers)
        g = cache[key]
        instances.append(
            InstanceGrasps(
                e.id,
                g.part,
                e.world_from_object,
                g.path,
                g.grippers,
                g.gripper_index,
                g.rank,
                g.score,
                g.object_from_tcp,
                g.pads_on,
                g.holds,
            )
        )
    if isinstance(bin, str):
        bin = parse_bin(bin, units=units)
    return BinScene(points, tuple(instances), units, bin, str(scan), str(poses))
