"""Settings reject what the pipeline cannot use, with a one-line message naming the field."""

from __future__ import annotations

import math

import numpy as np
import pytest

from o3dgrasp import Settings
from o3dgrasp.errors import InvalidInputError


@pytest.mark.parametrize(
    ("field", "value", "words"),
    [
        ("pixel_size_mm", 0, "`pixel_size_mm` must be finite and > 0"),
        ("pixel_size_mm", math.inf, "`pixel_size_mm` must be finite and > 0"),
        ("grid_mm", (10, -1), "`grid_mm` must be finite and > 0"),
        ("pick_tolerance", 1.5, "`pick_tolerance` must be finite and >= 0 and <= 1"),
        ("pick_tolerance", True, "`pick_tolerance` must be a number"),
        ("angle_step_deg", 0, "`angle_step_deg` must be finite and >= 0.5 and <= 360"),
        ("angle_step_deg", 0.4, "`angle_step_deg` must be finite and >= 0.5 and <= 360"),
        ("angle_step_deg", 361, "`angle_step_deg` must be finite and >= 0.5 and <= 360"),
        ("density_g_cm3", -7.85, "`density_g_cm3` must be finite and > 0"),
        ("density_g_cm3", "7.85", "`density_g_cm3` must be a number"),
        ("mass_kg", 0, "`mass_kg` must be finite and > 0"),
        ("accel_m_s2", math.nan, "`accel_m_s2` must be finite and >= 0"),
        ("accel_m_s2", -9.81, "`accel_m_s2` must be finite and >= 0"),
        ("min_safety", -1, "`min_safety` must be finite and >= 0"),
    ],
)
def test_bad_values_are_refused_by_name(field, value, words):
    with pytest.raises(InvalidInputError, match=words.replace("[", r"\[").replace("(", r"\(")):
        Settings(**{field: value})


def test_numpy_scalars_are_numbers_and_come_out_as_floats():
    s = Settings(
        pixel_size_mm=np.float32(0.5),
        angle_step_deg=np.int64(15),
        mass_kg=np.float64(0.2),
        accel_m_s2=np.int32(0),
        min_safety=1,
    )
    values = (s.pixel_size_mm, s.angle_step_deg, s.mass_kg, s.accel_m_s2, s.min_safety)
    assert all(type(v) is float for v in values)
    assert (s.pixel_size_mm, s.angle_step_deg, s.mass_kg) == (0.5, 15.0, 0.2)


def test_optional_values_may_be_left_out():
    s = Settings(angle_step_deg=None, mass_kg=None, max_grasps=None, pick_tolerance=0)
    assert s.angle_step_deg is None and s.mass_kg is None and s.pick_tolerance == 0.0
