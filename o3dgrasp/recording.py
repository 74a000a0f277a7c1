"""Rerun recordings of a run: every stage's arrays, under a stable entity tree.

:func:`log_result` replays a finished :class:`~o3dgrasp.pipeline.GraspResult` onto the
``step`` timeline of a Rerun recording stream, one step per pipeline stage (:data:`STEPS`),
so that scrubbing the timeline replays the pipeline.  :func:`open_recording` makes the
stream that the CLI's ``--rrd``/``--spawn``/``--connect`` ask for, and
:func:`read_recording` reads a ``.rrd`` file back into numpy arrays (tests and tools).
The entity tree is documented in docs/recording.md and is part of the interface.

Frames and units: 3-D entities under ``world/`` are in the object frame of the part file,
in the file's units.  2-D entities are images on one view's pixel grid, indexed
(row, col) exactly like the pipeline's arrays, so the pixel under the viewer's cursor is
the ``pixel`` of the JSON output.

Every rerun call of o3dgrasp lives in this module, and rerun is imported only inside its
functions: a run that asks for no recording never imports rerun.
"""

from __future__ import annotations

import contextlib
import os
import platform
import socket
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any
from urllib.parse import urlsplit

import numpy as np

from .errors import InvalidInputError, SourceError
from .io import check_writable

if TYPE_CHECKING:
    import rerun as rr

    from .pipeline import GraspResult, GripperResult

__all__ = [
    "APPLICATION_ID",
    "DEFAULT_VIEWER_URL",
    "STEPS",
    "RecordedEntity",
    "check_viewer_url",
    "default_blueprint",
    "log_result",
    "open_recording",
    "read_recording",
    "view_key",
]

APPLICATION_ID = "o3dgrasp"
DEFAULT_VIEWER_URL = "rerun+http://127.0.0.1:9876/proxy"
_VIEWER_PORT = 9876

#: The ``step`` timeline: index = step value, in pipeline order.
STEPS = ("inputs", "projection", "heatmaps", "fusion", "cells", "spacing", "grasps", "selection")
_STEP = {name: i for i, name in enumerate(STEPS)}

# Entity name -> ViewHeatmaps attribute: the raw heatmaps (paper 3.2-3.4) ...
RAW_HEATMAPS = {
    "H_o": "overlap",
    "H_og": "overlap_gripper",
    "H_ow": "overlap_workpiece",
    "H_cog": "cog",
    "roughness_mm": "roughness_mm",
    "H_s": "smoothness",
}
# ... and the normalised ones (eq. 4): entity name -> key of ViewHeatmaps.normalised.
NORMALISED_HEATMAPS = {"H_og": "og", "H_ow": "ow", "H_cog": "cog", "H_s": "s"}
# ViewHeatmaps fields logged by name; any other per-pixel field (added by a later version)
# is logged generically under its field name.
_KNOWN_FIELDS = {
    "view",
    "angle_index",  # the same as angle_deg, as an index into GripperResult.angles_deg
    "normalised",
    "combined",
    "collision",
    "candidates",
    *RAW_HEATMAPS.values(),
}

#: Colours (RGB) shared with tools/recording_picture.py.
COLOURS = {
    "part": (175, 180, 190),
    "cog": (230, 40, 40),
    "view_kept": (70, 200, 90),
    "view_discarded": (150, 150, 150),
    "axis_x": (230, 50, 50),
    "axis_y": (50, 190, 50),
    "axis_z": (60, 110, 240),
    "approach": (255, 150, 0),
    "footprint": (0, 180, 255),
    "grid": (255, 255, 255, 90),
    "best": (200, 200, 200),
    "dropped": (255, 50, 50),
    "kept": (40, 230, 40),
    "grasp": (0, 230, 255),
    "grasp_low": (80, 80, 220),
    "grasp_high": (255, 215, 0),
}
_TOP_LABELLED = 10  # the best grasps are drawn larger, in 2-D and 3-D


def view_key(name: str) -> str:
    """Entity-path name of a view: ``"+z"`` -> ``"z_pos"``, ``"-x"`` -> ``"x_neg"``.

    (``+`` would need escaping in a Rerun entity path.)
    """
    return f"{name[1]}_{'pos' if name[0] == '+' else 'neg'}"


