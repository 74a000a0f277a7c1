"""PNG figures for people who do not run the viewer: grids, heatmaps, grasps, Table-1 scatters.

Every function returns the PNG as bytes (written by the caller with
:func:`o3dgrasp.io.write_atomic`, so nothing is left half-written).  matplotlib is
imported only here and only when a figure is drawn; it draws off-screen (Agg) without
touching pyplot's global state.

Views are drawn as the viewer sees them.  When a view's image axes are the part frame's
axes (the usual case for sheet metal), the picture is turned in its plane so that the
axes read as conventionally as possible (values growing to the right and upwards, z up)
and the axes are labelled with the part's own coordinates in the part file's units;
otherwise they are labelled with the view's pixel-frame coordinates.
"""

from __future__ import annotations

import io
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import O3dGraspError, SourceError
from .fitting import KEYS

__all__ = [
    "check_report_dir",
    "fit_png",
    "grasps_png",
    "grid_png",
    "heatmaps_png",
    "report_pngs",
    "require_matplotlib",
    "scatter_png",
    "view_slug",
    "write_report",
]

_DPI = 110
_PART = "#c8d5e3"  # the part in plan views
_EDGE = "#44546a"  # its outline
_POINT = "#d1495b"
_NO_GRASP = "#d9d9d9"  # on the part but no candidate (the pad would collide)


