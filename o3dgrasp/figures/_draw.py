"""What every figure shares: the matplotlib check, figures and their PNG bytes, and views
drawn in the part's coordinates (outlines, plans, titles, one-panel layouts).

matplotlib (and OpenCV, which traces the outlines) are imported inside the functions that
draw, so importing :mod:`o3dgrasp.figures` costs nothing.  Figures are drawn off-screen
(Agg) without touching pyplot's global state.

Views are drawn as the viewer sees them.  When a view's image axes are the part frame's
axes (the usual case for sheet metal), the picture is turned in its plane so that the
axes read as conventionally as possible (values growing to the right and upwards, z up)
and the axes are labelled with the part's own coordinates in the part file's units;
otherwise they are labelled with the view's pixel-frame coordinates.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import O3dGraspError

__all__ = [
    "DPI",
    "EDGE",
    "NO_GRASP",
    "PART",
    "POINT",
    "Display",
    "box_aspect",
    "display_for",
    "draw_outline",
    "draw_plan",
    "gripper_outlines",
    "mask_outlines",
    "new_figure",
    "png_bytes",
    "require_matplotlib",
    "set_title",
    "single_panel",
    "stem",
]

DPI = 110
PART = "#c8d5e3"  # the part in plan views
EDGE = "#44546a"  # its outline
POINT = "#d1495b"
NO_GRASP = "#d9d9d9"  # on the part but no candidate (the pad would collide)


def require_matplotlib() -> None:
    """Raise a one-line :class:`O3dGraspError` with the install command if matplotlib is missing.

    Commands call it before any work, so that a missing matplotlib fails in a moment.
    """
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise O3dGraspError(
            "figures need matplotlib, a dependency of o3dgrasp that is missing here: pip install matplotlib"
        ) from None


def new_figure(width_in: float, height_in: float, *, layout: str | None = "constrained"):
    """A matplotlib ``Figure`` of *width_in* x *height_in* inches, not known to pyplot."""
    require_matplotlib()
    from matplotlib.figure import Figure

    return Figure(figsize=(width_in, height_in), dpi=DPI, layout=layout)


def png_bytes(fig, *, dpi: float | None = None) -> bytes:
    """The figure as PNG bytes that depend on the data only (no "Software" stamp), at
    *dpi* (default the figure's own, :data:`DPI`)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", metadata={"Software": None}, dpi=dpi or "figure")
    return buffer.getvalue()


def stem(path: str) -> str:
    """The part's file name without folder and suffix, for titles."""
    return Path(path).stem


# --------------------------------------------------------------------------------------------
# From a view's pixel frame to the picture
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True, kw_only=True)
class Display:
    """Maps view pixel-frame mm to drawing coordinates (part units): ``d = a @ xy + b``.

    Attributes
    ----------
    a : (2, 2) float64
    b : (2,) float64
    transpose : bool
        The horizontal drawing axis runs along the image's y axis.
    invert_x, invert_y : bool
        The drawing's axes grow to the left / downwards.
    xlabel, ylabel, seen_from : str
    right, up : (3,) float64
        Object-frame directions of the drawing's right and up.
    """

    a: np.ndarray
    b: np.ndarray
    transpose: bool
    invert_x: bool
    invert_y: bool
    xlabel: str
    ylabel: str
    seen_from: str
    right: np.ndarray
    up: np.ndarray

    def points(self, pixel_xy_mm: np.ndarray) -> np.ndarray:
        """(n, 2) pixel-frame (x, y) mm -> (n, 2) drawing coordinates."""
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
        """Limits (with a margin), aspect and labels of *ax* around the (2, 2) *corners*."""
        xs, ys = sorted(corners[:, 0]), sorted(corners[:, 1])
        # A small margin keeps the part's edge (and a pad hanging over it) off the frame.
        margin = 0.03 * max(xs[1] - xs[0], ys[1] - ys[0])
        xs, ys = [xs[0] - margin, xs[1] + margin], [ys[0] - margin, ys[1] + margin]
        ax.set_xlim(xs[::-1] if self.invert_x else xs)
        ax.set_ylim(ys[::-1] if self.invert_y else ys)
        ax.set_aspect("equal")
        ax.set_xlabel(self.xlabel)
        ax.set_ylabel(self.ylabel)


