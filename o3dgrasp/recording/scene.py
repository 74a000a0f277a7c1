"""Logging a result: every stage's arrays of a run onto the ``step`` timeline of a recording.

:func:`log_result` replays a finished :class:`~o3dgrasp.results.GraspResult` onto the
``step`` timeline of a Rerun recording stream, one step per pipeline stage
(:data:`~o3dgrasp.recording.STEPS`), so that scrubbing the timeline replays the pipeline.
The entity tree is documented in docs/recording.md and is part of the interface.

Frames and units: 3-D entities under ``world/`` are in the object frame of the part file,
in the file's units.  2-D entities are images on one view's pixel grid, indexed
(row, col) exactly like the pipeline's arrays, so the pixel under the viewer's cursor is
the ``pixel`` of the JSON output.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np

from ..projection import view_slug
from ._arrays import (
    cell_edges,
    max_finite,
    pixel_xy,
    placed_outlines,
    raw_ranges,
    score_colours,
)
from ._documents import gripper_summary, run_document, selection_document, view_status
from ._names import COLOURS, NORMALISED_HEATMAPS, RAW_HEATMAPS, STEP, entity_path, gripper_keys
from .layout import default_blueprint

if TYPE_CHECKING:
    import rerun as rr

    from ..results import GraspResult

__all__ = ["log_result"]

_TOP_LABELLED = 10  # the best grasps are drawn larger, in 2-D and 3-D
#: Grasps per gripper drawn in full in 3-D (TCP axes, approach arrow, footprint); the
#: others are points coloured by score, so the part stays visible.
DETAILED_GRASPS = 20


def log_result(
    result: GraspResult,
    recording: rr.RecordingStream,
    *,
    root: str = "/",
    blueprint: bool = True,
    detailed_grasps: int = DETAILED_GRASPS,
) -> None:
    """Log everything a run produced into a Rerun recording stream.

    Parameters
    ----------
    result : GraspResult
        From :func:`o3dgrasp.generate_grasps`.
    recording : rerun.RecordingStream
        The stream to log into (its sinks decide where the data goes); it is left open.
        Pass ``rerun.get_global_data_recording()`` to log into the stream of ``rr.init``.
    root : str
        Entity path the tree is placed under (default ``/``), so that one recording can
        hold several runs, e.g. ``root=f"parts/{name}"``.
    blueprint : bool
        Also send the default layout (:func:`default_blueprint`) as the recording's
        active and default blueprint.
    detailed_grasps : int
        The best grasps of each gripper drawn with TCP axes, approach arrow and
        footprint in 3-D; every other grasp is a point coloured by score (hover it for
        its rank, score and whether it holds).

    Notes
    -----
    Sets the ``step`` timeline while logging and disables it afterwards, so that later
    data the caller logs is not placed on it.

    Examples
    --------
    >>> import rerun as rr  # doctest: +SKIP
    >>> rec = rr.RecordingStream("my_tool")  # doctest: +SKIP
    >>> rec.save("run.rrd")  # doctest: +SKIP
    >>> log_result(generate_grasps(part, grippers), rec)  # doctest: +SKIP
    >>> rec.disconnect()  # doctest: +SKIP
    """
    import rerun as rr

    t0 = time.perf_counter()
    scene = _Scene(rr, recording, result, root=root, detailed_grasps=detailed_grasps)
    scene.inputs()
    scene.projection()
    scene.heatmaps()
    scene.fusion()
    scene.cells()
    scene.spacing()
    scene.grasps()
    scene.selection()
    scene.run(recording_s=time.perf_counter() - t0)
    if blueprint:
        recording.send_blueprint(
            default_blueprint(result, root=root), make_active=True, make_default=True
        )
    recording.disable_timeline("step")


class _Scene:
    """Logs one result, stage by stage; each method is one step of :data:`STEPS`."""

    def __init__(
        self, rr, rec, result: GraspResult, *, root: str, detailed_grasps: int = DETAILED_GRASPS
    ) -> None:
        self.detailed = max(0, int(detailed_grasps))
        self.rr, self.rec, self.result, self.root = rr, rec, result, root
        self.scale = 1.0 / result.part.mm_per_unit  # mm -> file units for 3-D content
        self.px = result.settings.pixel_size_mm
        self.keys = gripper_keys(rr, result.grippers)
        self.kept = [v for v in result.views if v.kept]
        lo, hi = result.part.bbox_mm
        self.size = float(np.max(hi - lo)) * self.scale or 1.0  # part extent, file units

    # -- helpers -----------------------------------------------------------------------------

    def p(self, *parts: str) -> str:
        return entity_path(self.root, *parts)

    def step(self, name: str, message: str) -> None:
        self.rec.set_time("step", sequence=STEP[name])
        self.rec.log(self.p("log"), self.rr.TextLog(f"{STEP[name]} {name}: {message}"))

    def log(self, path: str, *archetypes, static: bool = False) -> None:
        self.rec.log(path, *archetypes, static=static)

    def heatmap(self, path: str, values: np.ndarray, value_range, *, colormap: str = "Viridis"):
        self.log(
            path,
            self.rr.DepthImage(
                np.asarray(values, dtype=np.float32),
                meter=1.0,
                colormap=colormap,
                depth_range=value_range,
            ),
        )

    def mask(self, path: str, classes: np.ndarray, labels: list[tuple]) -> None:
        rr = self.rr
        self.log(path, rr.AnnotationContext([rr.AnnotationInfo(*c) for c in labels]), static=True)
        self.log(path, rr.SegmentationImage(np.asarray(classes, dtype=np.uint8)))

    def ui(self, points: float):
        return self.rr.Radius.ui_points(points)

    # -- steps -------------------------------------------------------------------------------

    def inputs(self) -> None:
        rr, part = self.rr, self.result.part
        self.log(self.p("world"), rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self.step("inputs", f"part {part.path}, grippers {', '.join(self.keys)}")
        # Unshared vertices with face normals: sheet-metal edges stay crisp in the viewer.
        tri = part.vertices_mm[part.triangles] * self.scale  # (M, 3, 3)
        normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        normal /= np.linalg.norm(normal, axis=1, keepdims=True)
        self.log(
            self.p("world", "part"),
            rr.Mesh3D(
                vertex_positions=tri.reshape(-1, 3).astype(np.float32),
                triangle_indices=np.arange(tri.shape[0] * 3, dtype=np.uint32).reshape(-1, 3),
                vertex_normals=np.repeat(normal, 3, axis=0).astype(np.float32),
                albedo_factor=COLOURS["part"],
            ),
        )
        self.log(
            self.p("world", "part", "cog"),
            rr.Points3D(
                [part.center_of_gravity_mm * self.scale],
                radii=self.ui(6.0),
                colors=[COLOURS["cog"]],
                labels=["COG"],
            ),
        )
        for key, r in zip(self.keys, self.result.grippers, strict=True):
            self.mask(
                self.p("grippers", key, "footprint"),
                r.footprint,
                [(0, "no contact", (0, 0, 0, 0)), (1, "contact", COLOURS["footprint"])],
            )
            self.log(
                self.p("grippers", key, "summary"),
                rr.TextDocument(gripper_summary(r), media_type=rr.MediaType.MARKDOWN),
                static=True,
            )

    def projection(self) -> None:
        rr = self.rr
        kept = ", ".join(v.name for v in self.kept) or "none"
        dropped = "; ".join(f"{v.name} ({v.reason})" for v in self.result.views if not v.kept)
        self.step("projection", f"kept {kept}" + (f"; discarded {dropped}" if dropped else ""))
        for v in self.result.views:
            key = view_slug(v.name)
            frame = self.p("world", "views", key)
            m = v.object_from_pixel
            self.log(
                frame,
                rr.Transform3D(translation=m[:3, 3] * self.scale, mat3x3=m[:3, :3]),
                rr.TransformAxes3D(0.15 * self.size),
            )
            h, w = v.shape
            corners = np.array([[0, 0, 0], [w, 0, 0], [w, h, 0], [0, h, 0], [0, 0, 0]], float)
            colour = COLOURS["view_kept" if v.kept else "view_discarded"]
            self.log(
                self.p("world", "views", key, "image"),
                rr.LineStrips3D(
                    [corners * self.px * self.scale],
                    radii=self.ui(1.0),
                    colors=[colour],
                    labels=[f"{v.name} {'kept' if v.kept else 'discarded'}"],
                    show_labels=False,  # on hover: six frame labels would cover the part
                ),
            )
            finite = v.height_mm[v.mask]
            top = float(finite.max()) if finite.size else 1.0
            self.log(
                self.p("views", key, "height"),
                rr.DepthImage(
                    v.height_mm,
                    meter=1000.0,  # heights are in mm: 1000 units per metre
                    colormap="Turbo",
                    depth_range=(0.0, top if top > 0 else 1.0),
                ),
            )
            rgb = np.where(v.mask[..., None], (v.normals + 1.0) * 127.5, 0.0)
            self.log(self.p("views", key, "normals"), rr.Image(rgb.round().astype(np.uint8)))
            self.mask(
                self.p("views", key, "mask"),
                v.mask,
                [(0, "off the part", (0, 0, 0, 0)), (1, "part", (220, 220, 220))],
            )
            self.log(
                self.p("views", key, "status"),
                rr.TextDocument(view_status(v), media_type=rr.MediaType.MARKDOWN),
            )

    def heatmaps(self) -> None:
        self.step("heatmaps", "raw heatmaps H_o, H_og, H_ow, H_cog, H_s and collisions per view")
        for key, r in zip(self.keys, self.result.grippers, strict=True):
            ranges = raw_ranges(r)
            for m in r.heatmaps:
                base = ("grippers", key, "views", view_slug(m.view))
                for name in RAW_HEATMAPS:
                    colormap = "Inferno" if name == "roughness_mm" else "Viridis"
                    self.heatmap(
                        self.p(*base, name), getattr(m, name), ranges[name], colormap=colormap
                    )
                classes = np.where(m.collision, 2, np.where(m.candidates, 1, 0))
                self.mask(
                    self.p(*base, "candidates"),
                    classes,
                    [
                        (0, "off the part", (0, 0, 0, 0)),
                        (1, "candidate", (60, 180, 75)),
                        (2, "collision", (230, 25, 75)),
                    ],
                )
                angle = m.angle_deg  # the best angle at each pixel
                lo, hi = float(angle.min()), float(angle.max())
                self.heatmap(self.p(*base, "angle_deg"), angle, (lo, hi if hi > lo else lo + 1))

    def fusion(self) -> None:
        w = self.result.settings.weights
        self.step(
            "fusion",
            f"normalised heatmaps and H_c = {w.og:g} H~og + {w.ow:g} H~ow + {w.cog:g} H~cog "
            f"+ {w.s:g} H~s",
        )
        for key, r in zip(self.keys, self.result.grippers, strict=True):
            top = max_finite([m.H_c for m in r.heatmaps])
            for m in r.heatmaps:
                base = ("grippers", key, "views", view_slug(m.view))
                for name, k in NORMALISED_HEATMAPS.items():
                    self.heatmap(self.p(*base, "normalised", name), m.normalised[k], (0.0, 1.0))
                self.heatmap(self.p(*base, "H_c"), m.H_c, (0.0, top), colormap="Magma")

    def cells(self) -> None:
        gw, gh = self.result.settings.grid_mm
        self.step(
            "cells", f"each {gw:g} x {gh:g} mm grid cell's pick: the middle of its near-best pixels"
        )
        rr = self.rr
        for key, r in zip(self.keys, self.result.grippers, strict=True):
            for m, picks in zip(r.heatmaps, r.cells, strict=True):
                base = ("grippers", key, "views", view_slug(m.view), "H_c")
                h, w = m.H_c.shape
                cx, cy = picks.center_mm
                xs = cell_edges(cx, gw, w * self.px) / self.px
                ys = cell_edges(cy, gh, h * self.px) / self.px
                strips = [[[x, 0.0], [x, h]] for x in xs] + [[[0.0, y], [w, y]] for y in ys]
                self.log(
                    self.p(*base, "grid"),
                    rr.LineStrips2D(
                        strips, radii=self.ui(0.5), colors=[COLOURS["grid"]], draw_order=10.0
                    ),
                )
                self.log(
                    self.p(*base, "best"),
                    rr.Points2D(
                        pixel_xy(picks.rows, picks.cols),
                        radii=self.ui(2.0),
                        colors=[COLOURS["best"]],
                        draw_order=20.0,
                    ),
                )

    def spacing(self) -> None:
        gw = self.result.settings.grid_mm[0]
        self.step("spacing", f"drop picks closer than g_w / 2 = {gw / 2:g} mm to a better one")
        rr = self.rr
        for key, r in zip(self.keys, self.result.grippers, strict=True):
            for m, picks in zip(r.heatmaps, r.cells, strict=True):
                base = ("grippers", key, "views", view_slug(m.view), "H_c")
                for name, sel in (("dropped", ~picks.kept), ("kept", picks.kept)):
                    self.log(
                        self.p(*base, name),
                        rr.Points2D(
                            pixel_xy(picks.rows[sel], picks.cols[sel]),
                            radii=self.ui(2.5),
                            colors=[COLOURS[name]],
                            draw_order=30.0,
                        ),
                    )

    def grasps(self) -> None:
        counts = ", ".join(f"{k}: {len(r.grasps)}" for k, r in zip(self.keys, self.result.grippers))
        self.step("grasps", f"ranked grasps ({counts})")
        rr = self.rr
        for key, r in zip(self.keys, self.result.grippers, strict=True):
            grasps = r.grasps
            n = len(grasps)
            labels = [f"#{g.rank} {g.score:.3f} holds: {_holds_text(g.holds)}" for g in grasps]
            colours = score_colours(np.array([g.score for g in grasps]))
            radii = np.where(np.arange(n) < min(self.detailed, n), 6.0, 2.5)
            poses = np.array([g.object_from_tcp for g in grasps]).reshape(n, 4, 4)
            pos = poses[:, :3, 3] * self.scale
            world = ("world", "grippers", key, "grasps")
            self.log(
                self.p(*world),
                rr.Points3D(
                    pos,
                    radii=self.ui(radii),
                    colors=colours,
                    # a label per grasp would hide the part: shown on hover only
                    labels=labels,
                    show_labels=False,
                ),
            )
            # The full drawing for the best ones only.
            poses, pos = poses[: self.detailed], pos[: self.detailed]
            rot = poses[:, :3, :3]
            n = len(poses)
            axis = 0.4 * self.result.settings.grid_mm[0] * self.scale
            self.log(
                self.p(*world, "tcp"),
                rr.Arrows3D(
                    origins=np.repeat(pos, 3, axis=0),
                    vectors=(rot.transpose(0, 2, 1) * axis).reshape(-1, 3),
                    colors=np.tile(
                        [COLOURS["axis_x"], COLOURS["axis_y"], COLOURS["axis_z"]], (n, 1)
                    ),
                    radii=self.ui(0.75),
                ),
            )
            reach = max(r.gripper.radius_mm, self.result.settings.grid_mm[0]) * self.scale
            approach = rot[:, :, 2] * reach
            self.log(
                self.p(*world, "approach"),
                rr.Arrows3D(
                    origins=pos - approach,
                    vectors=approach,
                    colors=[COLOURS["approach"]],
                    radii=self.ui(1.0),
                ),
            )
            self.log(
                self.p(*world, "footprint"),
                rr.LineStrips3D(
                    placed_outlines(r.footprint, self.px, poses, scale=self.scale),
                    radii=self.ui(0.75),
                    colors=[COLOURS["footprint"]],
                ),
            )
            for m in r.heatmaps:
                on_view = [g for g in grasps if g.view == m.view]
                self.log(
                    self.p("grippers", key, "views", view_slug(m.view), "H_c", "grasps"),
                    rr.Points2D(
                        pixel_xy(
                            np.array([g.pixel[0] for g in on_view], dtype=np.int64),
                            np.array([g.pixel[1] for g in on_view], dtype=np.int64),
                        ),
                        radii=self.ui(np.where([g.rank <= _TOP_LABELLED for g in on_view], 5, 3)),
                        colors=[COLOURS["grasp"]],
                        labels=[f"#{g.rank} {g.score:.3f}" for g in on_view],
                        draw_order=40.0,
                    ),
                )

    def selection(self) -> None:
        rr, result = self.rr, self.result
        best = result.selected
        self.step(
            "selection",
            f"selected {best.gripper.name} (score {best.selection_score:.4f})"
            + "".join(f"; {r.gripper.name} {r.selection_score:.4f}" for r in result.grippers[1:]),
        )
        order = {id(r): k for k, r in zip(self.keys, result.grippers, strict=True)}
        self.log(
            self.p("selection"),
            rr.TextDocument(selection_document(result), media_type=rr.MediaType.MARKDOWN),
            # The same, for tools: entity names best first, and their scores.
            rr.AnyValues(
                selected_gripper=order[id(best)],
                grippers=[order[id(r)] for r in result.grippers],
                selection_scores=np.array([r.selection_score for r in result.grippers]),
            ),
        )

    def run(self, *, recording_s: float) -> None:
        from .. import __version__

        rr, part = self.rr, self.result.part
        text = run_document(self.result, rerun_version=rr.__version__, recording_s=recording_s)
        self.log(
            self.p("run"),
            rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN),
            rr.AnyValues(units=part.units, part=part.path, version=__version__),
            static=True,
        )


def _holds_text(holds: bool | None) -> str:
    return "unknown" if holds is None else "yes" if holds else "no"
