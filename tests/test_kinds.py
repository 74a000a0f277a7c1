"""Gripper kinds: one registry, each kind owning its keys, its seal and its force."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from o3dgrasp import InvalidInputError, Settings, _checks, generate_grasps
from o3dgrasp.cli import main
from o3dgrasp.gripper import KINDS, Kind, angle_plan, gripper_from_dict, register_kind
from o3dgrasp.gripper.kinds import Magnetic, Vacuum
from o3dgrasp.part import make_part
from o3dgrasp.testing import shapes
from tests.conftest import run_cli

ROOT = Path(__file__).resolve().parents[1]
CIRCLE = {"pads": [{"shape": "circle", "diameter": 20.0}]}


class Electroadhesive(Kind):
    """A stub third kind: no seal, force k x contact area (k in N/mm2)."""

    name = "electroadhesive"
    keys = ("k_n_per_mm2",)
    sets = "`k_n_per_mm2`"

    def read(self, data, *, path):
        return {"kind_options": {"k": _checks.positive("k_n_per_mm2", data["k_n_per_mm2"])}}

    def force_n(self, gripper, area_mm2):
        return gripper.kind_options["k"] * np.asarray(area_mm2, dtype=np.float64)


@pytest.fixture
def stub_kind(monkeypatch):
    kind = Electroadhesive()
    monkeypatch.setitem(KINDS, kind.name, kind)
    return kind


def test_the_registry_is_the_list_of_kinds():
    assert list(KINDS) == ["vacuum", "magnetic"]
    assert isinstance(KINDS["vacuum"], Vacuum) and isinstance(KINDS["magnetic"], Magnetic)
    g = gripper_from_dict({**CIRCLE, "kind": "magnetic", "holding_n_per_cm2": 10.0})
    assert g.kind is KINDS["magnetic"] and str(g.kind) == "magnetic"


def test_a_registered_kind_holds_by_its_own_force_wherever_holding_is_computed(stub_kind):
    k = 0.02  # N/mm2
    gripper = gripper_from_dict({**CIRCLE, "kind": stub_kind.name, "k_n_per_mm2": k})
    assert gripper.kind is stub_kind and gripper.kind_options == {"k": k}
    part = make_part(*shapes.plate_with_holes(), path="plate")
    px = 2.0
    result = generate_grasps(part, [gripper], Settings(pixel_size_mm=px, mass_kg=0.5))
    grasps = result.selected.grasps
    assert grasps
    pad_pixels = int(angle_plan(gripper, pixel_size_mm=px).pad_pixels[0, 0])
    # The known answer: k x the pad's area in contact (its overlap x its pixels x px²).
    for g in grasps:
        area_mm2 = g.pad_overlaps[0] * pad_pixels * px * px
        assert g.holding_force_n == pytest.approx(k * area_mm2, rel=1e-9)
        assert g.sealed == (None,)  # the kind does not seal
    full = [g for g in grasps if g.pad_overlaps[0] == 1.0]
    assert full and all(g.holding_force_n == pytest.approx(k * pad_pixels * px * px) for g in full)
    weight = 0.5 * 9.80665
    assert all(g.safety_factor == pytest.approx(g.holding_force_n / weight) for g in full)


def test_a_registered_kind_is_written_and_read_by_its_name(stub_kind, tmp_path):
    toml = tmp_path / "electro.toml"
    toml.write_text(
        'kind = "electroadhesive"\nk_n_per_mm2 = 0.02\n[[pads]]\nshape = "circle"\ndiameter = 20\n'
    )
    out = tmp_path / "grasps.json"
    plate = ROOT / "samples/parts/plate_holes.stl"
    assert (
        main(["-q", "grasp", str(plate), "-g", str(toml), "--pixel-size", "4", "--out", str(out)])
        == 0
    )
    assert json.loads(out.read_text())["grippers"][0]["kind"] == "electroadhesive"


def test_each_kind_refuses_the_keys_of_another(stub_kind):
    with pytest.raises(
        InvalidInputError,
        match=r"`vacuum_kpa` is for vacuum grippers; a "
        r"electroadhesive gripper sets `k_n_per_mm2`",
    ):
        gripper_from_dict({**CIRCLE, "kind": "electroadhesive", "k_n_per_mm2": 1, "vacuum_kpa": 50})
    with pytest.raises(InvalidInputError, match="`k_n_per_mm2` is for electroadhesive grippers"):
        gripper_from_dict({**CIRCLE, "k_n_per_mm2": 1})
    with pytest.raises(InvalidInputError, match="`seal` is for vacuum grippers; a magnetic"):
        gripper_from_dict({**CIRCLE, "kind": "magnetic", "holding_n_per_cm2": 5, "seal": "rim"})


def test_registering_refuses_a_taken_name_or_key(stub_kind):
    with pytest.raises(ValueError, match="registered already"):
        register_kind(Electroadhesive())

    class Other(Kind):
        name = "other"
        keys = ("vacuum_kpa",)

    with pytest.raises(ValueError, match="belongs to the kind 'vacuum'"):
        register_kind(Other())
    assert "other" not in KINDS


def test_the_unknown_kind_names_the_known_ones(stub_kind):
    with pytest.raises(InvalidInputError) as info:
        gripper_from_dict({**CIRCLE, "kind": "electrostatic"}, path="g.toml")
    assert str(info.value) == (
        "g.toml: `kind` must be one of vacuum, magnetic, electroadhesive; got 'electrostatic'"
    )


def test_an_unknown_kind_is_one_line_exit_2_and_nothing_written(tmp_path):
    toml = tmp_path / "electro.toml"
    toml.write_text('kind = "electrostatic"\n[[pads]]\nshape = "circle"\ndiameter = 20\n')
    out = tmp_path / "grasps.json"
    run = run_cli(
        "grasp",
        str(ROOT / "samples/parts/plate_holes.stl"),
        "-g",
        str(toml),
        "--out",
        str(out),
        "--rrd",
        str(tmp_path / "run.rrd"),
        cwd=tmp_path,
    )
    assert run.returncode == 2
    assert run.stderr == (
        f"o3dgrasp: error: {toml}: `kind` must be one of vacuum, magnetic; got 'electrostatic'\n"
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["electro.toml"]
