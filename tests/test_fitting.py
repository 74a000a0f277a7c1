"""fit-weights: recovering known weights, never worse than the start, leave one part out."""

from __future__ import annotations

import numpy as np
import pytest

from o3dgrasp import Settings, Weights, generate_grasps, lab
from o3dgrasp.errors import InvalidInputError
from o3dgrasp.lab import fitting
from o3dgrasp.part import make_part
from o3dgrasp.results import TERMS
from o3dgrasp.testing import shapes

from .conftest import circle_gripper

TRUE = Weights(og=1.8, ow=0.01, cog=0.4, s=2.5)


@pytest.fixture(scope="module")
def measured_parts():
    """Three parts whose heatmaps differ: shallow ribs (smoothness varies), holes, wide ribs.

    Ribs lower than the pad's compliance never collide, so every grid point is a candidate.
    """
    parts = [
        shapes.ribbed_plate(
            size_xy=(120, 90), rib_height_mm=0.6, rib_width_mm=6, rib_positions_mm=(30, 65, 95)
        ),
        shapes.plate_with_holes((120, 80), holes=((30, 30, 20), (80, 50, 14))),
        shapes.ribbed_plate(
            size_xy=(100, 100), rib_height_mm=0.8, rib_width_mm=10, rib_positions_mm=(20, 70)
        ),
    ]
    out = []
    for k, mesh in enumerate(parts):
        part = make_part(*mesh, path=f"part{k}.stl")
        result = generate_grasps(part, circle_gripper(16.0), Settings())
        view = lab.find_view(result, "+z")
        grid = lab.grid_points(
            view, spacing_mm=8.0, extent_mm=lab.part_extent_mm(view, part.vertices_mm)
        )
        out.append((result, view, grid))
    return out


def _pressure_map(result, weights: Weights, *, offset=100.0, scale=200.0):
    """A synthetic pressure map: a known linear function of H_c with *weights*, on the +z grid."""
    maps = result.grippers[0].heatmaps_of("+z")
    return offset + scale * sum(getattr(weights, k) * maps.normalised[k] for k in TERMS)


def _sets(measured_parts, weights: Weights, *, noise: float, seed: int = 5):
    rng = np.random.default_rng(seed)
    sets = []
    for k, (result, view, grid) in enumerate(measured_parts):
        pressure_map = _pressure_map(result, weights)
        pressure = lab.bilinear(pressure_map, grid.pixel_xy_mm, pixel_size_mm=view.pixel_size_mm)
        pressure = pressure + rng.normal(0.0, noise, len(pressure))
        maps = result.grippers[0].heatmaps_of("+z")
        features = np.stack(
            [lab.bilinear(maps.normalised[c], grid.pixel_xy_mm, pixel_size_mm=1.0) for c in TERMS],
            axis=1,
        )
        sets.append(fitting.FitSet(f"part{k}", features, pressure))
    return sets


def test_fit_set_samples_the_normalised_maps_in_the_order_of_the_terms(measured_parts, tmp_path):
    result, _, grid = measured_parts[1]
    lines = lab.grid_csv(grid).splitlines()
    lines[0] += ",p1"
    lines[1:] = [f"{row},{100 + k}" for k, row in enumerate(lines[1:])]
    f = tmp_path / "m.csv"
    f.write_text("\n".join(lines) + "\n")
    s = fitting.fit_set(result, lab.read_measurements(f))
    maps = result.grippers[0].heatmaps_of("+z")
    expected = np.stack(
        [lab.bilinear(maps.normalised[t], grid.pixel_xy_mm, pixel_size_mm=1.0) for t in TERMS],
        axis=1,
    )
    assert s.name == "part1/pad16" and TERMS == ("og", "ow", "cog", "s")
    np.testing.assert_allclose(s.features, expected, atol=1e-4)  # the CSV rounds to 0.1 µm
    np.testing.assert_allclose(s.pressure, 100 + np.arange(len(grid)))
    with pytest.raises(InvalidInputError, match=r"view \+x was discarded"):
        fitting.fit_set(result, lab.read_measurements(f), view="+x")


def test_fit_recovers_the_weights_that_made_the_pressure(measured_parts):
    fit = fitting.fit_weights(_sets(measured_parts, TRUE, noise=1.0))
    assert fit.improved and fit.fitted == ("cog", "s") and fit.grid_mean_r.shape == (21, 21)
    assert fit.weights.og == TRUE.og and fit.weights.ow == TRUE.ow  # held
    assert fit.weights.cog == pytest.approx(TRUE.cog, abs=0.05)
    assert fit.weights.s == pytest.approx(TRUE.s, abs=0.15)
    assert fit.mean_r_fitted > 0.999 > fit.mean_r_start
    assert fit.gain == pytest.approx(fit.mean_r_fitted - fit.mean_r_start)
    # Left out, each part is still predicted by the other two: no over-fit here.
    assert len(fit.left_out_weights) == 3
    assert (fit.r_left_out > 0.999).all()
    for w in fit.left_out_weights:
        assert w.cog == pytest.approx(TRUE.cog, abs=0.1) and w.s == pytest.approx(TRUE.s, abs=0.3)