def require_matplotlib() -> None:
    """Raise a one-line :class:`O3dGraspError` with the install command if matplotlib is missing."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise O3dGraspError(
            "figures need matplotlib, a dependency of o3dgrasp that is missing here: pip install matplotlib"
        ) from None


def _figure(width_in: float, height_in: float, *, layout: str | None = "constrained"):
    require_matplotlib()
    from matplotlib.figure import Figure

    return Figure(figsize=(width_in, height_in), dpi=_DPI, layout=layout)


def _png(fig) -> bytes:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    buffer = io.BytesIO()
    # No "Software" stamp: the bytes depend on the data only.
    fig.savefig(buffer, format="png", metadata={"Software": None})
    return buffer.getvalue()


def view_slug(name: str) -> str:
    """A file-name-safe view name: ``+z`` -> ``plus_z``."""
    return ("plus_" if name[0] == "+" else "minus_") + name[1:]


# --------------------------------------------------------------------------------------------
# From a view's pixel frame to the picture
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class _Display:
    """Maps view pixel-frame mm to drawing coordinates (part units): ``d = a @ xy + b``."""

    a: np.ndarray
    b: np.ndarray
    transpose: bool  # the horizontal drawing axis runs along the image's y axis
    invert_x: bool
    invert_y: bool
    xlabel: str
    ylabel: str
    seen_from: str
    right: np.ndarray  # object-frame directions of the drawing's right and up
    up: np.ndarray

    def points(self, pixel_xy_mm: np.ndarray) -> np.ndarray:
        return np.asarray(pixel_xy_mm, dtype=np.float64) @ self.a.T + self.b

    def show(self, ax, image: np.ndarray, view, **kwargs):
        """``imshow`` of a (H, W) image of *view* in drawing coordinates."""
        h, w = image.shape[:2]
        px = view.pixel_size_mm
        corners = self.points(np.array([[0.0, 0.0], [w * px, h * px]]))
        if self.transpose:
            image = np.swapaxes(image, 0, 1)
        extent = [corners[0, 0], corners[1, 0], corners[0, 1], corners[1, 1]]
        artist = ax.imshow(image, origin="lower", extent=extent, interpolation="nearest", **kwargs)
        self.frame(ax, corners)
        return artist

    def frame(self, ax, corners: np.ndarray) -> None:
        xs, ys = sorted(corners[:, 0]), sorted(corners[:, 1])
        # A small margin keeps the part's edge (and a pad hanging over it) off the frame.
        margin = 0.03 * max(xs[1] - xs[0], ys[1] - ys[0])
        xs, ys = [xs[0] - margin, xs[1] + margin], [ys[0] - margin, ys[1] + margin]
        ax.set_xlim(xs[::-1] if self.invert_x else xs)
        ax.set_ylim(ys[::-1] if self.invert_y else ys)
        ax.set_aspect("equal")
        ax.set_xlabel(self.xlabel)
        ax.set_ylabel(self.ylabel)


def _display(view, mm_per_unit: float, units: str) -> _Display:
    r, t = view.object_from_pixel[:3, :3], view.object_from_pixel[:3, 3]
    axes = np.argmax(np.abs(r), axis=0)
    aligned = bool(np.all(np.abs(r[axes, np.arange(3)]) > 1 - 1e-9))
    toward = -np.asarray(view.direction)
    if not aligned:
        return _Display(
            np.eye(2) / mm_per_unit,
            np.zeros(2),
            False,
            False,
            False,
            f"view {view.name}: image x ({units})",
            f"view {view.name}: image y ({units})",
            f"seen from ({', '.join(f'{c:.2f}' for c in toward)})",
            r[:, 0].copy(),
            r[:, 1].copy(),
        )
    ix = (int(axes[0]), float(np.sign(r[axes[0], 0])))
    iy = (int(axes[1]), float(np.sign(r[axes[1], 1])))

    def neg(a):
        return (a[0], -a[1])

    # The four in-plane turns of the image; pick the one that reads most naturally.
    turns = [(ix, iy, False), (neg(iy), ix, True), (neg(ix), neg(iy), False), (iy, neg(ix), True)]

    def score(turn):
        (ha, hs), (va, vs), _ = turn
        return 1.05 * (hs > 0) + (vs > 0) + 0.75 * (va == 2 and vs > 0) + 1.1 * (ha < va)

    (ha, hs), (va, vs), transpose = max(turns, key=score)
    a = np.array([[r[ha, 0], r[ha, 1]], [r[va, 0], r[va, 1]]]) / mm_per_unit
    b = np.array([t[ha], t[va]]) / mm_per_unit
    k = int(np.argmax(np.abs(toward)))
    return _Display(
        a=np.round(a, 12) + 0.0,
        b=b,
        transpose=transpose,
        invert_x=hs < 0,
        invert_y=vs < 0,
        xlabel=f"part {'XYZ'[ha]} ({units})",
        ylabel=f"part {'XYZ'[va]} ({units})",
        seen_from=f"seen from {'+' if toward[k] > 0 else '-'}{'XYZ'[k]}",
        right=hs * np.eye(3)[ha],
        up=vs * np.eye(3)[va],
    )


def _outline(ax, display: _Display, view, **kwargs) -> None:
    """The part's outline (mask boundary) in the drawing."""
    import contourpy

    mask = np.pad(view.mask.astype(np.float64), 1)
    px = view.pixel_size_mm
    for line in contourpy.contour_generator(z=mask).lines(0.5):
        # Padded index (col, row) -> pixel-frame mm: the boundary lies between pixel centres.
        xy = (np.asarray(line) - 1 + 0.5) * px
        d = display.points(xy)
        ax.plot(d[:, 0], d[:, 1], color=_EDGE, linewidth=0.8, **kwargs)


