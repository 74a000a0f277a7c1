"""Draw a picture of a recording: what the Rerun viewer's default layout shows, as a PNG.

The native viewer needs a display and a GPU, so this tool draws the same content with
matplotlib instead.  It reads the ``.rrd`` file back (``o3dgrasp.recording.read_recording``),
so everything in the picture comes from the logged arrays, with the colour maps and value
ranges that were logged:

- left: the 3-D scene (part mesh, centre of gravity, view frames, and the selected
  gripper's grasps with their approach arrows and footprints), above the gripper
  selection table;
- right: the selected gripper's heatmaps of the top view, each with a colour bar, and H_c
  with the grid-cell picks, the picks the spacing filter dropped and kept, and the grasps.

Images are drawn the way the viewer draws them: row 0 at the top.

The picture in docs/recording.md (docs/images/recording.png) is made with::

    .venv/bin/o3dgrasp grasp samples/parts/ribbed_plate.stl -g samples/grippers/pad_small.toml \
        -g samples/grippers/pad_large.toml --rrd out/ribbed_plate.rrd
    .venv/bin/python tools/recording_picture.py out/ribbed_plate.rrd docs/images/recording.png
"""

from __future__ import annotations

import argparse
import io
import sys
from pathlib import Path

import numpy as np

from o3dgrasp._files import write_atomic
from o3dgrasp.recording import COLOURS, RAW_HEATMAPS, read_recording

ROOT = Path(__file__).resolve().parents[1]

# Rerun's colour-map enum values -> matplotlib names (rerun.components.Colormap).
_COLORMAPS = {1: "gray", 2: "inferno", 3: "magma", 4: "plasma", 5: "turbo", 6: "viridis"}
_TITLES = {
    "H_c": "H_c combined (eq. 4)",
    "H_o": "H_o overlap [contact pixels]",
    "H_og": "H_og overlap / gripper area",
    "H_ow": "H_ow overlap / workpiece area",
    "H_cog": "H_cog closeness to COG [mm]",
    "roughness_mm": "roughness under b_g [mm]",
    "H_s": "H_s smoothness",
}


def _rgba(packed) -> np.ndarray:
    """Rerun's packed 0xRRGGBBAA colours -> (n, 4) floats in [0, 1]."""
    c = np.atleast_1d(np.asarray(packed, dtype=np.uint64))
    return np.stack([(c >> s) & 0xFF for s in (24, 16, 8, 0)], axis=-1).astype(float) / 255


def _rgb(name: str) -> tuple[float, ...]:
    return tuple(v / 255 for v in COLOURS[name][:3])


def _image(entity) -> tuple[np.ndarray, str, tuple[float, float]]:
    v = entity.values
    data = v["DepthImage:buffer"].astype(float)
    cmap = _COLORMAPS.get(int(v["DepthImage:colormap"][0]), "viridis")
    lo, hi = (float(x) for x in v["DepthImage:depth_range"][0])
    return data, cmap, (lo, hi)


def _heatmap(fig, ax, entity, *, title: str, unit: str = "") -> None:
    data, cmap, (lo, hi) = _image(entity)
    h, w = data.shape
    shown = np.ma.masked_invalid(data)
    im = ax.imshow(shown, cmap=cmap, vmin=lo, vmax=hi, extent=(0, w, h, 0), interpolation="nearest")
    ax.set_title(title, fontsize=9)
    ax.set_xticks([])
    ax.set_yticks([])
    bar = fig.colorbar(im, ax=ax, fraction=0.035, pad=0.02)
    bar.ax.tick_params(labelsize=7)
    if unit:
        bar.set_label(unit, fontsize=7)


def _candidates(ax, entity) -> None:
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    classes = entity.values["SegmentationImage:buffer"]
    context = entity.values["AnnotationContext:context"][0]
    infos = {c["class_id"]: c["class_description"]["info"] for c in context}
    n = max(infos) + 1
    colours = np.ones((n, 4))
    for k, info in infos.items():
        colours[k] = _rgba(info["color"])[0] if info["color"] else (1, 1, 1, 1)
    h, w = classes.shape
    ax.imshow(classes, cmap=ListedColormap(colours), vmin=-0.5, vmax=n - 0.5, extent=(0, w, h, 0))
    ax.set_title("candidates / collisions", fontsize=9)
    ax.set_xticks([])
    ax.set_yticks([])
    handles = [
        Patch(color=colours[k], label=infos[k]["label"]) for k in sorted(infos) if infos[k]["color"]
    ]
    ax.legend(handles=handles, fontsize=7, loc="lower right", framealpha=0.85)