def _path(root: str, *parts: str) -> str:
    base = "/" + root.strip("/") if root.strip("/") else ""
    return base + "/" + "/".join(parts) if parts else base or "/"


def _gripper_keys(rr, results: tuple[GripperResult, ...]) -> list[str]:
    """One entity-path name per gripper: its name, escaped, made unique."""
    keys: list[str] = []
    for r in results:
        key = rr.escape_entity_path_part(r.gripper.name)
        base, n = key, 2
        while key in keys:
            key, n = f"{base}_{n}", n + 1
        keys.append(key)
    return keys


def _top_view(result: GraspResult) -> str | None:
    """The view the default layout shows: +z (the principal top) if kept, else the largest."""
    kept = [v for v in result.views if v.kept]
    if not kept:
        return None
    for v in kept:
        if v.name == "+z":
            return v.name
    return max(kept, key=lambda v: v.valid_pixels).name


# --------------------------------------------------------------------------------------------
# Logging a result
# --------------------------------------------------------------------------------------------


def log_result(
    result: GraspResult,
    recording: rr.RecordingStream,
    *,
    root: str = "/",
    blueprint: bool = True,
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
    scene = _Scene(rr, recording, result, root)
    scene.inputs()
    scene.projection()
    scene.heatmaps()
    scene.fusion()
    scene.cells()
    scene.spacing()
    scene.grasps()
    scene.selection()
    scene.run_document(recording_s=time.perf_counter() - t0)
    if blueprint:
        recording.send_blueprint(
            default_blueprint(result, root=root), make_active=True, make_default=True
        )
    recording.disable_timeline("step")


class _Scene:
    """Logs one result, stage by stage; each method is one step of :data:`STEPS`."""

    def __init__(self, rr, rec, result: GraspResult, root: str) -> None:
        self.rr, self.rec, self.result, self.root = rr, rec, result, root
        self.scale = 1.0 / result.part.mm_per_unit  # mm -> file units for 3-D content
        self.px = result.settings.pixel_size_mm
        self.keys = _gripper_keys(rr, result.grippers)
        self.kept = [v for v in result.views if v.kept]
        lo, hi = result.part.bbox_mm
        self.size = float(np.max(hi - lo)) * self.scale or 1.0  # part extent, file units

    # -- helpers -----------------------------------------------------------------------------

    def p(self, *parts: str) -> str:
        return _path(self.root, *parts)

    def step(self, name: str, message: str) -> None:
        self.rec.set_time("step", sequence=_STEP[name])
        self.rec.log(self.p("log"), self.rr.TextLog(f"{_STEP[name]} {name}: {message}"))

    def log(self, path: str, *archetypes, static: bool = False) -> None:
        self.rec.log(path, *archetypes, static=static)

    def heatmap(self, path: str, values: np.ndarray, value_range, colormap: str = "Viridis"):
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
                rr.TextDocument(self._gripper_summary(r), media_type=rr.MediaType.MARKDOWN),
                static=True,
            )

    def projection(self) -> None:
        rr = self.rr
        kept = ", ".join(v.name for v in self.kept) or "none"
        dropped = "; ".join(f"{v.name} ({v.reason})" for v in self.result.views if not v.kept)
        self.step("projection", f"kept {kept}" + (f"; discarded {dropped}" if dropped else ""))
        for v in self.result.views:
            key = view_key(v.name)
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
                rr.TextDocument(self._view_status(v), media_type=rr.MediaType.MARKDOWN),
            )

    def heatmaps(self) -> None:
        self.step("heatmaps", "raw heatmaps H_o, H_og, H_ow, H_cog, H_s and collisions per view")
        for key, r in zip(self.keys, self.result.grippers, strict=True):
            ranges = _raw_ranges(r)
            for m in r.heatmaps:
                base = ("grippers", key, "views", view_key(m.view))
                for name, attr in RAW_HEATMAPS.items():
                    colormap = "Inferno" if name == "roughness_mm" else "Viridis"
                    self.heatmap(self.p(*base, name), getattr(m, attr), ranges[name], colormap)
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
                for f in fields(m):
                    value = getattr(m, f.name)
                    if f.name in _KNOWN_FIELDS or not isinstance(value, np.ndarray):
                        continue
                    if value.shape == m.candidates.shape:
                        finite = value[np.isfinite(value)] if value.dtype != bool else value
                        lo = float(finite.min()) if finite.size else 0.0
                        hi = float(finite.max()) if finite.size else 1.0
                        self.heatmap(self.p(*base, f.name), value, (lo, hi if hi > lo else lo + 1))

    def fusion(self) -> None:
        w = self.result.settings.weights
        self.step(
            "fusion",
            f"normalised heatmaps and H_c = {w.og:g} H~og + {w.ow:g} H~ow + {w.cog:g} H~cog "
            f"+ {w.s:g} H~s",
        )
        for key, r in zip(self.keys, self.result.grippers, strict=True):
            top = _max_finite([m.combined for m in r.heatmaps])
            for m in r.heatmaps:
                base = ("grippers", key, "views", view_key(m.view))
                for name, k in NORMALISED_HEATMAPS.items():
                    self.heatmap(self.p(*base, "normalised", name), m.normalised[k], (0.0, 1.0))
                self.heatmap(self.p(*base, "H_c"), m.combined, (0.0, top), "Magma")

    def cells(self) -> None:
        gw, gh = self.result.settings.grid_mm
        self.step(
            "cells", f"each {gw:g} x {gh:g} mm grid cell's pick: the middle of its near-best pixels"
        )
        rr = self.rr
        for key, r in zip(self.keys, self.result.grippers, strict=True):
            for m, picks in zip(r.heatmaps, r.cells, strict=True):
                base = ("grippers", key, "views", view_key(m.view), "H_c")
                h, w = m.combined.shape
                cx, cy = picks.center_mm
                xs = _cell_edges(cx, gw, w * self.px) / self.px
                ys = _cell_edges(cy, gh, h * self.px) / self.px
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
                        _xy(picks.rows, picks.cols),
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
                base = ("grippers", key, "views", view_key(m.view), "H_c")
                for name, sel in (("dropped", ~picks.kept), ("kept", picks.kept)):
                    self.log(
                        self.p(*base, name),
                        rr.Points2D(
                            _xy(picks.rows[sel], picks.cols[sel]),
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
            labels = [f"#{g.rank} {g.score:.3f}" for g in grasps]
            colours = _score_colours(np.array([g.score for g in grasps]))
            radii = np.where(np.arange(n) < _TOP_LABELLED, 6.0, 3.0)
            poses = np.array([g.object_from_tcp for g in grasps]).reshape(n, 4, 4)
            pos = poses[:, :3, 3] * self.scale
            rot = poses[:, :3, :3]
            world = ("world", "grippers", key, "grasps")
            self.log(
                self.p(*world),
                rr.Points3D(pos, radii=self.ui(radii), colors=colours, labels=labels),
            )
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
                    _placed_outlines(r.footprint, self.px, poses, self.scale),
                    radii=self.ui(0.75),
                    colors=[COLOURS["footprint"]],
                ),
            )
            for m in r.heatmaps:
                on_view = [g for g in grasps if g.view == m.view]
                self.log(
                    self.p("grippers", key, "views", view_key(m.view), "H_c", "grasps"),
                    rr.Points2D(
                        _xy(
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
            rr.TextDocument(self._selection_document(), media_type=rr.MediaType.MARKDOWN),
            # The same, for tools: entity names best first, and their scores.
            rr.AnyValues(
                selected_gripper=order[id(best)],
                grippers=[order[id(r)] for r in result.grippers],
                selection_scores=np.array([r.selection_score for r in result.grippers]),
            ),
        )

    # -- documents ---------------------------------------------------------------------------

    def _view_status(self, v) -> str:
        state = "kept" if v.kept else f"discarded: {v.reason}"
        m = v.object_from_pixel
        rows = "\n".join(
            "| " + " | ".join(f"{round(x, 9) + 0.0:.4g}" for x in row) + " |" for row in m
        )
        return (
            f"# View {v.name}: {state}\n\n"
            f"- image: {v.shape[0]} rows x {v.shape[1]} cols at {v.pixel_size_mm:g} mm/pixel; "
            f"{v.valid_pixels} valid pixels (mask b_w)\n"
            f"- ray direction (object frame): ({', '.join(f'{round(x, 9) + 0.0:.4g}' for x in v.direction)})\n"
            "- `height`: DepthImage in mm (meter = 1000: the viewer shows metres), "
            "above the part's lowest point along the view axis; NaN off the part\n"
            "- `normals`: face normal n as RGB = (n + 1) / 2, object frame, facing the viewer\n\n"
            "object_from_pixel (mm; pixel (r, c) at height h is ((c + 0.5) px, (r + 0.5) px, h)):\n\n"
            "| | | | |\n|---|---|---|---|\n" + rows + "\n"
        )

    def _gripper_summary(self, r: GripperResult) -> str:
        g = r.gripper
        ranges = _raw_ranges(r)
        top = _max_finite([m.combined for m in r.heatmaps])
        lines = [
            f"# Gripper {g.name}",
            "",
            f"- kind: {g.kind}; compliance {g.compliance_mm:g} mm; file `{g.path}`",
            (
                f"- footprint b_g: {r.footprint.shape[0]} x {r.footprint.shape[1]} pixels, "
                f"{int(np.count_nonzero(r.footprint))} contact pixels"
            ),
            f"- selection score {r.selection_score:.4f}; {len(r.grasps)} grasps"
            + (f"; note: {r.note}" if r.note else ""),
            "",
            (
                "Heatmaps (DepthImage, meter = 1: the viewer's value is the heatmap value, "
                "shown with an 'm' suffix):"
            ),
            "",
            "| entity | meaning | colour range |",
            "|---|---|---|",
        ]
        meaning = {
            "H_o": "overlap: contact pixels on the part",
            "H_og": "overlap / gripper contact area",
            "H_ow": "overlap / workpiece area of the view",
            "H_cog": "closeness to the centre of gravity, D_max - d (mm)",
            "roughness_mm": "RMS plane residual (or mean height difference) under b_g, mm",
            "H_s": "smoothness, clip(1 - roughness / compliance, 0, 1)",
        }
        for name in RAW_HEATMAPS:
            lo, hi = ranges[name]
            lines.append(f"| `{name}` | {meaning[name]} | {lo:.4g} .. {hi:.4g} |")
        for name in NORMALISED_HEATMAPS:
            lines.append(
                f"| `normalised/{name}` | {name} / its max over the part (H_s: itself) | 0 .. 1 |"
            )
        lines.append(f"| `H_c` | combined heatmap (eq. 4) | 0 .. {top:.4g} |")
        lines.append("| `candidates` | 1 candidate, 2 collision, 0 off the part | classes |")
        return "\n".join(lines) + "\n"

    def _selection_document(self) -> str:
        result, w = self.result, self.result.settings.weights
        lines = [
            f"# Selected gripper: {result.selected.gripper.name}",
            "",
            (
                f"Selection score = max over candidates of {w.og:g} H_og + {w.ow:g} H_ow "
                "(paper 4.1), best first."
            ),
            "",
            "| rank | gripper | kind | selection score | grasps | best grasp score | note |",
            "|---|---|---|---|---|---|---|",
        ]
        for i, r in enumerate(result.grippers, start=1):
            best = f"{r.grasps[0].score:.4f}" if r.grasps else "-"
            mark = " (selected)" if i == 1 else ""
            lines.append(
                f"| {i} | {r.gripper.name}{mark} | {r.gripper.kind} | {r.selection_score:.4f} "
                f"| {len(r.grasps)} | {best} | {r.note or ''} |"
            )
        return "\n".join(lines) + "\n"

    def run_document(self, *, recording_s: float) -> None:
        from . import __version__

        rr, result = self.rr, self.result
        part, s = result.part, result.settings
        cog = ", ".join(f"{x * self.scale:.6g}" for x in part.center_of_gravity_mm)
        lines = [
            "# o3dgrasp run",
            "",
            f"o3dgrasp {__version__}, rerun-sdk {rr.__version__}, Python {platform.python_version()}",
            "",
        ]
        lines += [
            "## Inputs",
            "",
            (
                f"- part: `{part.path}` (units {part.units}; {len(part.triangles)} triangles; "
                f"{'closed' if part.closed else 'open'} mesh; COG ({cog}) {part.units})"
            ),
        ]
        lines += [f"- gripper {r.gripper.name}: `{r.gripper.path}`" for r in result.grippers]
        lines += [
            "",
            "## Settings (lengths in mm)",
            "",
            "| setting | value |",
            "|---|---|",
            f"| pixel_size_mm | {s.pixel_size_mm:g} |",
            f"| grid_mm | {s.grid_mm[0]:g} x {s.grid_mm[1]:g} |",
            "| weights | " + ", ".join(f"{k}={v:g}" for k, v in s.weights.as_dict().items()) + " |",
            f"| views | {s.views} |",
            f"| min_view_fraction | {s.min_view_fraction:g} |",
            f"| cog | {s.cog} |",
            f"| smoothness | {s.smoothness} |",
            f"| max_grasps | {s.max_grasps if s.max_grasps is not None else 'all'} |",
            "",
            "## Timings",
            "",
            "| stage | seconds |",
            "|---|---|",
        ]
        lines += [f"| {k} | {v:.3f} |" for k, v in result.timings_s.items()]
        lines += [
            f"| recording (up to this document) | {recording_s:.3f} |",
            "",
            "## Steps (timeline `step`)",
            "",
        ]
        lines += [f"{i}. {name}" for i, name in enumerate(STEPS)]
        self.log(
            self.p("run"),
            rr.TextDocument("\n".join(lines) + "\n", media_type=rr.MediaType.MARKDOWN),
            rr.AnyValues(units=part.units, part=part.path, version=__version__),
            static=True,
        )


def _cell_edges(center_mm: float, cell_mm: float, length_mm: float) -> np.ndarray:
    """Edges (mm) of grid cells centred on *center_mm* that fall inside ``[0, length_mm]``."""
    first = center_mm - (np.floor(center_mm / cell_mm + 0.5) - 0.5) * cell_mm
    return np.arange(first, length_mm + 1e-9, cell_mm)


def _xy(rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Rerun 2-D positions (x, y) of pixel centres (rows, cols): an image spans [0, W] x [0, H]."""
    return np.stack([np.asarray(cols) + 0.5, np.asarray(rows) + 0.5], axis=-1).reshape(-1, 2)


def _max_finite(arrays) -> float:
    tops = [float(np.nanmax(a)) for a in arrays if a is not None and np.isfinite(a).any()]
    top = max(tops, default=0.0)
    return top if top > 0 else 1.0


def _raw_ranges(r: GripperResult) -> dict[str, tuple[float, float]]:
    """Colour ranges shared by all views of one gripper, so that views compare by eye."""
    out = {name: (0.0, 1.0) for name in RAW_HEATMAPS}
    out["H_o"] = (0.0, float(max(np.count_nonzero(r.footprint), 1)))
    for name in ("H_ow", "H_cog", "roughness_mm"):
        out[name] = (0.0, _max_finite([getattr(m, RAW_HEATMAPS[name]) for m in r.heatmaps]))
    return out


def _score_colours(scores: np.ndarray) -> np.ndarray:
    """RGB (n, 3) uint8 from blue (lowest) to gold (best) by score."""
    if scores.size == 0:
        return np.zeros((0, 3), np.uint8)
    span = float(scores.max() - scores.min())
    t = (scores - scores.min()) / span if span > 0 else np.ones_like(scores)
    lo, hi = np.array(COLOURS["grasp_low"], float), np.array(COLOURS["grasp_high"], float)
    return (lo + t[:, None] * (hi - lo)).round().astype(np.uint8)


def footprint_outlines_mm(footprint: np.ndarray, pixel_size_mm: float) -> list[np.ndarray]:
    """Closed outlines (k, 2) of the footprint b_g in the gripper frame (x, y), mm.

    Traced through the centres of the boundary pixels (``cv2.findContours``), holes included.
    """
    import cv2

    contours, _ = cv2.findContours(
        footprint.astype(np.uint8), cv2.RETR_LIST, cv2.CHAIN_APPROX_SIMPLE
    )
    half = footprint.shape[0] // 2
    out = []
    for c in contours:
        # (col, row) -> gripper (x, y): seen from the viewer the gripper frame is mirrored,
        # gripper y = -image y at angle 0 (o3dgrasp.gripper.Gripper.pad_footprints)
        xy = (c[:, 0, :].astype(np.float64) - half) * pixel_size_mm * [1.0, -1.0]
        out.append(np.vstack([xy, xy[:1]]))
    return out


def _placed_outlines(
    footprint: np.ndarray, pixel_size_mm: float, poses: np.ndarray, scale: float
) -> list[np.ndarray]:
    """The footprint outlines placed at each pose (object_from_tcp), in file units."""
    strips = []
    for xy in footprint_outlines_mm(footprint, pixel_size_mm):
        # p = R @ (x, y, 0) + t, for all grasps and outline points at once.
        pts = (
            poses[:, None, :3, 3]
            + xy[None, :, 0, None] * poses[:, None, :3, 0]
            + xy[None, :, 1, None] * poses[:, None, :3, 1]
        )
        strips.extend(pts * scale)
    return strips


# --------------------------------------------------------------------------------------------
# Default layout
# --------------------------------------------------------------------------------------------


def default_blueprint(result: GraspResult, *, root: str = "/"):
    """The layout a recording opens on.

    Left: the 3-D scene (part, COG, view frames and the selected gripper's grasps) above
    tabs with the gripper selection, the run document and the step log.  Right: the
    selected gripper's heatmaps of the top view as a grid of 2-D views (raw and
    normalised on two tabs), H_c with the grid-cell picks and the grasps first.

    Returns
    -------
    rerun.blueprint.Blueprint
    """
    import rerun as rr
    import rerun.blueprint as rrb

    sel = _gripper_keys(rr, result.grippers)[0]
    units = result.part.units

    def p(*parts: str) -> str:
        return _path(root, *parts)

    world = p("world")
    scene = rrb.Spatial3DView(
        name=f"3-D: part, views, grasps of {result.selected.gripper.name} ({units})",
        origin=world,
        contents=["+ $origin/**", f"- {world}/grippers/**", f"+ {world}/grippers/{sel}/**"],
    )
    docs = rrb.Tabs(
        rrb.TextDocumentView(origin=p("selection"), name="Gripper selection"),
        rrb.TextDocumentView(origin=p("grippers", sel, "summary"), name="Heatmap ranges"),
        rrb.TextDocumentView(origin=p("run"), name="Run"),
        rrb.TextLogView(origin=p("log"), name="Steps"),
    )
    left = rrb.Vertical(scene, docs, row_shares=[3, 1])
    top = _top_view(result)
    if top is None:
        layout = left
    else:
        key = view_key(top)
        base = ("grippers", sel, "views", key)
        raw = [
            rrb.Spatial2DView(origin=p(*base, "H_c"), name=f"H_c + grid picks + grasps ({top})"),
            *(rrb.Spatial2DView(origin=p(*base, n), name=f"{n} ({top})") for n in RAW_HEATMAPS),
            rrb.Spatial2DView(origin=p(*base, "candidates"), name=f"candidates ({top})"),
            rrb.Spatial2DView(origin=p("views", key, "height"), name=f"height mm ({top})"),
        ]
        normalised = [
            rrb.Spatial2DView(origin=p(*base, "H_c"), name=f"H_c ({top})"),
            *(
                rrb.Spatial2DView(origin=p(*base, "normalised", n), name=f"normalised {n} ({top})")
                for n in NORMALISED_HEATMAPS
            ),
            rrb.Spatial2DView(origin=p("views", key, "normals"), name=f"normals ({top})"),
        ]
        heat = rrb.Tabs(
            rrb.Grid(*raw, grid_columns=3, name=f"{result.selected.gripper.name}: raw heatmaps"),
            rrb.Grid(*normalised, grid_columns=3, name="normalised heatmaps"),
        )
        layout = rrb.Horizontal(left, heat, column_shares=[1, 1])
    return rrb.Blueprint(
        layout,
        rrb.TimePanel(timeline="step", play_state="following", state="expanded"),
        rrb.SelectionPanel(state="collapsed"),
    )


# --------------------------------------------------------------------------------------------
# Recording streams for the CLI
# --------------------------------------------------------------------------------------------


def check_viewer_url(url: str, *, timeout_s: float = 2.0) -> str:
    """Check that a Rerun viewer listens at *url*; return the URL with its ``/proxy`` path.

    Raises
    ------
    InvalidInputError
        Not a ``rerun+http://HOST:PORT/proxy`` style URL.
    SourceError
        Nothing accepts a connection there (a viewer is started with ``rerun``).
    """
    parts = urlsplit(url)
    try:
        port = parts.port or _VIEWER_PORT
    except ValueError:
        port = None
    if parts.scheme not in ("rerun", "rerun+http", "rerun+https") or not parts.hostname or not port:
        raise InvalidInputError(
            f"{url!r} is not a Rerun viewer URL (expected e.g. {DEFAULT_VIEWER_URL})"
        )
    if parts.path not in ("", "/", "/proxy"):
        raise InvalidInputError(f"{url}: a Rerun viewer URL ends in /proxy")
    try:
        with socket.create_connection((parts.hostname, port), timeout=timeout_s):
            pass
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise SourceError(
            f"{url}: no Rerun viewer answers at {parts.hostname}:{port} ({reason}); "
            "start one with `rerun`"
        ) from None
    return f"{parts.scheme}://{parts.netloc}/proxy"


@contextlib.contextmanager
def open_recording(
    rrd: str | os.PathLike[str] | None = None,
    *,
    spawn: bool = False,
    connect: str | None = None,
    application_id: str = APPLICATION_ID,
) -> Iterator[rr.RecordingStream | None]:
    """A recording stream to a file, a spawned viewer and/or a running viewer.

    Use as ``with open_recording("run.rrd") as rec: generate_grasps(..., recording=rec)``.
    With no target it yields None and never imports rerun.

    Parameters
    ----------
    rrd : path-like, optional
        Write the recording here, atomically: into a temporary file beside it, renamed
        over *rrd* when the block ends without an error (removed otherwise).
    spawn : bool
        Start a local Rerun viewer (``rerun`` on port 9876) and stream to it live.
    connect : str, optional
        Stream to the viewer at this URL, e.g. :data:`DEFAULT_VIEWER_URL`.

    Raises
    ------
    SourceError
        *rrd* cannot be written, no viewer answers at *connect*, or the viewer cannot be
        started; checked before the block runs.
    """
    if rrd is None and not spawn and connect is None:
        yield None
        return
    target = check_writable(rrd) if rrd is not None else None
    urls = [check_viewer_url(connect)] if connect is not None else []

    import rerun as rr

    rec = rr.RecordingStream(application_id)
    rec.set_log_time_enabled(False)  # the `step` timeline is the one to scrub
    if spawn:
        urls.insert(0, _spawn_viewer(rr, rec))
    sinks = [rr.GrpcSink(u) for u in dict.fromkeys(urls)]
    tmp = None
    if target is not None:
        fd, name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
        os.close(fd)
        tmp = Path(name)
        sinks.append(rr.FileSink(str(tmp)))
    try:
        rec.set_sinks(*sinks)
        yield rec
        rec.disconnect()  # flushes and writes the file's footer
        if tmp is not None:
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(tmp, 0o666 & ~umask)  # mkstemp's 0600 would hide the file from others
            os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(Exception):
            rec.disconnect()
        if tmp is not None:
            tmp.unlink(missing_ok=True)
        raise


def _spawn_viewer(rr, rec) -> str:
    url = f"rerun+http://127.0.0.1:{_VIEWER_PORT}/proxy"
    # The viewer comes with rerun-sdk; find it beside our interpreter even when the
    # virtualenv is not activated (rerun looks on PATH only).
    exe = Path(sys.executable).with_name("rerun")
    where: dict[str, Any] = {"executable_path": str(exe)} if exe.is_file() else {}
    try:
        rr.spawn(port=_VIEWER_PORT, connect=False, recording=rec, **where)
    except RuntimeError as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise SourceError(f"cannot start the Rerun viewer: {first}") from None
    try:
        check_viewer_url(url, timeout_s=5.0)
    except SourceError:
        raise SourceError(
            f"the Rerun viewer did not start (nothing listens at {url}; see its messages "
            "above); write a file with --rrd instead"
        ) from None
    return url


# --------------------------------------------------------------------------------------------
# Reading a recording back
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class RecordedEntity:
    """What one entity path of a recording holds.

    Attributes
    ----------
    path : str
    steps : tuple of int
        The ``step`` values it was logged at, sorted (empty if only static).
    static : bool
        Some of its data is static (on no timeline).
    values : dict
        ``"Archetype:component"`` (or the plain name of an ``AnyValues`` field) -> its
        latest value: images as numpy arrays (``DepthImage:buffer`` -> (H, W) float32),
        ``Transform3D:mat3x3`` as (1, 3, 3) matrices, other numeric batches as numpy
        arrays, text batches as lists of str, ragged batches (line strips) as lists of
        arrays.
    """

    path: str
    steps: tuple[int, ...]
    static: bool
    values: dict[str, Any]


def read_recording(path: str | os.PathLike[str]) -> dict[str, RecordedEntity]:
    """Read the data of an ``.rrd`` file (its first recording) back, by entity path.

    Static data wins over temporal data; of temporal data the row at the highest ``step``
    wins (the state at the end of the timeline, as the viewer shows it).

    Raises
    ------
    SourceError
        The file cannot be read as a Rerun recording.
    """
    from rerun.chunk import RrdReader

    try:
        chunks = RrdReader(str(path)).stream().to_chunks()
    except (ValueError, RuntimeError, OSError) as exc:  # missing / not an RRD file
        raise SourceError(f"{path}: not a readable Rerun recording ({exc})") from None
    latest: dict[str, dict[str, tuple]] = {}
    steps: dict[str, set[int]] = {}
    static: set[str] = set()
    for chunk in chunks:
        entity = chunk.entity_path
        rb = chunk.to_record_batch()
        timelines = set(chunk.timeline_names)
        names = [n for n in rb.schema.names if n not in timelines and not n.startswith("rerun.")]
        step_values = rb.column("step").to_pylist() if "step" in timelines else [None] * rb.num_rows
        if chunk.is_static:
            static.add(entity)
        for row, step in enumerate(step_values):
            if step is not None:
                steps.setdefault(entity, set()).add(step)
            rank = (1, 0) if chunk.is_static else (0, step if step is not None else -1)
            for name in names:
                cell = rb.column(name)[row]
                if not cell.is_valid:
                    continue
                slot = latest.setdefault(entity, {})
                if name not in slot or rank >= slot[name][0]:
                    slot[name] = (rank, cell, rb, row)
    out = {}
    for entity, slot in latest.items():
        values = {}
        for name, (_, cell, rb, row) in slot.items():
            if name.endswith(":format"):
                continue
            if name.endswith(":buffer"):
                fmt_name = name.replace(":buffer", ":format")
                fmt = slot[fmt_name][1].as_py()[0] if fmt_name in slot else None
                values[name] = _decode_image(cell, fmt)
            elif name.endswith(":mat3x3"):  # stored column-major
                values[name] = np.asarray(cell.as_py(), float).reshape(-1, 3, 3).transpose(0, 2, 1)
            else:
                values[name] = _decode(cell.as_py())
        out[entity] = RecordedEntity(
            entity, tuple(sorted(steps.get(entity, ()))), entity in static, values
        )
    return out


_CHANNEL_DTYPES = {
    6: np.uint8,
    7: np.int8,
    8: np.uint16,
    9: np.int16,
    10: np.uint32,
    11: np.int32,
    12: np.uint64,
    13: np.int64,
    33: np.float16,
    34: np.float32,
    35: np.float64,
}
_CHANNELS = {None: 1, 1: 1, 2: 3, 3: 4, 4: 3, 5: 4}  # ColorModel: L, RGB, RGBA, BGR, BGRA


def _decode_image(cell, fmt: dict | None) -> np.ndarray:
    data = cell.values[0].values.to_numpy(zero_copy_only=False)
    if fmt is None:
        return data
    dtype = _CHANNEL_DTYPES.get(fmt.get("channel_datatype"), np.uint8)
    image = np.frombuffer(data.tobytes(), dtype)
    channels = _CHANNELS.get(fmt.get("color_model"), 1)
    shape = (fmt["height"], fmt["width"]) + ((channels,) if channels > 1 else ())
    return image.reshape(shape)


def _decode(value):
    if isinstance(value, list) and value and all(isinstance(v, str) for v in value):
        return value
    try:
        array = np.asarray(value)
    except ValueError:  # ragged: line strips of different lengths
        return [np.asarray(v) for v in value]
    return value if array.dtype == object else array
