"""The Markdown documents of a recording: a view's status, a gripper's summary, the
gripper selection and the run (versions, inputs, settings, timings).

Pure text from a result; :mod:`.scene` logs them as ``TextDocument``s.
"""

from __future__ import annotations

import platform
from typing import TYPE_CHECKING

import numpy as np

from ..settings import describe
from ._arrays import max_finite, raw_ranges
from ._names import NORMALISED_HEATMAPS, RAW_HEATMAPS, STEPS

if TYPE_CHECKING:
    from ..projection import View
    from ..results import GraspResult, GripperResult

# What each raw heatmap means, for the gripper summary.
_MEANING = {
    "H_o": "overlap: contact pixels on the part",
    "H_og": "overlap / gripper contact area",
    "H_ow": "overlap / workpiece area of the view",
    "H_cog": "closeness to the centre of gravity, D_max - d (mm)",
    "roughness_mm": "RMS plane residual (or mean height difference) under b_g, mm",
    "H_s": "smoothness, clip(1 - roughness / compliance, 0, 1)",
}


def _number(x: float) -> str:
    return f"{round(x, 9) + 0.0:.4g}"  # + 0.0: no "-0"


def view_status(v: View) -> str:
    """A view's size, direction and frame, and whether it was kept (and if not, why)."""
    state = "kept" if v.kept else f"discarded: {v.reason}"
    rows = "\n".join(
        "| " + " | ".join(_number(x) for x in row) + " |" for row in v.object_from_pixel
    )
    return (
        f"# View {v.name}: {state}\n\n"
        f"- image: {v.shape[0]} rows x {v.shape[1]} cols at {v.pixel_size_mm:g} mm/pixel; "
        f"{v.valid_pixels} valid pixels (mask b_w)\n"
        f"- ray direction (object frame): ({', '.join(_number(x) for x in v.direction)})\n"
        "- `height`: DepthImage in mm (meter = 1000: the viewer shows metres), "
        "above the part's lowest point along the view axis; NaN off the part\n"
        "- `normals`: face normal n as RGB = (n + 1) / 2, object frame, facing the viewer\n\n"
        "object_from_pixel (mm; pixel (r, c) at height h is ((c + 0.5) px, (r + 0.5) px, h)):\n\n"
        "| | | | |\n|---|---|---|---|\n" + rows + "\n"
    )


def gripper_summary(r: GripperResult) -> str:
    """A gripper's kind, footprint and score, and each heatmap's meaning and colour range."""
    g = r.gripper
    ranges = raw_ranges(r)
    top_h_c = max_finite([m.H_c for m in r.heatmaps])
    lines = [
        f"# Gripper {g.name}",
        "",
        f"- kind: {g.kind.name}; compliance {g.compliance_mm:g} mm; file `{g.path}`",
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
    for name in RAW_HEATMAPS:
        lo, hi = ranges[name]
        lines.append(f"| `{name}` | {_MEANING[name]} | {lo:.4g} .. {hi:.4g} |")
    for name in NORMALISED_HEATMAPS:
        lines.append(
            f"| `normalised/{name}` | {name} / its max over the part (H_s: itself) | 0 .. 1 |"
        )
    lines.append(f"| `H_c` | combined heatmap (eq. 4) | 0 .. {top_h_c:.4g} |")
    lines.append("| `candidates` | 1 candidate, 2 collision, 0 off the part | classes |")
    return "\n".join(lines) + "\n"


def selection_document(result: GraspResult) -> str:
    """Every gripper's selection score, best first, the winner marked."""
    w = result.settings.weights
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
            f"| {i} | {r.gripper.name}{mark} | {r.gripper.kind.name} | {r.selection_score:.4f} "
            f"| {len(r.grasps)} | {best} | {r.note or ''} |"
        )
    return "\n".join(lines) + "\n"


def _setting(value) -> str:
    """A setting's value as the table shows it: numbers with %g, None as in JSON."""
    if value is None:
        return "null"
    if isinstance(value, bool | str):
        return str(value)
    if isinstance(value, int | float):
        return f"{value:g}"
    if isinstance(value, dict):
        return ", ".join(f"{k}={_setting(v)}" for k, v in value.items())
    if isinstance(value, list | tuple):
        return " x ".join(_setting(v) for v in value)
    return str(value)


def run_document(result: GraspResult, *, rerun_version: str, recording_s: float) -> str:
    """Versions, inputs, settings (as the JSON's ``settings``), timings and the steps."""
    from .. import __version__

    part = result.part
    scale = 1.0 / part.mm_per_unit
    cog = ", ".join(f"{x * scale:.6g}" for x in part.center_of_gravity_mm)
    lines = [
        "# o3dgrasp run",
        "",
        f"o3dgrasp {__version__}, rerun-sdk {rerun_version}, Python {platform.python_version()}",
        "",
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
        "## Settings (the JSON output's `settings`)",
        "",
        "| setting | value |",
        "|---|---|",
    ]
    lines += [f"| {k} | {_setting(v)} |" for k, v in describe(result.settings).items()]
    lines += [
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
    return "\n".join(lines) + "\n"