def _picks(ax, data: dict, base: str) -> None:
    grid = data.get(f"{base}/H_c/grid")
    if grid is not None:
        for strip in grid.values["LineStrips2D:strips"]:
            strip = np.asarray(strip)
            ax.plot(strip[:, 0], strip[:, 1], color="white", lw=0.3, alpha=0.35)
    # Every grid cell's best pixel is either dropped by the spacing filter or kept.
    styles = [
        ("dropped", "cell pick, dropped by spacing", {"s": 9, "marker": "x", "linewidths": 0.7}),
        ("kept", "cell pick, kept", {"s": 2.5, "marker": "o"}),
    ]
    for name, label, style in styles:
        e = data.get(f"{base}/H_c/{name}")
        if e is not None and len(e.values["Points2D:positions"]):
            xy = e.values["Points2D:positions"]
            ax.scatter(xy[:, 0], xy[:, 1], color=_rgb(name), label=label, **style)
    e = data.get(f"{base}/H_c/grasps")
    if e is not None and len(e.values["Points2D:positions"]):
        xy, labels = e.values["Points2D:positions"], e.values["Points2D:labels"]
        ranks = np.array([int(t.split()[0][1:]) for t in labels])
        top = np.argsort(ranks)[:5]
        ax.scatter(
            xy[top, 0],
            xy[top, 1],
            s=30,
            facecolors="none",
            edgecolors=_rgb("grasp"),
            linewidths=1.2,
            label="top grasps",
        )
        for i in top:
            ax.annotate(
                labels[i].split()[0],
                xy[i],
                xytext=(4, -4),
                textcoords="offset points",
                color=_rgb("grasp"),
                fontsize=7,
                fontweight="bold",
            )
    ax.legend(fontsize=6, loc="lower right", framealpha=0.85, markerscale=1.5)


def _scene(ax, data: dict, *, gripper: str, units: str) -> None:
    from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection

    mesh = data["/world/part"].values
    tri = mesh["Mesh3D:vertex_positions"].reshape(-1, 3, 3)
    normal = mesh["Mesh3D:vertex_normals"].reshape(-1, 3, 3)[:, 0]
    light = np.array([0.3, -0.4, 0.85])
    shade = 0.55 + 0.45 * np.abs(normal @ (light / np.linalg.norm(light)))
    base = _rgba(mesh["Mesh3D:albedo_factor"])[0, :3]
    faces = np.clip(base[None, :] * shade[:, None], 0, 1)
    ax.add_collection3d(Poly3DCollection(tri, facecolors=faces, edgecolors="none", alpha=0.6))

    for path, e in data.items():
        if path.startswith("/world/views/") and path.endswith("/image"):
            frame = data[path.rsplit("/", 1)[0]].values
            rot, t = frame["Transform3D:mat3x3"][0], frame["Transform3D:translation"][0]
            strip = np.asarray(e.values["LineStrips3D:strips"][0]) @ rot.T + t
            kept = "kept" in e.values["LineStrips3D:labels"][0]
            ax.plot(*strip.T, color=_rgb("view_kept" if kept else "view_discarded"), lw=1.2)

    cog = data["/world/part/cog"].values["Points3D:positions"][0]
    ax.scatter(*cog, color=_rgb("cog"), s=60, depthshade=False, zorder=10)
    ax.text(*cog, "  COG", color=_rgb("cog"), fontsize=8, zorder=11)

    g = f"/world/grippers/{gripper}/grasps"
    pts = data[g].values
    pos, colours = pts["Points3D:positions"], _rgba(pts["Points3D:colors"])
    ax.scatter(*pos.T, c=colours[:, :3], s=4, depthshade=False)
    top = min(10, len(pos))
    app = data[f"{g}/approach"].values
    o, v = app["Arrows3D:origins"][:top], app["Arrows3D:vectors"][:top]
    ax.quiver(*o.T, *v.T, color=_rgb("approach"), lw=1.5, arrow_length_ratio=0.25)
    # Footprints are drawn for the best grasps only (the recording's detailed ones),
    # outline by outline, each for every detailed pose.
    detailed = len(app["Arrows3D:vectors"])
    strips = data[f"{g}/footprint"].values["LineStrips3D:strips"]
    per_grasp = len(strips) // max(detailed, 1)
    chosen = (
        [np.asarray(s) for i, s in enumerate(strips) if i % detailed < top] if per_grasp else []
    )
    ax.add_collection3d(Line3DCollection(chosen, colors=[_rgb("footprint")], linewidths=1.0))
    if len(pos):
        ax.text(*pos[0], "  #1", color="black", fontsize=8, fontweight="bold", zorder=12)

    from matplotlib.lines import Line2D

    handles = [
        Line2D([], [], ls="", marker="o", color=_rgb("cog"), label="centre of gravity"),
        Line2D([], [], ls="", marker="o", color=_rgb("grasp_high"), label="grasp (gold = best)"),
        Line2D([], [], color=_rgb("approach"), label="approach"),
        Line2D([], [], color=_rgb("footprint"), label="footprint b_g at the pose"),
        Line2D([], [], color=_rgb("view_kept"), label="kept view frame"),
    ]
    ax.legend(handles=handles, fontsize=7, loc="upper left", framealpha=0.85)

    lo = tri.reshape(-1, 3).min(axis=0)
    hi = tri.reshape(-1, 3).max(axis=0)
    span = hi - lo
    pad = 0.08 * span.max()
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_zlim(lo[2] - pad, hi[2] + pad)
    ax.set_box_aspect(
        (span[0] + 2 * pad, span[1] + 2 * pad, max(span[2] + 2 * pad, 0.25 * span.max()))
    )
    for axis, name in zip((ax.xaxis, ax.yaxis, ax.zaxis), "xyz", strict=True):
        axis.set_label_text(f"{name} [{units}]", fontsize=8)
    ax.zaxis.labelpad = -2  # keeps the label off the neighbouring panel
    ax.tick_params(labelsize=7)
    ax.view_init(elev=38, azim=-62)


