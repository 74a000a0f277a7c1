"""The default layout of a recording: the Rerun blueprint it opens on (docs/recording.md)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from ..projection import view_slug
from ._names import NORMALISED_HEATMAPS, RAW_HEATMAPS, entity_path, gripper_keys

if TYPE_CHECKING:
    from ..results import GraspResult

__all__ = ["default_blueprint"]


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

    sel = gripper_keys(rr, result.grippers)[0]
    units = result.part.units

    def p(*parts: str) -> str:
        return entity_path(root, *parts)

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
    top = layout_view(result)
    if top is None:
        layout = left
    else:
        key = view_slug(top)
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


def layout_view(result: GraspResult) -> str | None:
    """The view the default layout shows: +z (the principal top) if kept, else the largest."""
    kept = [v for v in result.views if v.kept]
    if not kept:
        return None
    for v in kept:
        if v.name == "+z":
            return v.name
    return max(kept, key=lambda v: v.valid_pixels).name
