"""Gripper kinds: how a gripper's pads hold a part (docs/method.md, "Holding").

A kind owns its keys of the gripper TOML and their checks, whether and how a pad seals,
and a pad's force.  :data:`KINDS` is the registry, by name, and the only list of kinds:
the TOML's ``kind`` and the JSON's ``kind`` are these names.  A new kind is a subclass of
:class:`Kind` registered with :func:`register_kind`; the pipeline, ``pick`` and every
output then use it without a change.

- ``vacuum`` (:class:`Vacuum`): a pad seals when its open (uncovered) fraction is at
  most ``max_open_fraction`` and, for a rigid cup (``seal = "rim"``), its whole rim is in
  contact; a sealed pad pulls vacuum x contact area x (1 - open_derating x open fraction).
- ``magnetic`` (:class:`Magnetic`): no seal; a pad pulls its rated holding pressure x
  contact area (the rating assumes full contact on steel thick enough for the flux).
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from .. import _checks
from ..errors import InvalidInputError

__all__ = [
    "ATMOSPHERE_KPA",
    "DEFAULT_RIM_WIDTH_MM",
    "KINDS",
    "SEALS",
    "Kind",
    "Magnetic",
    "Vacuum",
    "kind_named",
    "register_kind",
]

#: The atmosphere's pressure at sea level: no vacuum pulls harder.
ATMOSPHERE_KPA = 101.325
#: How a vacuum pad seals: a rigid cup along its rim, a form-flexible or foam pad with an
#: open (uncovered) fraction up to its ``max_open_fraction``.
SEALS = ("rim", "foam")
#: Default rim width of a rigid cup, mm: the lip that must lie on material.
DEFAULT_RIM_WIDTH_MM = 2.0


class Kind:
    """How the pads of a gripper hold.  Subclass it and :func:`register_kind` an instance.

    Its methods take the :class:`~o3dgrasp.gripper.Gripper` whose pads they judge (not
    annotated: the gripper module imports this one).

    Attributes
    ----------
    name : str
        The ``kind`` of the gripper TOML and of the JSON.
    keys : tuple of str
        The gripper TOML keys this kind owns; another kind's gripper may not give them.
    sets : str
        What a gripper of this kind sets, for messages (``"`vacuum_kpa`"``).
    """

    name: ClassVar[str]
    keys: ClassVar[tuple[str, ...]] = ()
    sets: ClassVar[str] = ""

    def read(self, data: dict, *, path: str) -> dict:
        """The :class:`~o3dgrasp.gripper.Gripper` fields from this kind's keys of *data*,
        checked (a registered kind keeps its values in ``{"kind_options": {...}}``)."""
        return {}

    def check(self, gripper, data: dict) -> None:
        """Refuse what the values *data* gave this kind cannot do with the gripper's pads
        (nothing, by default)."""

    def force_n(self, gripper, area_mm2: np.ndarray) -> np.ndarray:
        """The force (N) of pads with *area_mm2* in full contact and working."""
        raise NotImplementedError

    def pad_holding(
        self,
        gripper,
        *,
        area_mm2: np.ndarray,
        open_fraction: np.ndarray,
        rim_whole: np.ndarray,
    ) -> tuple[np.ndarray | None, np.ndarray]:
        """(sealed, force) of n grasps' P pads, each (n, P).

        *area_mm2* is each pad's area in contact, *open_fraction* the share of it that is
        not, *rim_whole* whether its whole rim is.  ``sealed`` is None for a kind that
        does not seal (a pad in contact then holds); ``force`` is in N, 0 where a pad does
        not hold.  By default: no seal, :meth:`force_n` of the contact area.
        """
        return None, self.force_n(gripper, area_mm2)

    def __str__(self) -> str:
        return self.name

    def __repr__(self) -> str:
        return f"<gripper kind {self.name!r}>"


class Vacuum(Kind):
    """Suction cups and foam pads: they hold when they seal."""

    name = "vacuum"
    keys = ("vacuum_kpa", "seal", "rim_width", "max_open_fraction", "open_derating")
    sets = "`vacuum_kpa`"

    def read(self, data: dict, *, path: str) -> dict:
        return {
            "seal": _checks.choice("seal", data.get("seal", "rim"), SEALS, where=path),
            "rim_width_mm": _checks.length(
                "rim_width", data.get("rim_width", DEFAULT_RIM_WIDTH_MM), where=path
            ),
            "max_open_fraction": _checks.number(
                "max_open_fraction",
                data.get("max_open_fraction", 0.0),
                low=0.0,
                high=0.99,
                where=path,
            ),
            "open_derating": _checks.number(
                "open_derating", data.get("open_derating", 1.0), low=0.0, high=1.0, where=path
            ),
            # a vacuum pulls at most the atmosphere's pressure (101.325 kPa at sea level)
            "vacuum_kpa": _checks.number(
                "vacuum_kpa",
                data.get("vacuum_kpa", 60.0),
                low=0.0,
                low_open=True,
                high=ATMOSPHERE_KPA,
                where=path,
            ),
        }

    def check(self, gripper, data: dict) -> None:
        """A cup's given ``rim_width`` must be narrower than each pad's radius (half its
        smaller side)."""
        if gripper.seal != "rim" or "rim_width" not in data:
            return
        for i, pad in enumerate(gripper.pads, 1):
            circle = pad.shape == "circle"
            inner = pad.diameter_mm / 2 if circle else min(pad.width_mm, pad.height_mm) / 2
            if gripper.rim_width_mm >= inner:
                raise InvalidInputError(
                    f"{gripper.path}: `rim_width` = {gripper.rim_width_mm:g} mm must be below "
                    f"the radius of [[pads]] #{i} ({inner:g} mm, half its "
                    f"{'diameter' if circle else 'smaller side'})"
                )

    def force_n(self, gripper, area_mm2: np.ndarray) -> np.ndarray:
        area = np.asarray(area_mm2, dtype=np.float64)
        return gripper.vacuum_kpa * 1e3 * area * 1e-6  # kPa -> Pa, mm2 -> m2

    def pad_holding(self, gripper, *, area_mm2, open_fraction, rim_whole):
        sealed = open_fraction <= gripper.max_open_fraction + 1e-9
        if gripper.seal == "rim":
            sealed &= rim_whole
        derate = np.clip(1.0 - gripper.open_derating * open_fraction, 0.0, 1.0)
        return sealed, np.where(sealed, self.force_n(gripper, area_mm2) * derate, 0.0)


class Magnetic(Kind):
    """Permanent or electro-magnets: they hold by contact area, no seal."""

    name = "magnetic"
    keys = ("holding_n_per_cm2",)
    sets = "`holding_n_per_cm2`"

    def read(self, data: dict, *, path: str) -> dict:
        if "holding_n_per_cm2" not in data:
            raise InvalidInputError(
                f"{path}: a magnetic gripper needs `holding_n_per_cm2` (its rated holding "
                "pressure on the part's material)"
            )
        return {
            "holding_n_per_cm2": _checks.positive(
                "holding_n_per_cm2", data["holding_n_per_cm2"], where=path
            )
        }

    def force_n(self, gripper, area_mm2: np.ndarray) -> np.ndarray:
        if gripper.holding_n_per_cm2 is None:
            raise InvalidInputError(f"{gripper.path}: magnetic gripper without `holding_n_per_cm2`")
        area = np.asarray(area_mm2, dtype=np.float64)
        return gripper.holding_n_per_cm2 * area / 100.0  # mm2 -> cm2


#: The registry of kinds, by name: the only list of them.
KINDS: dict[str, Kind] = {}


def register_kind(kind: Kind) -> Kind:
    """Add *kind* to :data:`KINDS` under its ``name`` (a name may be registered once)."""
    if not isinstance(kind, Kind) or not getattr(kind, "name", ""):
        raise TypeError(f"a gripper kind must be a named Kind instance, got {kind!r}")
    if kind.name in KINDS:
        raise ValueError(f"the gripper kind {kind.name!r} is registered already")
    taken = {k: other.name for other in KINDS.values() for k in other.keys}
    clash = [k for k in kind.keys if k in taken]
    if clash:
        raise ValueError(f"the key {clash[0]!r} belongs to the kind {taken[clash[0]]!r}")
    KINDS[kind.name] = kind
    return kind


def kind_named(name: object, *, where: str | None = None) -> Kind:
    """The registered kind called *name*, else a one-line error naming the known kinds."""
    if isinstance(name, str) and name in KINDS:
        return KINDS[name]
    prefix = f"{where}: " if where else ""
    raise InvalidInputError(f"{prefix}`kind` must be one of {', '.join(KINDS)}; got {name!r}")


def check_kind_keys(kind: Kind, data: dict, *, path: str) -> None:
    """Refuse keys that another kind owns (a magnet's file giving `vacuum_kpa`, ...)."""
    for other in KINDS.values():
        if other is kind:
            continue
        given = [k for k in other.keys if k in data]
        if given:
            raise InvalidInputError(
                f"{path}: `{given[0]}` is for {other.name} grippers; a {kind.name} gripper "
                f"sets {kind.sets or 'its own keys'}"
            )


register_kind(Vacuum())
register_kind(Magnetic())
