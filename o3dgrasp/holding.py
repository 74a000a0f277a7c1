"""Holding force of a grasp against the part's weight (beyond the paper).

Model: a vacuum gripper holds with its vacuum level times the contact area over material
of its (switched-on) pads; a magnet with its rated holding pressure times that area.  The
part's weight, with the robot's acceleration on top, must be at most the holding force
divided by the safety factor.  Not modelled (yet): the peel moment of a centre of gravity
away from the TCP, leakage through partly covered pads, and friction for shear loads.
"""

from __future__ import annotations

import numpy as np

from .errors import InvalidInputError
from .gripper import Gripper
from .part import Part

__all__ = ["GRAVITY_M_S2", "holding_force_n", "part_mass_kg", "safety_factor"]

GRAVITY_M_S2 = 9.80665


def part_mass_kg(part: Part, *, density_g_cm3: float, mass_kg: float | None = None) -> float:
    """The part's mass: *mass_kg* if given, else its closed volume times *density_g_cm3*.

    Raises
    ------
    InvalidInputError
        An open mesh (no volume) and no mass given.
    """
    if mass_kg is not None:
        return float(mass_kg)
    if part.volume_mm3 is None:
        raise InvalidInputError(
            f"{part.path}: the mesh is not closed, so its volume and mass are unknown; "
            "give the part's mass (--mass KG) for the holding force"
        )
    return part.volume_mm3 * 1e-3 * density_g_cm3 * 1e-3  # mm3 -> cm3, g -> kg


def holding_force_n(gripper: Gripper, contact_area_mm2: np.ndarray) -> np.ndarray:
    """Holding force (N) for the given contact areas over material of the working pads."""
    area = np.asarray(contact_area_mm2, dtype=np.float64)
    if gripper.kind == "magnetic":
        if gripper.holding_n_per_cm2 is None:
            raise InvalidInputError(f"{gripper.path}: magnetic gripper without `holding_n_per_cm2`")
        return gripper.holding_n_per_cm2 * area / 100.0  # mm2 -> cm2
    return gripper.vacuum_kpa * 1e3 * area * 1e-6  # kPa -> Pa, mm2 -> m2


def safety_factor(force_n: np.ndarray, weight_n: float, *, accel_m_s2: float) -> np.ndarray:
    """force / (weight x (1 + accel / g)); infinite for a weightless part."""
    load = weight_n * (1.0 + accel_m_s2 / GRAVITY_M_S2)
    with np.errstate(divide="ignore"):
        return (
            np.asarray(force_n, dtype=np.float64) / load
            if load > 0
            else np.full_like(force_n, np.inf)
        )
