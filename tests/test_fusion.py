"""Eq. 4 fusion over angles (fusion.fuse) against a loop over every pixel and angle."""

from __future__ import annotations

import math

import numpy as np
import pytest

from o3dgrasp import Settings
from o3dgrasp.fusion import angle_maps, fuse, view_spectra
from o3dgrasp.gripper import Gripper, Pad, angle_plan
from o3dgrasp.part import make_part
from o3dgrasp.projection import project_part
from o3dgrasp.testing import shapes

CUPS = tuple(
    Pad("circle", x, y, diameter_mm=7.0) for x, y in [(-8, -5), (8, -5), (-8, 5), (8, 5)]
)


def _reference(views, maps, weights):
    """Per pixel: eq. 4 at every angle from the raw maps, the best candidate angle (the
    first on ties, angle 0 where none), and every map at that angle."""
    w = weights.as_dict()
    peak = {
        "og": max(float((m.H_o[a][m.mask] / m.footprint_pixels[a]).max())
                  for m in maps for a in range(m.angles)),
        "ow": max(float(m.H_o[:, m.mask].max()) / m.valid_pixels for m in maps),
        "cog": max(float(m.H_cog[m.mask].max()) for m in maps),
    }
    out = []
    for view, m in zip(views, maps, strict=True):
        h, w_px = view.shape
        ref = {k: np.zeros((h, w_px)) for k in ("H_c", "H_og", "H_ow", "H_s", "og", "ow", "s")}
        ref["angle"] = np.zeros((h, w_px), int)
        ref["candidates"] = np.zeros((h, w_px), bool)
        for r in range(h):
            for c in range(w_px):
                terms = []
                for a in range(m.angles):
                    og = float(m.H_o[a, r, c]) / m.footprint_pixels[a]
                    ow = float(m.H_o[a, r, c]) / m.valid_pixels
                    rough = float(m.roughness_mm[a, r, c])
                    s = 0.0 if math.isnan(rough) else min(max(1 - rough / m.compliance_mm, 0), 1)
                    cog = float(m.H_cog[r, c]) / peak["cog"]
                    h_c = (w["og"] * og / peak["og"] + w["ow"] * ow / peak["ow"]
                           + w["cog"] * cog + w["s"] * s)
                    can = m.mask[r, c] and not m.collision[a, r, c] and m.H_o[a, r, c] > 0
                    terms.append((h_c, can, og, ow, s))
                cands = [a for a, t in enumerate(terms) if t[1]]
                best = max(cands, key=lambda a: (terms[a][0], -a)) if cands else 0
                h_c, _, og, ow, s = terms[best]
                ref["angle"][r, c], ref["candidates"][r, c] = best, bool(cands)
                for key, value in (("H_c", h_c), ("H_og", og), ("H_ow", ow), ("H_s", s),
                                   ("og", og / peak["og"]), ("ow", ow / peak["ow"]), ("s", s)):
                    ref[key][r, c] = value
        out.append(ref)
    return out


@pytest.mark.parametrize("seed", range(2))
def test_fuse_equals_a_loop_over_every_pixel_and_angle(seed):
    rng = np.random.default_rng(seed)
    ribs = tuple(sorted(rng.choice(np.arange(8.0, 50.0, 6.0), size=2, replace=False)))
    v, t = shapes.ribbed_plate(
        size_xy=(60.0, 36.0),
        rib_height_mm=float(rng.uniform(2.0, 5.0)),
        rib_width_mm=float(rng.uniform(2.0, 5.0)),
        rib_positions_mm=ribs,
    )
    part = make_part(v, t)
    gripper = Gripper("cups", "vacuum", float(rng.uniform(0.5, 2.0)), CUPS)
    settings = Settings(angle_step_deg=45.0, view_axes="world")
    views = [v for v in project_part(part, view_axes="world") if v.name in ("+z", "-z")]
    plan = angle_plan(gripper, pixel_size_mm=1.0, angle_step_deg=45.0)
    assert len(plan.angles_deg) == 4  # 180° symmetric: 0, 45, 90, 135
    maps = [
        angle_maps(part, view, view_spectra(view, [gripper], settings), gripper=gripper,
                   plan=plan, settings=settings)
        for view in views
    ]
    fused = fuse(views, maps, plan=plan, weights=settings.weights)
    for m, f, ref in zip(maps, fused, _reference(views, maps, settings.weights), strict=True):
        np.testing.assert_array_equal(f.angle_index, ref["angle"])
        np.testing.assert_array_equal(f.candidates, ref["candidates"])
        np.testing.assert_array_equal(f.angle_deg, np.float32(plan.angles_deg)[ref["angle"]])
        at = ref["angle"][None]
        for name in ("H_o", "roughness_mm", "collision"):
            stack = getattr(m, name)
            np.testing.assert_array_equal(getattr(f, name), np.take_along_axis(stack, at, 0)[0])
        for name in ("H_c", "H_og", "H_ow", "H_s"):
            np.testing.assert_allclose(getattr(f, name), ref[name], rtol=1e-6, atol=1e-7)
            assert getattr(f, name).dtype == np.float32
        for term in ("og", "ow", "s"):
            np.testing.assert_allclose(f.normalised[term], ref[term], rtol=1e-6, atol=1e-7)
        assert f.H_c[f.candidates].max() > 0 and (f.angle_index[f.candidates] > 0).any()