def draw(rrd: Path, out: Path, *, dpi: int = 100) -> Path:
    """Draw the picture of recording *rrd* into the PNG *out*; return *out*."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from PIL import Image

    data = read_recording(rrd)
    selection = data["/selection"].values
    gripper = selection["selected_gripper"][0]
    run = data["/run"].values
    units = run["units"][0] if "units" in run else "mm"
    views = sorted(
        p.split("/")[4]
        for p in data
        if p.startswith(f"/grippers/{gripper}/views/") and p.endswith("/H_c")
    )
    view = "z_pos" if "z_pos" in views else views[0]
    view_name = ("+" if view.endswith("pos") else "-") + view[0]
    base = f"/grippers/{gripper}/views/{view}"

    fig = plt.figure(figsize=(16, 9.2), dpi=dpi)
    outer = fig.add_gridspec(
        1, 2, width_ratios=[1.0, 1.55], wspace=0.06, left=0.01, right=0.965, top=0.93, bottom=0.03
    )
    left = outer[0].subgridspec(2, 1, height_ratios=[4, 1], hspace=0.02)
    ax3 = fig.add_subplot(left[0], projection="3d")
    _scene(ax3, data, gripper=gripper, units=units)
    ax3.set_title(
        f"3-D scene: grasps of {gripper}, top 10 with approach and footprint", fontsize=10
    )

    axt = fig.add_subplot(left[1])
    axt.axis("off")
    names = selection["grippers"]
    scores = selection["selection_scores"]
    rows = [
        [("* " if n == gripper else "") + n, f"{s:.4f}"] for n, s in zip(names, scores, strict=True)
    ]
    table = axt.table(
        cellText=rows,
        colLabels=["gripper", "selection score (max w_og H_og + w_ow H_ow)"],
        loc="center",
        cellLoc="left",
        colWidths=[0.3, 0.6],
    )
    table.auto_set_font_size(False)
    table.set_fontsize(9)
    table.scale(1, 1.4)
    part = run["part"][0] if "part" in run else ""
    axt.set_title(f"Gripper selection on {Path(part).name}: {gripper} wins", fontsize=10)

    right = outer[1].subgridspec(3, 3, hspace=0.22, wspace=0.12)
    panels = ["H_c", *RAW_HEATMAPS, "candidates", "height"]
    for i, name in enumerate(panels):
        ax = fig.add_subplot(right[i // 3, i % 3])
        if name == "candidates":
            _candidates(ax, data[f"{base}/candidates"])
        elif name == "height":
            _heatmap(fig, ax, data[f"/views/{view}/height"], title="height image [mm]", unit="mm")
        else:
            _heatmap(fig, ax, data[f"{base}/{name}"], title=_TITLES[name])
            if name == "H_c":
                _picks(ax, data, base)
                ax.set_title("H_c, grid cells, picks; circles: 5 best grasps here", fontsize=9)
    fig.suptitle(
        f"o3dgrasp recording {rrd.name}: selected gripper {gripper}, view {view_name} "
        "(drawn from the logged arrays; row 0 at the top, as in the viewer)",
        fontsize=12,
        y=0.995,
    )
    drawn = io.BytesIO()
    fig.savefig(drawn, dpi=dpi, format="png")
    plt.close(fig)
    png = io.BytesIO()
    Image.open(drawn).convert("RGB").save(png, format="png", optimize=True)  # no alpha: smaller
    out.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(out, png.getvalue(), inputs=[rrd])
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("rrd", type=Path, help="a recording written by o3dgrasp grasp --rrd")
    parser.add_argument(
        "out",
        type=Path,
        nargs="?",
        default=ROOT / "docs/images/recording.png",
        help="PNG to write (default docs/images/recording.png)",
    )
    parser.add_argument("--dpi", type=int, default=100)
    args = parser.parse_args(argv)
    path = draw(args.rrd, args.out, dpi=args.dpi)
    print(f"wrote {path} ({path.stat().st_size // 1024} KB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