def test_the_scale_of_the_weights_does_not_matter(measured_parts):
    sets = _sets(measured_parts, TRUE, noise=1.0)
    scaled = Weights(og=3.6, ow=0.02, cog=3.0, s=1.0)  # same og:ow, other start
    a = fitting.fit_weights(sets, leave_one_out=False)
    b = fitting.fit_weights(sets, start=scaled, leave_one_out=False)
    # b's weights are twice a's (og is held at 3.6 instead of 1.8).
    assert b.weights.cog / b.weights.og == pytest.approx(a.weights.cog / a.weights.og, abs=0.02)
    assert b.weights.s / b.weights.og == pytest.approx(a.weights.s / a.weights.og, abs=0.05)


def test_correlations_match_numpy(measured_parts, rng):
    sets = _sets(measured_parts, TRUE, noise=5.0)
    w = rng.uniform(0, 3, size=(6, 4))
    ours = fitting.correlations(sets, w)
    for g in range(len(w)):
        for k, s in enumerate(sets):
            assert ours[g, k] == pytest.approx(np.corrcoef(s.features @ w[g], s.pressure)[0, 1])


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_never_worse_than_the_start_weights(measured_parts, seed):
    """Pressure unrelated to the heatmaps: whatever the fit finds, it is no worse."""
    rng = np.random.default_rng(seed)
    sets = [
        fitting.FitSet(s.name, s.features, rng.normal(300, 50, len(s.pressure)))
        for s in _sets(measured_parts, TRUE, noise=1.0)
    ]
    fit = fitting.fit_weights(sets, leave_one_out=False)
    start_r = fitting.correlations(sets, [[1.8, 0.01, 1.5, 0.5]]).mean()
    assert fit.mean_r_start == pytest.approx(start_r)
    assert fit.mean_r_fitted >= fit.mean_r_start
    assert fit.improved == (fit.weights != fit.start)


def test_pressure_made_with_the_start_weights_keeps_them(measured_parts):
    fit = fitting.fit_weights(_sets(measured_parts, Weights(), noise=0.0), leave_one_out=False)
    assert not fit.improved and fit.weights == Weights()
    assert fit.mean_r_fitted == pytest.approx(1.0)


def test_a_failing_optimiser_falls_back_to_the_start(measured_parts, monkeypatch):
    import scipy.optimize

    class Bad:
        x = np.array([0.0, 0.0])

    sets = _sets(measured_parts, Weights(), noise=1.0)
    monkeypatch.setattr(scipy.optimize, "minimize", lambda *a, **k: Bad())
    monkeypatch.setattr(fitting, "_GRID", 2)  # the grid holds only the corners
    fit = fitting.fit_weights(sets, leave_one_out=False)
    assert fit.mean_r_fitted >= fit.mean_r_start


def test_held_and_inert_weights_keep_their_start_values(measured_parts):
    sets = _sets(measured_parts, TRUE, noise=1.0)
    only_s = fitting.fit_weights(sets, fit=["s"], leave_one_out=False)
    assert only_s.fitted == ("s",) and only_s.weights.cog == 1.5 and only_s.grid_mean_r.ndim == 1
    assert only_s.mean_r_fitted >= only_s.mean_r_start
    # On the holed plate alone H_s is the same everywhere: w_s cannot matter there.
    flat = fitting.fit_weights(sets[1:2], leave_one_out=False)
    assert flat.fitted == ("cog",) and flat.inert == ("s",) and flat.weights.s == 0.5
    with pytest.raises(InvalidInputError, match="only cog and s can be fitted, not og"):
        fitting.fit_weights(sets, fit=["og", "s"])


def test_bad_fit_inputs():
    good = np.ones((5, 4)) * np.arange(5)[:, None]
    with pytest.raises(InvalidInputError, match="same at every point"):
        fitting.FitSet("a", good, np.full(5, 3.0))
    with pytest.raises(InvalidInputError, match=r"must be \(n, 4\)"):
        fitting.FitSet("a", np.ones((5, 3)), np.arange(5.0))
    with pytest.raises(InvalidInputError, match="at least 3 points"):
        fitting.FitSet("a", good[:2], np.arange(2.0))
    with pytest.raises(InvalidInputError, match="at least one"):
        fitting.fit_weights([])
    s = fitting.FitSet("a", good + np.arange(4), np.arange(5.0))
    with pytest.raises(InvalidInputError, match="og \\+ ow > 0"):
        fitting.fit_weights([s], start=Weights(og=0, ow=0, cog=1, s=1))
    with pytest.raises(InvalidInputError, match="max_weight"):
        fitting.fit_weights([s], max_weight=0)
    one = fitting.fit_weights([s])
    assert np.isnan(one.r_left_out).all() and np.isnan(one.mean_r_left_out)
