"""The picture report of a grasp run (``o3dgrasp grasp --report DIR``): per kept view of the
selected gripper, every heatmap and the ranked grasps over the part.

Reads a :class:`~o3dgrasp.results.GraspResult`; views are drawn in the part's coordinates
in the part file's units (:mod:`o3dgrasp.figures._draw`).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from ..projection import view_slug
from ..results import TERMS, heatmap_name
from ._draw import (
    NO_GRASP,
    POINT,
    box_aspect,
    display_for,
    draw_outline,
    draw_plan,
    gripper_outlines,
    new_figure,
    png_bytes,
    set_title,
    single_panel,
    stem,
)

__all__ = ["grasps_png", "heatmaps_png", "report_pngs"]


@dataclass(frozen=True, slots=True)
class _Panel:
    """One heatmap panel: the :class:`~o3dgrasp.results.ViewHeatmaps` attribute, what it
    shows, its colour bar's label, colour map and fixed range (None: the map's own)."""

    heatmap: str
    what: str
    unit: str
    cmap: str
    limits: tuple[float, float] | None = None


_WHAT = {
    "og": ("pad on the part", "share of the pad area", "viridis", (0, 1)),
    "ow": ("part under the pad", "share of the part's area", "viridis", None),
    "cog": ("closeness to the centre of gravity", "mm", "magma", None),
    "s": ("smoothness", "score (1 = flat)", "cividis", (0, 1)),
}
_PANELS = (
    *(_Panel(heatmap_name(t), *_WHAT[t]) for t in TERMS),
    _Panel("H_c", "combined score", "weighted sum", "turbo"),
)


def heatmaps_png(result, gripper_result, view_heatmaps) -> bytes:
    """Every heatmap of one gripper on one view, each with its colour bar.

    Parameters
    ----------
    result : GraspResult
    gripper_result : GripperResult
        One of ``result.grippers``.
    view_heatmaps : ViewHeatmaps
        One of ``gripper_result.heatmaps``.

    Returns
    -------
    bytes
        The PNG: H_og, H_ow, H_cog, H_s and H_c where a grasp may be, and the height with
        the pixels where the pad would collide.
    """
    from matplotlib import colormaps
    from matplotlib.colors import ListedColormap

    part = result.part
    m = view_heatmaps
    view = result.view(m.view)
    display = display_for(view, part.mm_per_unit, part.units)
    collides = bool(m.collision.any())
    fig, axes, bars = _panels(view, display, len(_PANELS) + 1, head_in=0.85 if collides else 0.6)
    for ax, bar, panel in zip(axes, bars, _PANELS, strict=False):
        values = np.where(m.candidates, getattr(m, panel.heatmap), np.nan)
        artist = _heat(ax, display, view, values=values, cmap=panel.cmap, limits=panel.limits)
        fig.colorbar(artist, cax=bar, label=panel.unit)
        set_title(ax, f"{panel.heatmap}: {panel.what}")
    ax, bar = axes[-1], bars[-1]
    height = np.where(view.mask, view.height_mm, np.nan).astype(np.float64)
    lo, hi = (float(np.nanmin(height)), float(np.nanmax(height))) if view.mask.any() else (0, 1)
    if hi - lo < 1e-3:
        lo, hi = lo - 1.0, hi + 1.0
    # Greys without its black end, so the lowest face stays distinguishable from the outline.
    greys = ListedColormap(colormaps["Greys_r"](np.linspace(0.3, 1.0, 256)))
    artist = display.show(ax, height, view, cmap=greys, vmin=lo, vmax=hi)
    collide = np.where(m.collision, 1.0, np.nan)
    display.show(ax, collide, view, cmap=ListedColormap([POINT]), alpha=0.6)
    fig.colorbar(artist, cax=bar, label="height above the lowest point (mm)")
    draw_outline(ax, display, view)
    set_title(ax, "height; red: the pad would collide")
    w = result.settings.weights
    weights = " ".join(f"{t}={getattr(w, t):g}" for t in TERMS)
    fig.suptitle(
        f"{stem(part.path)}: heatmaps of {gripper_result.gripper.name} in view {view.name} "
        f"({display.seen_from}); weights {weights}"
        + (
            "\nlight grey: on the part, but no grasp there (the pad would collide)"
            if collides
            else ""
        ),
        fontsize=12,
        y=1 - 0.12 / fig.get_figheight(),
        va="top",
    )
    return png_bytes(fig)


def _panels(view, display, count: int, *, head_in: float = 0.6):
    """A figure of *count* map panels, each with its colour bar, laid out by hand.

    matplotlib's constrained layout costs about half a second on a dozen axes; the panels
    here all share one shape, so fixed margins (inches) around boxes of the view's aspect
    do the same job.  Returns the figure, the panels' axes and their colour-bar axes.
    """
    aspect = box_aspect(view, display)
    cols, box_w = (3, 3.7) if aspect >= 0.6 else (2, 5.5) if aspect >= 0.3 else (1, 10.0)
    box_h = box_w * aspect
    if box_h > 4.5:
        box_w, box_h = 4.5 / aspect, 4.5
    rows = math.ceil(count / cols)
    left, right, top, bottom, head = 0.85, 1.3, 0.45, 0.6, head_in  # inches
    cell_w, cell_h = left + box_w + right, top + box_h + bottom
    fig_w, fig_h = cols * cell_w + 0.2, head + rows * cell_h
    fig = new_figure(fig_w, fig_h, layout=None)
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


def _heat(ax, display, view, *, values: np.ndarray, cmap: str, limits=None):
    """One (H, W) map where it is finite, light grey on the rest of the part, outlined."""
    from matplotlib import colormaps
    from matplotlib.colors import ListedColormap

    on_part_no_grasp = np.where(view.mask & np.isnan(values), 1.0, np.nan)
    display.show(ax, on_part_no_grasp, view, cmap=ListedColormap([NO_GRASP]))
    finite = values[np.isfinite(values)]
    if limits is not None:
        vmin, vmax = limits
    else:
        vmin, vmax = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
        if vmax <= vmin:  # a constant map: centre its one colour
            vmin, vmax = vmin - 0.5 * max(abs(vmin), 1.0), vmax + 0.5 * max(abs(vmax), 1.0)
    artist = display.show(ax, values, view, cmap=colormaps[cmap], vmin=vmin, vmax=vmax)
    draw_outline(ax, display, view)
    return artist


def grasps_png(
    result,
    gripper_result,
    view_name: str,
    *,
    label_up_to: int = 30,
    outline_up_to: int = 10,
    dpi: float | None = None,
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
    view = result.view(view_name)
    display = display_for(view, part.mm_per_unit, part.units)
    fig, ax, bar = single_panel(view, display, colorbar=True, legend=True)
    draw_plan(ax, display, view)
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
        for line in gripper_outlines(gripper_result.gripper, px, g.angle_deg)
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
    set_title(ax, f"{stem(part.path)}: ranked grasps of {gripper_result.gripper.name}", sub)
    return png_bytes(fig, dpi=dpi)


def report_pngs(result) -> dict[str, bytes]:
    """All figures of ``grasp --report`` for the selected gripper: file name -> PNG bytes.

    Per kept view ``heatmaps_<view>.png`` (:func:`heatmaps_png`) and ``grasps_<view>.png``
    (:func:`grasps_png`), ``<view>`` as :func:`o3dgrasp.projection.view_slug` names it
    (``+z`` -> ``z_pos``).
    """
    selected = result.selected
    out: dict[str, bytes] = {}
    for maps in selected.heatmaps:
        slug = view_slug(maps.view)
        out[f"heatmaps_{slug}.png"] = heatmaps_png(result, selected, maps)
        out[f"grasps_{slug}.png"] = grasps_png(result, selected, maps.view)
    return out


_REPORT_FILE = re.compile(r"(heatmaps|grasps)_[xyz]_(pos|neg)\.png")


def is_report_file(name: str) -> bool:
    """Whether *name* is a file :func:`report_pngs` writes (a report folder may hold only these)."""
    return _REPORT_FILE.fullmatch(name) is not None
