"""Logging a bin check: the scan, the posed parts, their grasps by verdict, the pick order.

:func:`log_picks` logs a finished :class:`~o3dgrasp.picking.PickResult` (``o3dgrasp pick
--rrd``) as static data: nothing moves, so there is no timeline to scrub.  3-D entities
are in the world frame, in the units of ``POSES.json``; the entity tree is in
docs/recording.md.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ._names import COLOURS, entity_path

if TYPE_CHECKING:
    import rerun as rr

    from ..results import PickResult

__all__ = ["VERDICT_COLOURS", "log_picks", "picks_document"]

#: Grasp colours by verdict (RGB): free, then each reason of ``o3dgrasp.picking.REASONS``.
VERDICT_COLOURS = {
    "free": (40, 220, 60),
    "tilt": (255, 160, 0),
    "covered": (120, 120, 140),
    "collision": (230, 30, 40),
    "holds": (170, 60, 220),
    "outside_bin": (90, 90, 90),
}
_VERDICTS = tuple(VERDICT_COLOURS)  # index = verdict code
#: Parts by pick order: the first pick, the others with a free grasp, those with none.
_PART_FIRST = (255, 200, 40)
_PART_PICKABLE = (140, 185, 235)
_PART_NONE = (110, 110, 110)
#: At most this many scan points are logged (a deterministic subset beyond).
MAX_SCAN_POINTS = 300_000
#: Free grasps per instance drawn with their approach (pre-grasp to grasp).
DETAILED_FREE = 10


def _height_colours(z: np.ndarray) -> np.ndarray:
    """Dark blue (low) to light grey (high): the scan stays behind the coloured grasps."""
    span = float(np.ptp(z)) if z.size else 0.0
    t = (z - z.min()) / span if span > 0 else np.ones_like(z)
    lo, hi = np.array([40, 60, 110], float), np.array([215, 220, 225], float)
    return (lo + t[:, None] * (hi - lo)).round().astype(np.uint8)


def _why(rejected: dict[str, int]) -> str:
    """The reasons of an instance without a free grasp, most frequent first."""
    reasons = sorted(((n, r) for r, n in rejected.items() if n), reverse=True)
    return ", ".join(f"{r} {n}" for n, r in reasons) or "no grasps"


def picks_document(result: PickResult) -> str:
    """The pick order and every instance's verdict counts, as Markdown."""
    scene = result.scene
    rank = {i: n + 1 for n, i in enumerate(result.order)}
    lines = [
        "# Picks",
        "",
        (
            f"Scan `{scene.scan_path}`, poses `{scene.poses_path}` ({scene.units}); range "
            f"image {result.pixel_mm:.2g} mm pixels; max tilt {result.settings.max_tilt_deg:g} deg."
        ),
        "",
        (
            "| pick | instance | grasps | free | tilt | covered | collision | holds "
            "| outside bin | exposed |"
        ),
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    rows = [*result.order, *(i for i in range(len(scene.instances)) if i not in rank)]
    for i in rows:
        inst, p = scene.instances[i], result.instances[i]
        r = p.rejected()
        lines.append(
            f"| {rank.get(i, '–')} | {inst.id} | {inst.count} | {len(p.free)} | {r['tilt']} "
            f"| {r['covered']} | {r['collision']} | {r['holds']} | {r['outside_bin']} "
            f"| {p.exposure:.2f} |"
        )
    lines += ["", "Grasp colours: " + ", ".join(f"{k} {v}" for k, v in VERDICT_COLOURS.items())]
    return "\n".join(lines) + "\n"


def log_picks(
    result: PickResult,
    recording: rr.RecordingStream,
    *,
    root: str = "/",
    blueprint: bool = True,
    detailed: int = DETAILED_FREE,
) -> None:
    """Log a bin check into a Rerun recording stream (static data).

    Parameters
    ----------
    result : PickResult
        From :func:`o3dgrasp.picking.check_picks`.
    recording : rerun.RecordingStream
        Left open.
    root : str
        Entity path the tree is placed under.
    blueprint : bool
        Also send the layout: the 3-D scene beside the picks table.
    detailed : int
        Free grasps per instance drawn as arrows from the pre-grasp to the grasp.
    """
    import rerun as rr

    from ..settings import UNITS_TO_MM

    scene = result.scene
    scale = 1.0 / UNITS_TO_MM[scene.units]

    def p(*parts: str) -> str:
        return entity_path(root, *parts)

    def log(path: str, *archetypes) -> None:
        recording.log(path, *archetypes, static=True)

    log(p("world"), rr.ViewCoordinates.RIGHT_HAND_Z_UP)
    up = np.asarray(result.settings.up)
    scan = scene.scan_mm[:: max(1, -(-len(scene.scan_mm) // MAX_SCAN_POINTS))]
    log(
        p("world", "scan"),
        rr.Points3D(
            scan * scale, colors=_height_colours(scan @ up), radii=rr.Radius.ui_points(1.5)
        ),
    )
    if scene.bin is not None:
        if scene.bin.box_mm is not None:
            lo, hi = (np.asarray(b) * scale for b in scene.bin.box_mm)
            log(
                p("world", "bin"),
                rr.Boxes3D(
                    centers=[(lo + hi) / 2], half_sizes=[(hi - lo) / 2], colors=[(200, 200, 200)]
                ),
            )
        else:
            log(
                p("world", "bin"),
                _mesh(rr, scene.bin.vertices_mm * scale, scene.bin.triangles, colour=(90, 90, 90)),
            )
    rank = {i: n for n, i in enumerate(result.order)}
    keys: list[str] = []
    marks = []
    for i, (inst, picks) in enumerate(zip(scene.instances, result.instances, strict=True)):
        key = rr.escape_entity_path_part(inst.id)
        base, n = key, 2
        while key in keys:
            key, n = f"{base}_{n}", n + 1
        keys.append(key)
        m = inst.world_from_object
        vertices = (inst.part.vertices_mm @ m[:3, :3].T + m[:3, 3]) * scale
        colour = _PART_NONE if i not in rank else _PART_FIRST if rank[i] == 0 else _PART_PICKABLE
        log(
            p("world", "instances", key, "part"),
            _mesh(rr, vertices, inst.part.triangles, colour=colour),
        )
        positions = picks.world_from_tcp[:, :3, 3] * scale
        codes = picks.verdict.astype(np.int64)
        colours = np.array([VERDICT_COLOURS[v] for v in _VERDICTS], np.uint8)[codes]
        names = [g.name for g in inst.grippers]
        labels = [
            f"#{r} {names[j]}: {_VERDICTS[c]}"
            for r, j, c in zip(inst.rank.tolist(), inst.gripper_index.tolist(), codes.tolist())
        ]
        free = codes == 0
        log(
            p("world", "instances", key, "grasps"),
            rr.Points3D(
                positions,
                colors=colours,
                radii=np.where(free, 2.5, 1.2) * scale,  # mm in the world's units
                labels=labels,
                show_labels=False,
            ),
        )
        best = picks.free[: max(0, int(detailed))]
        if len(best):
            start = picks.pre_grasp[best, :3, 3] * scale
            log(
                p("world", "instances", key, "free"),
                rr.Arrows3D(
                    origins=start,
                    vectors=positions[best] - start,
                    colors=[VERDICT_COLOURS["free"]],
                    radii=rr.Radius.ui_points(1.5),
                ),
            )
        cog = (m[:3, :3] @ inst.part.center_of_gravity_mm + m[:3, 3]) * scale
        top = float((vertices @ up).max())
        mark = cog + (top - float(cog @ up) + 15.0 * scale) * up
        text = (
            f"{rank[i] + 1}. {inst.id} ({len(picks.free)} free)"
            if i in rank
            else f"– {inst.id}: {_why(picks.rejected())}"
        )
        log(
            p("world", "instances", key, "label"),
            rr.Points3D([mark], labels=[text], colors=[colour], radii=rr.Radius.ui_points(5.0)),
        )
        if i in rank:
            marks.append((rank[i], mark))
    if len(marks) > 1:
        path = np.array([m for _, m in sorted(marks, key=lambda x: x[0])])
        log(
            p("world", "order"),
            rr.LineStrips3D([path], colors=[COLOURS["grasp_high"]], radii=rr.Radius.ui_points(1.5)),
        )
    log(p("picks"), rr.TextDocument(picks_document(result), media_type=rr.MediaType.MARKDOWN))
    if blueprint:
        import rerun.blueprint as rrb

        # Looking down at the bin from its front (-y) side, 40 degrees below the up axis.
        lo, hi = scan.min(axis=0) * scale, scan.max(axis=0) * scale
        centre, extent = (lo + hi) / 2, float(np.max(hi - lo))
        front = np.array([0.0, -1.0, 0.0]) - up[1] * up
        front = front / (np.linalg.norm(front) or 1.0)
        eye = rrb.EyeControls3D(
            position=centre + extent * (0.6 * front + 0.75 * up),
            look_target=centre,
            eye_up=up,
        )
        layout = rrb.Horizontal(
            rrb.Spatial3DView(origin=p("world"), name=f"bin ({scene.units})", eye_controls=eye),
            rrb.TextDocumentView(origin=p("picks"), name="Picks"),
            column_shares=[5, 3],
        )
        recording.send_blueprint(
            rrb.Blueprint(
                layout, rrb.SelectionPanel(state="collapsed"), rrb.TimePanel(state="collapsed")
            ),
            make_active=True,
            make_default=True,
        )


def _mesh(rr, vertices: np.ndarray, triangles: np.ndarray, *, colour):
    """A flat-shaded Mesh3D (unshared vertices with face normals: crisp sheet edges)."""
    tri = np.asarray(vertices, np.float64)[np.asarray(triangles)]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(normal, axis=1, keepdims=True)
    normal = np.divide(normal, length, out=np.zeros_like(normal), where=length > 0)
    return rr.Mesh3D(
        vertex_positions=tri.reshape(-1, 3).astype(np.float32),
        triangle_indices=np.arange(len(tri) * 3, dtype=np.uint32).reshape(-1, 3),
        vertex_normals=np.repeat(normal, 3, axis=0).astype(np.float32),
        albedo_factor=colour,
    )
