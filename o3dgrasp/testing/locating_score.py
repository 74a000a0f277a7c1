"""Score located part instances against a scene's known poses (``TRUTH.json``).

For ``o3dgrasp locate``'s tests and benchmark.  Poses are 4 x 4 ``world_from_object``
matrices (mm); meshes are object-frame ``(vertices_mm (N, 3), triangles (M, 3))``.

The error of a located pose is geometric, not a difference of matrices:
:func:`pose_error_mm` is the largest distance from the located part's surface to the
true part's surface.  A pose that a symmetry of the part maps onto the true one (half a
turn of a rectangle, any turn of a washer) therefore has an error of about 0 without
the part's symmetries being listed anywhere.  :func:`match_instances` pairs reports
with true instances one to one and counts recall and precision.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._open3d import import_open3d
from ..errors import InvalidInputError
from . import meshes

__all__ = [
    "InstanceScore",
    "Score",
    "load_truth",
    "match_instances",
    "pose_error_mm",
    "pose_errors_mm",
]

#: Random surface points per mesh that :func:`pose_error_mm` adds to the vertices.
SAMPLES = 2000


def _surface_samples(vertices: np.ndarray, triangles: np.ndarray, samples: int) -> np.ndarray:
    """The vertices and *samples* area-weighted random points on the mesh (seed 0)."""
    rng = np.random.default_rng(0)
    tri = vertices[triangles]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    which = rng.choice(len(tri), size=int(samples), p=area / area.sum())
    points = meshes.random_triangle_points(tri, which, rng)
    return np.concatenate([vertices, points])


def _poses(value, name: str) -> np.ndarray:
    poses = np.asarray(value, np.float64)
    if poses.shape[-2:] != (4, 4):
        raise InvalidInputError(f"`{name}` must be 4 x 4 poses, got shape {poses.shape}")
    return poses.reshape(-1, 4, 4)


def pose_errors_mm(vertices_mm, triangles, located, truth, *, samples: int = SAMPLES) -> np.ndarray:
    """:func:`pose_error_mm` of many pose pairs of one part at once.

    *located* and *truth* are (K, 4, 4) (or one 4 x 4, broadcast); returns (K,) mm.  The
    surface points are moved into each true pose's object frame
    (``inv(truth) @ located``), so one distance query on the unposed mesh serves every
    pair.
    """
    o3d = import_open3d()
    v = np.asarray(vertices_mm, np.float64)
    t = np.asarray(triangles, np.int64)
    located, truth = _poses(located, "located"), _poses(truth, "truth")
    located, truth = np.broadcast_arrays(located, truth)
    points = _surface_samples(v, t, samples)
    motion = np.linalg.solve(truth, located)  # truth_object_from_located_object
    moved = points @ motion[:, :3, :3].transpose(0, 2, 1) + motion[:, None, :3, 3]
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(v.astype(np.float32), t.astype(np.uint32))
    query = o3d.core.Tensor(moved.reshape(-1, 3).astype(np.float32))
    distance = scene.compute_distance(query).numpy().reshape(len(motion), len(points))
    return distance.max(axis=1).astype(np.float64)


def pose_error_mm(vertices_mm, triangles, located, truth, *, samples: int = SAMPLES) -> float:
    """The largest distance (mm) from the located part's surface to the true part's.

    The surface is sampled at its vertices and *samples* random points spread over its
    triangles by area (deterministic), posed by *located* (4 x 4 ``world_from_object``),
    and each point's distance to the mesh posed by *truth* is taken (Open3D
    ``RaycastingScene.compute_distance``, to the surface, not into the solid).  A pose
    equivalent under a symmetry of the part scores about 0; a pure shift by d scores
    about d on any part that has a face across the shift.

    Limits: one-sided (located to true) and sampled, so a located surface that covers
    only part of the true one (it cannot, for the same rigid mesh) would go unnoticed,
    and the maximum over samples is slightly below the true maximum between them.
    Coordinates go through float32 (about 1e-5 mm at bin scale).
    """
    return float(pose_errors_mm(vertices_mm, triangles, located, truth, samples=samples)[0])


@dataclass(frozen=True, slots=True)
class InstanceScore:
    """How one true instance was found.

    Attributes
    ----------
    truth : int
        Its index in the true instances.
    part : str
    visible_fraction : float
    report : int
        Index of the report matched to it, -1 if none.
    error_mm : float
        :func:`pose_error_mm` of that report (inf if none).
    found : bool
        Matched with ``error_mm <= found_mm``.
    counted : bool
        ``visible_fraction >= min_visible``: the instance counts for recall.
    """

    truth: int
    part: str
    visible_fraction: float
    report: int
    error_mm: float
    found: bool
    counted: bool


@dataclass(frozen=True, slots=True)
class Score:
    """The result of :func:`match_instances`.

    Attributes
    ----------
    recall : float
        Found counted instances over counted instances (NaN when none is counted).
    precision : float
        Reports matched within ``found_mm`` over all reports (NaN when there is none).
    median_error_mm : float
        Median error over found instances (any visibility; NaN when none).
    found, counted, correct_reports, reports : int
        The counts behind recall (``found`` of ``counted``; found instances below
        ``min_visible`` are not in ``found``) and precision (``correct_reports`` of
        ``reports``).
    instances : tuple of InstanceScore
        One per true instance, in their order.
    report_errors_mm : tuple of float
        Per report, the error of its match (inf when it has none).
    """

    recall: float
    precision: float
    median_error_mm: float
    found: int
    counted: int
    correct_reports: int
    reports: int
    instances: tuple[InstanceScore, ...]
    report_errors_mm: tuple[float, ...]

    def table(self) -> str:
        """The per-instance table as text, one line per true instance."""
        lines = [f"{'#':>3} {'part':<24} {'visible':>7} {'report':>6} {'error_mm':>9}  found"]
        for i in self.instances:
            mark = ("yes" if i.found else "no") + ("" if i.counted else " (not counted)")
            report = str(i.report) if i.report >= 0 else "-"
            lines.append(
                f"{i.truth:>3} {i.part:<24} {i.visible_fraction:>7.3f} {report:>6} "
                f"{i.error_mm:>9.3f}  {mark}"
            )
        return "\n".join(lines)


def match_instances(
    reported,
    truth,
    meshes,
    *,
    found_mm: float = 2.0,
    min_visible: float = 0.6,
    samples: int = SAMPLES,
) -> Score:
    """Match reported part poses to the true instances one to one, and count.

    Parameters
    ----------
    reported : sequence of (part_name, (4, 4) world_from_object)
        The locator's answer.
    truth : sequence of (part_name, (4, 4) world_from_object, visible_fraction)
        The true instances (``TRUTH.json``, see :func:`load_truth`).
    meshes : mapping part_name -> (vertices_mm, triangles)
        Object-frame mesh of every part named in *reported* and *truth*.
    found_mm : float, optional
        A true instance is found when matched with :func:`pose_error_mm` at most this.
    min_visible : float, optional
        Only true instances at least this visible count for recall.
    samples : int, optional
        Surface samples of :func:`pose_error_mm`.

    Returns
    -------
    Score

    Notes
    -----
    Every report is compared with every true instance of the same part name (one
    batched distance query per part).  The pairs are then taken smallest error first,
    each report and each true instance at most once (greedy on the sorted errors), so
    a duplicate report, a report of the wrong part or one more than *found_mm* off its
    instance is not a correct report; pairs of another part are never matched.
    """
    reported = list(reported)
    truth = list(truth)
    for name, *_ in (*reported, *truth):
        if name not in meshes:
            raise InvalidInputError(f"`meshes` has no mesh for part {name!r}")
    errors = np.full((len(reported), len(truth)), np.inf)
    for name in dict.fromkeys(n for n, _ in reported):
        r = [i for i, (n, _) in enumerate(reported) if n == name]
        k = [j for j, (n, *_) in enumerate(truth) if n == name]
        if not k:
            continue
        located = np.stack([np.asarray(reported[i][1], np.float64) for i in r])
        true = np.stack([np.asarray(truth[j][1], np.float64) for j in k])
        pair_r, pair_k = np.repeat(np.arange(len(r)), len(k)), np.tile(np.arange(len(k)), len(r))
        v, t = meshes[name]
        e = pose_errors_mm(v, t, located[pair_r], true[pair_k], samples=samples)
        errors[np.ix_(r, k)] = e.reshape(len(r), len(k))
    report_of = np.full(len(truth), -1)
    truth_of = np.full(len(reported), -1)
    flat = np.argsort(errors, axis=None, kind="stable")
    for i, j in zip(*np.unravel_index(flat[np.isfinite(errors.ravel()[flat])], errors.shape)):
        if truth_of[i] < 0 and report_of[j] < 0:
            truth_of[i], report_of[j] = j, i
    padded = np.pad(errors, ((0, 1), (0, 1)), constant_values=np.inf)  # index -1: none
    matched_error = padded[report_of, np.arange(len(truth))]
    visible = np.array([float(v) for *_, v in truth], np.float64)
    found = matched_error <= found_mm
    counted = visible >= min_visible
    report_error = padded[np.arange(len(reported)), truth_of]
    correct = int(np.count_nonzero(report_error <= found_mm))
    instances = tuple(
        InstanceScore(
            truth=j,
            part=truth[j][0],
            visible_fraction=float(visible[j]),
            report=int(report_of[j]),
            error_mm=float(matched_error[j]),
            found=bool(found[j]),
            counted=bool(counted[j]),
        )
        for j in range(len(truth))
    )
    n_counted = int(counted.sum())
    n_found = int((found & counted).sum())
    return Score(
        recall=n_found / n_counted if n_counted else float("nan"),
        precision=correct / len(reported) if reported else float("nan"),
        median_error_mm=float(np.median(matched_error[found])) if found.any() else float("nan"),
        found=n_found,
        counted=n_counted,
        correct_reports=correct,
        reports=len(reported),
        instances=instances,
        report_errors_mm=tuple(float(e) for e in report_error),
    )


def load_truth(path: str | os.PathLike[str]):
    """Read a scene's ``TRUTH.json`` (from :func:`~o3dgrasp.testing.sheet_bins.write_locate_scene`).

    Returns
    -------
    truth : list of (part, (4, 4) float64, visible_fraction)
        Ready for :func:`match_instances`; ``part`` is the part file's path relative to
        the scene folder, as written.
    meshes : dict part -> (vertices_mm, triangles)
        Each part file read with :func:`o3dgrasp.part.load_part`.
    header : dict
        ``units``, ``sensor_mm`` and ``bin`` as written.
    """
    from ..part import load_part

    path = Path(path)
    data = json.loads(path.read_text(encoding="utf-8"))
    truth = [
        (i["part"], np.asarray(i["world_from_object"], np.float64), float(i["visible_fraction"]))
        for i in data["instances"]
    ]
    meshes = {}
    for name in dict.fromkeys(p for p, *_ in truth):
        part = load_part(path.parent / name)
        meshes[name] = (part.vertices_mm, part.triangles)
    header = {k: data[k] for k in ("units", "sensor_mm", "bin")}
    return truth, meshes, header