def _gripper_outlines(gripper, pixel_size_mm: float, angle_deg: float = 0.0) -> list[np.ndarray]:
    """The contact surface's outlines as (m, 2) image offsets (mm) from the TCP, placed the way
    the heatmaps and the pose place it: TCP x at *angle_deg* from the image x axis, and the
    gripper frame mirrored as seen from the viewer (``Gripper.pad_footprints``).

    Pads are drawn exactly (circles as 96-gons, rectangles with their turn); a mesh
    gripper's rasterised footprint is outlined between pixel centres.
    """
    import contourpy

    if gripper.pads:
        lines = []
        for pad in gripper.pads:
            if pad.shape == "circle":
                a = np.linspace(0.0, 2 * np.pi, 97)
                r = pad.diameter_mm / 2
                line = np.stack([r * np.cos(a), r * np.sin(a)], axis=1)
            else:
                hw, hh = pad.width_mm / 2, pad.height_mm / 2
                line = np.array([[-hw, -hh], [hw, -hh], [hw, hh], [-hw, hh], [-hw, -hh]])
                c, s = math.cos(math.radians(pad.angle_deg)), math.sin(math.radians(pad.angle_deg))
                line = line @ np.array([[c, s], [-s, c]])
            lines.append(line + [pad.x_mm, pad.y_mm])
        c, s = math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))
        to_image = np.array([[c, s], [s, -c]])  # (gx, gy) -> (gx c + gy s, gx s - gy c)
        return [line @ to_image for line in lines]
    footprint = gripper.footprint(pixel_size_mm, angle_deg)
    k = footprint.shape[0] // 2
    z = np.pad(footprint.astype(np.float64), 1)
    return [
        (np.asarray(line) - 1 - k) * pixel_size_mm
        for line in contourpy.contour_generator(z=z).lines(0.5)
    ]


def _plan(ax, display: _Display, view, *, colour: str = _PART) -> None:
    """The part as a flat plan: shaded by height where it is not flat."""
    from matplotlib.colors import ListedColormap

    height = np.where(view.mask, view.height_mm, np.nan).astype(np.float64)
    spread = float(np.nanmax(height) - np.nanmin(height)) if view.mask.any() else 0.0
    if spread > 0.05:
        display.show(ax, height, view, cmap="Blues", vmin=np.nanmin(height) - spread, alpha=0.55)
    else:
        display.show(ax, np.where(view.mask, 1.0, np.nan), view, cmap=ListedColormap([colour]))
    _outline(ax, display, view)


def _title(ax, text: str, sub: str = "") -> None:
    """A left-aligned title, its lines wrapped to the room right of the axes' left edge."""
    import textwrap

    fig = ax.figure
    room_in = fig.get_figwidth() * (1 - ax.get_position().x0) - 0.1
    chars = max(30, int(room_in / 0.085))  # about 0.085 in per character at 11 pt
    lines = [textwrap.fill(t, chars) for t in (text, sub) if t]
    ax.set_title("\n".join(lines), fontsize=11, loc="left")


def _box_aspect(view, display: _Display) -> float:
    """Height / width of a view's drawing, margins included (as :meth:`_Display.frame`)."""
    h, w = view.shape
    px = view.pixel_size_mm
    corners = display.points(np.array([[0.0, 0.0], [w * px, h * px]]))
    span = np.abs(corners[1] - corners[0])
    margin = 0.03 * span.max()
    return float((span[1] + 2 * margin) / (span[0] + 2 * margin))


def _single_panel(view, display: _Display, *, colorbar: bool, legend: bool):
    """A figure with one view drawing (and a colour bar), laid out by hand in inches.

    The drawing's box has the view's aspect, at most 8 in wide and 7 in tall, so tall
    and long parts both get a picture without empty bands.
    """
    aspect = _box_aspect(view, display)
    box_w = 8.0
    box_h = box_w * aspect
    if box_h > 7.0:
        box_w, box_h = 7.0 / aspect, 7.0
    left, top = 0.85, 0.95  # room for a title of up to three lines
    right = 0.3 + (1.2 if colorbar else 0.0)
    bottom = 0.6 + (0.4 if legend else 0.0)
    fig_w = max(left + box_w + right, 7.5)  # room for the title
    fig_h = top + box_h + bottom
    fig = _figure(fig_w, fig_h, layout=None)
    x0 = left  # the title starts at the box's left edge and needs the width to its right
    ax = fig.add_axes((x0 / fig_w, bottom / fig_h, box_w / fig_w, box_h / fig_h))
    bar = None
    if colorbar:
        bar = fig.add_axes(
            ((x0 + box_w + 0.15) / fig_w, bottom / fig_h, 0.18 / fig_w, box_h / fig_h)
        )
    return fig, ax, bar