def display_for(view, mm_per_unit: float, units: str) -> Display:
    """How *view* is drawn, in the part file's *units* (*mm_per_unit* mm each)."""
    r, t = view.object_from_pixel[:3, :3], view.object_from_pixel[:3, 3]
    axes = np.argmax(np.abs(r), axis=0)
    aligned = bool(np.all(np.abs(r[axes, np.arange(3)]) > 1 - 1e-9))
    toward = -np.asarray(view.direction)
    if not aligned:
        return Display(
            a=np.eye(2) / mm_per_unit,
            b=np.zeros(2),
            transpose=False,
            invert_x=False,
            invert_y=False,
            xlabel=f"view {view.name}: image x ({units})",
            ylabel=f"view {view.name}: image y ({units})",
            seen_from=f"seen from ({', '.join(f'{c:.2f}' for c in toward)})",
            right=r[:, 0].copy(),
            up=r[:, 1].copy(),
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
    return Display(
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


# --------------------------------------------------------------------------------------------
# Outlines
# --------------------------------------------------------------------------------------------


def mask_outlines(mask: np.ndarray) -> list[np.ndarray]:
    """The boundaries of a mask, holes included, between pixel centres.

    Parameters
    ----------
    mask : (H, W) bool

    Returns
    -------
    list of (m, 2) float64
        Closed lines (first point repeated at the end) of (col, row) pixel indices; each
        vertex lies half-way between a pixel on the mask and one off it, so the line runs
        along the edge of the pixels as ``imshow`` paints them (corners cut diagonally).

    ``cv2.findContours`` traces through pixel centres; tracing on a grid of half the pixel
    size, where the half-way points between a pixel on the mask and its neighbours are on
    too, puts the traced centres on those half-way points.
    """
    import cv2

    m = np.pad(np.asarray(mask, dtype=bool), 1)  # closes the lines along the image's edge
    h, w = m.shape
    fine = np.zeros((2 * h - 1, 2 * w - 1), dtype=np.uint8)
    fine[::2, ::2] = m
    fine[1::2, ::2] = m[:-1] | m[1:]
    fine[::2, 1::2] = m[:, :-1] | m[:, 1:]
    # A pixel corner is on when two of its four pixels are: straight edges stay straight,
    # a lone corner pixel (one of four) is cut diagonally.
    on = m[:-1, :-1].astype(np.uint8) + m[1:, :-1] + m[:-1, 1:] + m[1:, 1:]
    fine[1::2, 1::2] = on >= 2
    contours, _ = cv2.findContours(fine, cv2.RETR_LIST, cv2.CHAIN_APPROX_SIMPLE)
    lines = []
    for contour in contours:
        xy = contour[:, 0, :].astype(np.float64) / 2.0 - 1.0  # fine (x, y) -> (col, row)
        lines.append(np.vstack([xy, xy[:1]]))
    return lines


def draw_outline(ax, display: Display, view, **kwargs) -> None:
    """The part's outline (the boundary of ``view.mask``) in the drawing."""
    px = view.pixel_size_mm
    for line in mask_outlines(view.mask):
        d = display.points((line + 0.5) * px)  # (col, row) -> pixel-frame (x, y) mm
        ax.plot(d[:, 0], d[:, 1], color=EDGE, linewidth=0.8, **kwargs)


def gripper_outlines(gripper, pixel_size_mm: float, angle_deg: float = 0.0) -> list[np.ndarray]:
    """The contact surface's outlines as (m, 2) image offsets (mm) from the TCP, placed the way
    the heatmaps and the pose place it: TCP x at *angle_deg* from the image x axis, and the
    gripper frame mirrored as seen from the viewer (``Gripper.pad_footprints``).

    Pads are drawn exactly (circles as 96-gons, rectangles with their turn); a mesh
    gripper's rasterised footprint is outlined between pixel centres.
    """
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
    k = footprint.shape[0] // 2  # the TCP is the footprint's centre pixel
    return [(line - k) * pixel_size_mm for line in mask_outlines(footprint)]


# --------------------------------------------------------------------------------------------
# Plans, titles, layout
# --------------------------------------------------------------------------------------------


def draw_plan(ax, display: Display, view, *, colour: str = PART) -> None:
    """The part as a flat plan: shaded by height where it is not flat."""
    from matplotlib.colors import ListedColormap

    height = np.where(view.mask, view.height_mm, np.nan).astype(np.float64)
    spread = float(np.nanmax(height) - np.nanmin(height)) if view.mask.any() else 0.0
    if spread > 0.05:
        display.show(ax, height, view, cmap="Blues", vmin=np.nanmin(height) - spread, alpha=0.55)
    else:
        display.show(ax, np.where(view.mask, 1.0, np.nan), view, cmap=ListedColormap([colour]))
    draw_outline(ax, display, view)


def set_title(ax, text: str, sub: str = "") -> None:
    """A left-aligned title, its lines wrapped to the room right of the axes' left edge."""
    import textwrap

    fig = ax.figure
    room_in = fig.get_figwidth() * (1 - ax.get_position().x0) - 0.1
    chars = max(30, int(room_in / 0.085))  # about 0.085 in per character at 11 pt
    lines = [textwrap.fill(t, chars) for t in (text, sub) if t]
    ax.set_title("\n".join(lines), fontsize=11, loc="left")


def box_aspect(view, display: Display) -> float:
    """Height / width of a view's drawing, margins included (as :meth:`Display.frame`)."""
    h, w = view.shape
    px = view.pixel_size_mm
    corners = display.points(np.array([[0.0, 0.0], [w * px, h * px]]))
    span = np.abs(corners[1] - corners[0])
    margin = 0.03 * span.max()
    return float((span[1] + 2 * margin) / (span[0] + 2 * margin))


def single_panel(view, display: Display, *, colorbar: bool, legend: bool):
    """A figure with one view drawing (and a colour bar), laid out by hand in inches.

    The drawing's box has the view's aspect, at most 8 in wide and 7 in tall, so tall
    and long parts both get a picture without empty bands.  Returns the figure, the
    drawing's axes and the colour bar's axes (None without *colorbar*).
    """
    aspect = box_aspect(view, display)
    box_w = 8.0
    box_h = box_w * aspect
    if box_h > 7.0:
        box_w, box_h = 7.0 / aspect, 7.0
    left, top = 0.85, 0.95  # room for a title of up to three lines
    right = 0.3 + (1.2 if colorbar else 0.0)
    bottom = 0.6 + (0.4 if legend else 0.0)
    fig_w = max(left + box_w + right, 7.5)  # room for the title
    fig_h = top + box_h + bottom
    fig = new_figure(fig_w, fig_h, layout=None)
    x0 = left  # the title starts at the box's left edge and needs the width to its right
    ax = fig.add_axes((x0 / fig_w, bottom / fig_h, box_w / fig_w, box_h / fig_h))
    bar = None
    if colorbar:
        bar = fig.add_axes(
            ((x0 + box_w + 0.15) / fig_w, bottom / fig_h, 0.18 / fig_w, box_h / fig_h)
        )
    return fig, ax, bar
