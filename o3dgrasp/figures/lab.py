"""The lab figures: the measurement points over the part (``grid``), heatmap against
measured pressure (``evaluate``) and the weight fit (``fit-weights``).

Each function returns the PNG as bytes; the commands write them (:mod:`o3dgrasp._files`).
Views are drawn in the part's coordinates in the part file's units
(:mod:`o3dgrasp.figures._draw`).
"""

from __future__ import annotations

import math

import numpy as np

from ..results import TERMS
from ._draw import (
    POINT,
    display_for,
    draw_plan,
    gripper_outlines,
    new_figure,
    png_bytes,
    set_title,
    single_panel,
)

__all__ = ["fit_png", "grid_png", "scatter_png"]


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
    display = display_for(view, mm_per_unit, units)
    fig, ax, _ = single_panel(view, display, colorbar=False, legend=True)
    draw_plan(ax, display, view)
    d = display.points(grid.pixel_xy_mm)
    if len(d):
        ax.plot(d[:, 0], d[:, 1], color=POINT, linewidth=0.6, alpha=0.35, zorder=2)
        ax.scatter(d[:, 0], d[:, 1], s=22, color=POINT, zorder=3, label="measurement point")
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
        for line in gripper_outlines(gripper, view.pixel_size_mm):
            p = display.points(grid.pixel_xy_mm[0] + line)
            ax.plot(p[:, 0], p[:, 1], color=POINT, linestyle="--", linewidth=1.0, zorder=3)
        ax.plot(
            [], [], color=POINT, linestyle="--", label=f"{gripper.name} contact area at point 1"
        )
        ax.plot([], [], color=POINT, linewidth=0.6, alpha=0.5, label="visiting order")
        fig.legend(loc="lower center", ncols=3, fontsize=8, frameon=False)
    spacing = grid.spacing_mm / mm_per_unit
    set_title(
        ax,
        f"{part_name}: {len(d)} measurement points, {spacing:g} {units} grid",
        f"view {view.name} ({display.seen_from}), gripper {gripper.name}; "
        "labels: the id in the CSV = the visiting order",
    )
    return png_bytes(fig)


# --------------------------------------------------------------------------------------------
# evaluate
# --------------------------------------------------------------------------------------------


def scatter_png(evaluation) -> bytes:
    """Mean pressure against the sampled heatmap, with repeat spread and the fitted line."""
    e = evaluation
    c = e.correlation
    fig = new_figure(7.0, 5.0)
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
        ax.plot(xs, slope * xs + intercept, color=POINT, linewidth=1.5, label="least-squares line")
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
    set_title(ax, f"{e.part} / {e.gripper}: heatmap vs. measured pressure", f"view {e.view}")
    return png_bytes(fig)


# --------------------------------------------------------------------------------------------
# fit-weights
# --------------------------------------------------------------------------------------------


def fit_png(fit) -> bytes:
    """Per-set correlations (start, fitted, left out) and the mean-r landscape of the search."""
    fig = new_figure(13.0, 5.2)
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
    set_title(left, "Correlation per measured set", "a drop from blue to red shows over-fitting")

    held = ", ".join(f"w_{k} = {getattr(fit.start, k):g}" for k in TERMS if k not in fit.fitted)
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
    set_title(right, "Mean r over the search grid", f"held: {held}{inert}")
    w = fit.weights
    fig.suptitle(
        f"fit-weights: og={w.og:g} ow={w.ow:g} cog={w.cog:.3g} s={w.s:.3g}; mean r "
        f"{fit.mean_r_start:.3f} -> {fit.mean_r_fitted:.3f} (gain {fit.gain:+.3f})",
        fontsize=12,
    )
    return png_bytes(fig)


def _edges(centres: np.ndarray) -> np.ndarray:
    """Cell edges around (possibly unevenly spaced) grid values."""
    c = np.asarray(centres, dtype=np.float64)
    mid = 0.5 * (c[1:] + c[:-1])
    return np.concatenate([[c[0] - (mid[0] - c[0])], mid, [c[-1] + (c[-1] - mid[-1])]])