# --------------------------------------------------------------------------------------------
# grid
# --------------------------------------------------------------------------------------------


def grid_png(
    view,
    grid,
    *,
    part_name: str,
    gripper,
    units: str = "mm",
    mm_per_unit: float = 1.0,
) -> bytes:
    """The measurement points, numbered in visiting order, over the part's projection."""
    display = _display(view, mm_per_unit, units)
    fig, ax, _ = _single_panel(view, display, colorbar=False, legend=True)
    _plan(ax, display, view)
    d = display.points(grid.pixel_xy_mm)
    if len(d):
        ax.plot(d[:, 0], d[:, 1], color=_POINT, linewidth=0.6, alpha=0.35, zorder=2)
        ax.scatter(d[:, 0], d[:, 1], s=22, color=_POINT, zorder=3, label="measurement point")
        every = 1 if len(d) <= 120 else 5
        for n, (x, y) in enumerate(d, start=1):
            if n == 1 or n % every == 0:
                ax.annotate(
                    str(n),
                    (x, y),
                    xytext=(3, 3),
                    textcoords="offset points",
                    fontsize=7,
                    color="#222222",
                    zorder=4,
                )
        for line in _gripper_outlines(gripper, view.pixel_size_mm):
            p = display.points(grid.pixel_xy_mm[0] + line)
            ax.plot(p[:, 0], p[:, 1], color=_POINT, linestyle="--", linewidth=1.0, zorder=3)
        ax.plot(
            [], [], color=_POINT, linestyle="--", label=f"{gripper.name} contact area at point 1"
        )
        ax.plot([], [], color=_POINT, linewidth=0.6, alpha=0.5, label="visiting order")
        fig.legend(loc="lower center", ncols=3, fontsize=8, frameon=False)
    spacing = grid.spacing_mm / mm_per_unit
    _title(
        ax,
        f"{part_name}: {len(d)} measurement points, {spacing:g} {units} grid",
        f"view {view.name} ({display.seen_from}), gripper {gripper.name}; "
        "labels: the id in the CSV = the visiting order",
    )
    return _png(fig)


# --------------------------------------------------------------------------------------------
# evaluate
# --------------------------------------------------------------------------------------------


def scatter_png(evaluation) -> bytes:
    """Mean pressure against the sampled heatmap, with repeat spread and the fitted line."""
    e = evaluation
    c = e.correlation
    fig = _figure(7.0, 5.0)
    ax = fig.add_subplot()
    spread = np.where(np.isnan(e.spread), 0.0, e.spread)
    ax.errorbar(
        e.values,
        e.pressure,
        yerr=spread if spread.any() else None,
        fmt="o",
        markersize=4,
        color="#2e6f9e",
        ecolor="#9bbbd4",
        elinewidth=1,
        capsize=2,
        label=f"point (mean ± s.d. of {e.measurements.pressure.shape[1]} repeats)",
    )
    lo, hi = float(np.min(e.values)), float(np.max(e.values))
    if hi > lo:
        xs = np.array([lo, hi])
        slope, intercept = e.line
        ax.plot(xs, slope * xs + intercept, color=_POINT, linewidth=1.5, label="least-squares line")
    r = "n/a" if math.isnan(c.pearson_r) else f"{c.pearson_r:.3f}"
    p = "" if math.isnan(c.p_value) else f" (p = {c.p_value:.2g})"
    rho = "n/a" if math.isnan(c.spearman_rho) else f"{c.spearman_rho:.3f}"
    ax.text(
        0.02,
        0.97,
        f"n = {c.n}\nPearson r = {r}{p}\nSpearman ρ = {rho}",
        transform=ax.transAxes,
        va="top",
        fontsize=9,
        bbox={"boxstyle": "round", "facecolor": "white", "edgecolor": "#bbbbbb"},
    )
    ax.set_xlabel(e.label)
    ax.set_ylabel("vacuum pressure (mbar, as recorded)")
    ax.grid(True, color="#eeeeee")
    ax.legend(loc="lower right", fontsize=8)
    _title(ax, f"{e.part} / {e.gripper}: heatmap vs. measured pressure", f"view {e.view}")
    return _png(fig)


