"""Contact-true overlap H_o: the fast path (FFT, corrected near steps) against a loop."""

from __future__ import annotations

import numpy as np
import pytest

from o3dgrasp import Settings
from o3dgrasp import heatmaps as hm
from o3dgrasp.fusion import angle_maps
from o3dgrasp.gripper import Gripper, Pad, angle_plan
from o3dgrasp.part import make_part
from o3dgrasp.projection import project_part
from o3dgrasp.testing import shapes


def _brute_force_contact(view, footprint, compliance_mm):
    """At every pixel: footprint pixels on material within the compliance of its height."""
    k = footprint.shape[0] // 2
    h, w = view.shape
    out = np.zeros((h, w))
    di, dj = np.nonzero(footprint)
    for r in range(h):
        for c in range(w):
            if not view.mask[r, c]:
                continue
            rr, cc = r + di - k, c + dj - k
            inside = (rr >= 0) & (rr < h) & (cc >= 0) & (cc < w)
            rr, cc = rr[inside], cc[inside]
            near = np.abs(view.height_mm[rr, cc] - view.height_mm[r, c]) <= compliance_mm
            out[r, c] = np.count_nonzero(view.mask[rr, cc] & near)
    return out


@pytest.mark.parametrize("max_bands", [8, 0])  # height bands by FFT, or the direct gather
@pytest.mark.parametrize("seed", range(4))
def test_contact_overlap_equals_a_loop_over_every_pixel_on_random_stepped_parts(
    seed, max_bands, monkeypatch
):
    import o3dgrasp.fusion

    monkeypatch.setattr(o3dgrasp.fusion, "_MAX_BANDS", max_bands)
    rng = np.random.default_rng(seed)
    ribs = tuple(sorted(rng.choice(np.arange(10.0, 70.0, 7.0), size=3, replace=False)))
    v, t = shapes.ribbed_plate(
        size_xy=(80.0, 50.0),
        rib_height_mm=float(rng.uniform(3.0, 6.0)),  # above the compliance
        rib_width_mm=float(rng.uniform(2.0, 6.0)),
        rib_positions_mm=ribs,
    )
    part = make_part(v, t)
    compliance = float(rng.uniform(0.5, 2.5))
    gripper = Gripper(
        "pad", "vacuum", compliance, (Pad("rect", 0, 0, width_mm=9.0, height_mm=5.0, angle_deg=17),)
    )
    settings = Settings(angle_step_deg=360.0, view_axes="world")
    view = next(v for v in project_part(part, view_axes="world") if v.name == "+z")
    plan = angle_plan(gripper, pixel_size_mm=1.0, angle_step_deg=360.0)
    spectra = hm.part_spectra(view.mask, view.height_mm, max_kernel_shape=plan.footprints.shape[1:])
    maps = angle_maps(part, view, spectra, gripper=gripper, plan=plan, settings=settings)
    expected = _brute_force_contact(view, plan.footprints[0], compliance)
    on = view.mask
    np.testing.assert_array_equal(maps.H_o[0][on], expected[on])
    # and the paper's overlap counts material at any height
    paper = angle_maps(
        part, view, spectra, gripper=gripper, plan=plan,
        settings=Settings(angle_step_deg=360.0, view_axes="world", overlap_mode="paper"),
    )
    assert (paper.H_o[0][on] >= expected[on]).all() and (paper.H_o[0][on] > expected[on]).any()