# --------------------------------------------------------------------------------------------
# grasp --report
# --------------------------------------------------------------------------------------------

# (attribute of ViewHeatmaps, title, colour-bar label, colour map, fixed range or None)
_PANELS = (
    ("overlap_gripper", "H_og: pad on the part", "share of the pad area", "viridis", (0, 1)),
    ("overlap_workpiece", "H_ow: part under the pad", "share of the part's area", "viridis", None),
    ("cog", "H_cog: closeness to the centre of gravity", "mm", "magma", None),
    ("smoothness", "H_s: smoothness", "score (1 = flat)", "cividis", (0, 1)),
    ("combined", "H_c: combined score", "weighted sum", "turbo", None),
)


def heatmaps_png(result, gripper_result, view_heatmaps) -> bytes:
    """Every heatmap of one gripper on one view, each with its colour bar."""
    part = result.part
    view = next(v for v in result.views if v.name == view_heatmaps.view)
    display = _display(view, part.mm_per_unit, part.units)
    m = view_heatmaps
    collides = bool(m.collision.any())
    fig, axes, bars = _panels(view, display, len(_PANELS) + 1, head_in=0.85 if collides else 0.6)
    from matplotlib.colors import ListedColormap

    for ax, bar, (attr, title, unit, cmap, limits) in zip(axes, bars, _PANELS, strict=False):
        values = np.where(m.candidates, getattr(m, attr), np.nan)
        artist = _heat(ax, display, view, values, cmap=cmap, limits=limits)
        fig.colorbar(artist, cax=bar, label=unit)
        _title(ax, title)
    ax, bar = axes[-1], bars[-1]
    height = np.where(view.mask, view.height_mm, np.nan).astype(np.float64)
    lo, hi = (float(np.nanmin(height)), float(np.nanmax(height))) if view.mask.any() else (0, 1)
    if hi - lo < 1e-3:
        lo, hi = lo - 1.0, hi + 1.0
    from matplotlib import colormaps

    # Greys without its black end, so the lowest face stays distinguishable from the outline.
    greys = ListedColormap(colormaps["Greys_r"](np.linspace(0.3, 1.0, 256)))
    artist = display.show(ax, height, view, cmap=greys, vmin=lo, vmax=hi)
    collide = np.where(m.collision, 1.0, np.nan)
    display.show(ax, collide, view, cmap=ListedColormap([_POINT]), alpha=0.6)
    fig.colorbar(artist, cax=bar, label="height above the lowest point (mm)")
    _outline(ax, display, view)
    _title(ax, "height; red: the pad would collide")
    w = result.settings.weights
    fig.suptitle(
        f"{_stem(part.path)}: heatmaps of {gripper_result.gripper.name} in view {view.name} "
        f"({display.seen_from}); weights og={w.og:g} ow={w.ow:g} cog={w.cog:g} s={w.s:g}"
        + (
            "\nlight grey: on the part, but no grasp there (the pad would collide)"
            if collides
            else ""
        ),
        fontsize=12,
        y=1 - 0.12 / fig.get_figheight(),
        va="top",
    )
    return _png(fig)


def _panels(view, display: _Display, count: int, *, head_in: float = 0.6):
    """A figure of *count* map panels, each with its colour bar, laid out by hand.

    matplotlib's constrained layout costs about half a second on a dozen axes; the panels
    here all share one shape, so fixed margins (inches) around boxes of the view's aspect
    do the same job.  Returns the figure, the panels' axes and their colour-bar axes.
    """
    aspect = _box_aspect(view, display)
    cols, box_w = (3, 3.7) if aspect >= 0.6 else (2, 5.5) if aspect >= 0.3 else (1, 10.0)
    box_h = box_w * aspect
    if box_h > 4.5:
        box_w, box_h = 4.5 / aspect, 4.5
    rows = math.ceil(count / cols)
    left, right, top, bottom, head = 0.85, 1.3, 0.45, 0.6, head_in  # inches
    cell_w, cell_h = left + box_w + right, top + box_h + bottom
    fig_w, fig_h = cols * cell_w + 0.2, head + rows * cell_h
    fig = _figure(fig_w, fig_h, layout=None)
    axes, bars = [], []
    for k in range(count):
        row, col = divmod(k, cols)
        x0 = 0.1 + col * cell_w + left
        y0 = fig_h - head - (row + 1) * cell_h + bottom
        axes.append(fig.add_axes((x0 / fig_w, y0 / fig_h, box_w / fig_w, box_h / fig_h)))
        bars.append(
            fig.add_axes(((x0 + box_w + 0.12) / fig_w, y0 / fig_h, 0.16 / fig_w, box_h / fig_h))
        )
    return fig, axes, bars


def _heat(ax, display, view, values, *, cmap, limits=None):
    from matplotlib import colormaps
    from matplotlib.colors import ListedColormap

    on_part_no_grasp = np.where(view.mask & np.isnan(values), 1.0, np.nan)
    display.show(ax, on_part_no_grasp, view, cmap=ListedColormap([_NO_GRASP]))
    finite = values[np.isfinite(values)]
    if limits is not None:
        vmin, vmax = limits
    else:
        vmin, vmax = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
        if vmax <= vmin:  # a constant map: centre its one colour
            vmin, vmax = vmin - 0.5 * max(abs(vmin), 1.0), vmax + 0.5 * max(abs(vmax), 1.0)
    artist = display.show(ax, values, view, cmap=colormaps[cmap], vmin=vmin, vmax=vmax)
    _outline(ax, display, view)
    return artist


def grasps_png(
    result, gripper_result, view_name: str, *, label_up_to: int = 30, outline_up_to: int = 10
) -> bytes:
    """The part's projection with the gripper's ranked grasps in one view drawn and numbered.

    Every grasp is a dot coloured by its score; the best ``label_up_to`` carry their rank
    and the best ``outline_up_to`` of this view also show the gripper's contact area.
    """
    from matplotlib import colormaps, patheffects
    from matplotlib.cm import ScalarMappable
    from matplotlib.collections import LineCollection
    from matplotlib.colors import Normalize

    part = result.part
    view = next(v for v in result.views if v.name == view_name)
    display = _display(view, part.mm_per_unit, part.units)
    fig, ax, bar = _single_panel(view, display, colorbar=True, legend=True)
    _plan(ax, display, view)
    grasps = [g for g in gripper_result.grasps if g.view == view_name]
    px = view.pixel_size_mm
    scores = [g.score for g in gripper_result.grasps] or [0.0]
    norm = Normalize(min(scores), max(max(scores), min(scores) + 1e-9))
    cmap = colormaps["viridis"]
    centres = np.array(
        [display.points((np.array(g.pixel[::-1], dtype=np.float64) + 0.5) * px) for g in grasps]
    ).reshape(-1, 2)
    lines = [
        display.points((np.array(g.pixel[::-1], dtype=np.float64) + 0.5) * px + line)
        for g in grasps[:outline_up_to]
        for line in _gripper_outlines(gripper_result.gripper, px, g.angle_deg)
    ]
    if lines:
        ax.add_collection(
            LineCollection(lines, colors="#222222", linewidths=0.9, alpha=0.7, zorder=3)
        )
    if len(grasps):
        # Worst first, so the best dots are drawn on top.
        order = np.arange(len(grasps))[::-1]
        ax.scatter(
            centres[order, 0],
            centres[order, 1],
            c=[grasps[i].score for i in order],
            cmap=cmap,
            norm=norm,
            s=16,
            edgecolors="#333333",
            linewidths=0.3,
            zorder=4,
        )
    halo = [patheffects.withStroke(linewidth=2.5, foreground="white")]
    for g, (x, y) in zip(grasps, centres, strict=True):
        if g.rank <= label_up_to:
            ax.annotate(
                str(g.rank),
                (x, y),
                xytext=(4, 4),
                textcoords="offset points",
                fontsize=8,
                fontweight="bold" if g.rank <= 10 else "normal",
                color="#111111",
                path_effects=halo,
                zorder=5,
            )
    cog = display.points(view.object_to_pixel_xy(part.center_of_gravity_mm[None]))[0]
    ax.plot(*cog, marker="P", markersize=9, color="#f28e2b", markeredgecolor="black", zorder=4.5)
    ax.plot(
        [],
        [],
        marker="o",
        linestyle="",
        color=cmap(0.7),
        markeredgecolor="#333333",
        label="grasp (colour: score)",
    )
    if lines:
        ax.plot(
            [],
            [],
            color="#222222",
            alpha=0.7,
            label=f"{gripper_result.gripper.name} contact area, best {min(outline_up_to, len(grasps))} here",
        )
    ax.plot(
        [],
        [],
        marker="P",
        linestyle="",
        color="#f28e2b",
        markeredgecolor="black",
        label="centre of gravity",
    )
    fig.legend(loc="lower center", ncols=3, fontsize=8, frameon=False)
    fig.colorbar(ScalarMappable(norm, cmap), cax=bar, label="grasp score H_c")
    total = len(gripper_result.grasps)
    sub = (
        f"view {view.name} ({display.seen_from}): {len(grasps)} of {total} grasps; "
        f"numbers: rank 1-{label_up_to} over all views"
    )
    _title(ax, f"{_stem(part.path)}: ranked grasps of {gripper_result.gripper.name}", sub)
    return _png(fig)


def report_pngs(result) -> dict[str, bytes]:
    """All figures of ``grasp --report``: file name -> PNG bytes (selected gripper)."""
    selected = result.selected
    out: dict[str, bytes] = {}
    for maps in selected.heatmaps:
        slug = view_slug(maps.view)
        out[f"heatmaps_{slug}.png"] = heatmaps_png(result, selected, maps)
        out[f"grasps_{slug}.png"] = grasps_png(result, selected, maps.view)
    return out


def _stem(path: str) -> str:
    return Path(path).stem


# --------------------------------------------------------------------------------------------
# fit-weights
# --------------------------------------------------------------------------------------------


def fit_png(fit) -> bytes:
    """Per-set correlations (start, fitted, left out) and the mean-r landscape of the search."""
    fig = _figure(13.0, 5.2)
    left, right = fig.subplots(1, 2, width_ratios=[1.35, 1])
    k = len(fit.names)
    x = np.arange(k)
    width = 0.27
    bars = [
        (fit.r_start, "start weights", "#9bbbd4"),
        (fit.r_fitted, "fitted on all sets", "#2e6f9e"),
    ]
    if len(fit.left_out_weights):
        bars.append((fit.r_left_out, "fitted without this set", "#d1495b"))
    for n, (values, label, colour) in enumerate(bars):
        offset = (n - (len(bars) - 1) / 2) * width
        left.bar(
            x + offset, values, width, label=f"{label} (mean {np.mean(values):.3f})", color=colour
        )
    left.axhline(0, color="#888888", linewidth=0.8)
    left.set_xticks(x, [name.replace("/", "\n") for name in fit.names], fontsize=8)
    left.set_ylabel("Pearson r of H_c with mean pressure")
    left.set_ylim(min(0.0, float(np.nanmin([np.nanmin(b[0]) for b in bars])) - 0.05), 1.05)
    left.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), ncols=3, fontsize=8, frameon=False)
    left.grid(True, axis="y", color="#eeeeee")
    _title(left, "Correlation per measured set", "a drop from blue to red shows over-fitting")

    held = ", ".join(f"w_{k} = {getattr(fit.start, k):g}" for k in KEYS if k not in fit.fitted)
    if len(fit.fitted) == 2:
        artist = right.pcolormesh(
            _edges(fit.grid), _edges(fit.grid), fit.grid_mean_r.T, cmap="viridis", shading="flat"
        )
        fig.colorbar(artist, ax=right, label="mean Pearson r")
        start = [getattr(fit.start, k) for k in fit.fitted]
        best = [getattr(fit.weights, k) for k in fit.fitted]
        right.plot(
            *start,
            marker="o",
            markersize=9,
            color="white",
            markeredgecolor="black",
            linestyle="",
            label="start",
        )
        right.plot(
            *best,
            marker="*",
            markersize=14,
            color="#f28e2b",
            markeredgecolor="black",
            linestyle="",
            label="fitted",
        )
        right.set_xlabel(f"w_{fit.fitted[0]}")
        right.set_ylabel(f"w_{fit.fitted[1]}")
        right.legend(loc="upper right", fontsize=8)
    elif len(fit.fitted) == 1:
        key = fit.fitted[0]
        right.plot(fit.grid, fit.grid_mean_r, color="#2e6f9e", marker=".", label="grid search")
        right.axvline(getattr(fit.start, key), color="#888888", linestyle="--", label="start")
        right.plot(
            getattr(fit.weights, key),
            fit.mean_r_fitted,
            marker="*",
            markersize=14,
            color="#f28e2b",
            markeredgecolor="black",
            linestyle="",
            label="fitted",
        )
        right.set_xlabel(f"w_{key}")
        right.set_ylabel("mean Pearson r")
        right.grid(True, color="#eeeeee")
        right.legend(loc="lower right", fontsize=8)
    else:
        right.text(
            0.5,
            0.5,
            "nothing to fit:\nevery fitted map is constant\nat the measured points",
            ha="center",
            va="center",
            transform=right.transAxes,
        )
        right.set_axis_off()
    inert = f"; no effect here: {', '.join('w_' + k for k in fit.inert)}" if fit.inert else ""
    _title(right, "Mean r over the search grid", f"held: {held}{inert}")
    w = fit.weights
    fig.suptitle(
        f"fit-weights: og={w.og:g} ow={w.ow:g} cog={w.cog:.3g} s={w.s:.3g}; mean r "
        f"{fit.mean_r_start:.3f} -> {fit.mean_r_fitted:.3f} (gain {fit.gain:+.3f})",
        fontsize=12,
    )
    return _png(fig)


def _edges(centres: np.ndarray) -> np.ndarray:
    """Cell edges around (possibly unevenly spaced) grid values."""
    c = np.asarray(centres, dtype=np.float64)
    mid = 0.5 * (c[1:] + c[:-1])
    return np.concatenate([[c[0] - (mid[0] - c[0])], mid, [c[-1] + (c[-1] - mid[-1])]])


def check_report_dir(path: str | os.PathLike[str]) -> Path:
    """Fail early (before any work) unless *path* is, or can be made, a writable folder."""
    require_matplotlib()
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise SourceError(f"{p}: exists and is not a folder")
    existing = p if p.exists() else p.parent if str(p.parent) else Path(".")
    if not existing.is_dir():
        raise SourceError(f"{p}: the folder {existing} does not exist")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise SourceError(f"{p}: the folder {existing} is not writable")
    return p


def write_report(path: str | os.PathLike[str], pictures: dict[str, bytes]) -> None:
    """Write the report's PNGs into the folder *path* (made if missing), each atomically."""
    from .io import write_atomic

    p = check_report_dir(path)
    p.mkdir(exist_ok=True)
    for name, data in pictures.items():
        write_atomic(p / name, data)
