"""The STEP source: CAD files against the same geometry as STL, units, bodies, bad files."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from o3dgrasp import load_gripper
from o3dgrasp.cli import main
from o3dgrasp.errors import InvalidInputError, SourceError
from o3dgrasp.part import load_bodies, load_part
from o3dgrasp.pipeline import generate_grasps
from o3dgrasp.settings import Settings
from o3dgrasp.sources import installed_sources
from o3dgrasp.sources import step as step_source

ROOT = Path(__file__).resolve().parents[1]
PARTS = ROOT / "samples/parts"
SMALL, LARGE = (str(ROOT / f"samples/grippers/{g}.toml") for g in ("pad_small", "pad_large"))


def _tool():
    """tools/make_step_samples.py, the STEP writer the samples come from."""
    spec = importlib.util.spec_from_file_location(
        "make_step_samples", ROOT / "tools/make_step_samples.py"
    )
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("make_step_samples", module)
    spec.loader.exec_module(module)
    return module


writer = _tool()


@pytest.fixture(scope="module")
def pads():
    return [load_gripper(SMALL), load_gripper(LARGE)]


def _run(path, pads, **kw):
    return generate_grasps(load_part(path, **kw), pads, Settings())


def _worst_mismatch(step_run, mesh_run, *, top: int = 10, angle_deg: float = 1.0):
    """Largest distance (mm) and approach angle (deg) from each of the STEP run's *top*
    grasps per gripper to the mesh run's nearest grasp position with an approach within
    *angle_deg*. Pixels within the pick tolerance of a grasp's score count as that grasp's
    positions (a grasp is the middle of its cell's near-best pixels, and float rounding may
    tip two equal pixels, as docs/pointcloud agreement does)."""
    tie = mesh_run.settings.pick_tolerance * mesh_run.settings.weights.total
    worst_mm = worst_deg = 0.0
    for g_step in step_run.grippers:
        g_mesh = next(g for g in mesh_run.grippers if g.gripper.name == g_step.gripper.name)
        for grasp in g_step.grasps[:top]:
            view = mesh_run.view(grasp.view)
            maps = g_mesh.heatmaps_of(grasp.view)
            rows, cols = np.nonzero(maps.candidates & (maps.H_c >= grasp.score - tie))
            positions = np.concatenate(
                [view.pixel_to_object(rows, cols), [h.position_mm for h in g_mesh.grasps]]
            )
            approaches = np.concatenate(
                [-view.normals[rows, cols].astype(float), [h.approach for h in g_mesh.grasps]]
            )
            angle = np.degrees(np.arccos(np.clip(approaches @ grasp.approach, -1.0, 1.0)))
            distance = np.linalg.norm(positions - grasp.position_mm, axis=1)
            distance = np.where(angle <= angle_deg, distance, np.inf)
            k = int(np.argmin(distance))
            worst_mm, worst_deg = max(worst_mm, distance[k]), max(worst_deg, angle[k])
    return worst_mm, worst_deg


# ----------------------------------------------------------------------------- the source
def test_step_is_a_builtin_source_for_any_case_of_its_suffixes(tmp_path):
    entries = {e.name: e for e in installed_sources()}
    assert not entries["step"].broken and entries["step"].builtin
    source = entries["step"].source
    for name in ("a.step", "b.STEP", "c.stp", "d.Stp"):
        assert source.accepts(tmp_path / name)
    assert not source.accepts(tmp_path / "e.stl")
    assert set(source.options) == {"linear", "angular", "timeout"}


def test_sample_files_are_what_the_tool_writes():
    for name, data in writer.sample_files().items():
        assert (PARTS / name).read_bytes() == data, f"rerun tools/make_step_samples.py ({name})"


@pytest.mark.parametrize(
    ("step", "mesh"),
    [("plate_holes.step", "plate_holes.stl"), ("bent_bracket.step", "bent_bracket.stl")],
)
def test_step_part_gives_the_grasps_of_the_same_geometry_as_stl(pads, step, mesh):
    step_run, mesh_run = _run(PARTS / step, pads), _run(PARTS / mesh, pads)
    assert step_run.selected.gripper.name == mesh_run.selected.gripper.name
    assert [len(g.grasps) > 0 for g in step_run.grippers] == [True, True]
    worst_mm, worst_deg = _worst_mismatch(step_run, mesh_run)
    assert worst_mm <= 0.5 and worst_deg <= 1.0


def test_step_part_is_the_solid_the_file_describes():
    part = load_part(PARTS / "bent_bracket.step")
    exact = writer.bracket_mesh(step_deg=0.25)
    from o3dgrasp.part import make_part

    reference = make_part(*exact)
    assert part.units == "mm" and part.closed and part.body == ""
    assert part.volume_mm3 == pytest.approx(reference.volume_mm3, rel=2e-4)
    assert np.allclose(part.center_of_gravity_mm, reference.center_of_gravity_mm, atol=0.01)
    assert np.allclose(part.bbox_mm[1], [80.0, 150.0, 50.0], atol=1e-4)


def test_plane_normals_are_exact_and_fix_the_top_axis_of_a_bent_part():
    from o3dgrasp.projection import view_frame

    part = load_part(PARTS / "bent_bracket.step")
    normals = part.plane_normals
    assert normals.shape == (len(part.triangles), 3)
    planar = np.isfinite(normals[:, 0])
    assert 0 < planar.sum() < len(planar)  # the bend and the holes' walls are cylinders
    v, t = part.vertices_mm, part.triangles[planar]
    facet = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
    facet /= np.linalg.norm(facet, axis=1, keepdims=True)
    assert np.all(np.einsum("ij,ij->i", facet, normals[planar]) > 1 - 1e-9)
    # The base's normal exactly; from the triangles alone the bend's facets tilt it.
    assert np.allclose(view_frame(part)[:3, 2], [0.0, 0.0, 1.0], atol=1e-12)
    mesh = load_part(PARTS / "bent_bracket.stl")
    tilt = np.degrees(np.arccos(view_frame(mesh)[2, 2]))
    assert 0.05 < tilt < 1.0


def test_tessellation_options(tmp_path):
    fine = load_part(PARTS / "bent_bracket.step")
    coarse = load_part(PARTS / "bent_bracket.step", options={"linear": "0.5", "angular": 1.0})
    assert len(coarse.triangles) < len(fine.triangles)
    for options, match in [
        ({"linear": "-1"}, "`linear` must be finite and > 0"),
        ({"angular": "wide"}, "`angular` must be a number"),
        ({"tolerance": "1"}, "unknown key 'tolerance'"),
    ]:
        with pytest.raises(InvalidInputError, match=match):
            load_part(PARTS / "bent_bracket.step", options=options)


# ----------------------------------------------------------------------------- units
def test_inch_file_reports_in_inches_and_its_positions_are_the_mm_files_over_25_4(tmp_path):
    docs = {}
    for name in ("plate_holes.step", "plate_holes_inch.step"):
        out = tmp_path / f"{name}.json"
        args = ["-q", "grasp", str(PARTS / name), "-g", SMALL, "--max-grasps", "5", "-o", str(out)]
        assert main(args) == 0
        docs[name] = json.loads(out.read_text())
    mm, inch = docs["plate_holes.step"], docs["plate_holes_inch.step"]
    assert mm["units"] == "mm" and inch["units"] == "in"
    for a, b in zip(mm["grippers"][0]["grasps"], inch["grippers"][0]["grasps"], strict=True):
        assert np.allclose(np.array(a["position"]) / 25.4, b["position"], atol=1e-5)
        assert np.allclose(a["approach"], b["approach"], atol=1e-9)


def test_units_that_contradict_the_declaration_are_a_one_line_error(capsys):
    path = str(PARTS / "plate_holes_inch.step")
    assert main(["grasp", path, "-g", SMALL, "--units", "mm"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "--units mm" in err and "declares its lengths in in" in err
    assert load_part(path, units="in").units == "in"  # agreeing is fine


@pytest.mark.parametrize(
    ("declaration", "name", "mm"),
    [
        ("( LENGTH_UNIT() NAMED_UNIT(*) SI_UNIT(.MILLI.,.METRE.) )", "mm", 1.0),
        ("( LENGTH_UNIT() NAMED_UNIT(*) SI_UNIT($,.METRE.) )", "m", 1000.0),
        ("( LENGTH_UNIT() NAMED_UNIT(*) SI_UNIT(.CENTI.,.METRE.) )", "cm", 10.0),
        ("(\n  LENGTH_UNIT ( )\n  NAMED_UNIT ( * )\n  SI_UNIT ( .MILLI., .METRE. ) )", "mm", 1.0),
    ],
)
def test_declared_si_units(declaration, name, mm):
    text = (
        f"#1 = {declaration};\n#2 = ( NAMED_UNIT(*) PLANE_ANGLE_UNIT() SI_UNIT($,.RADIAN.) );\n"
        "#3 = ( GEOMETRIC_REPRESENTATION_CONTEXT(3) GLOBAL_UNIT_ASSIGNED_CONTEXT((#2,#1)) "
        "REPRESENTATION_CONTEXT('','') );\n"
    ).encode()
    unit = step_source.declared_unit(text)
    assert (unit.name, unit.mm_per_unit) == (name, mm)


def test_declared_conversion_units_and_none():
    inch = step_source.declared_unit((PARTS / "plate_holes_inch.step").read_bytes())
    assert (inch.name, inch.mm_per_unit) == ("in", 25.4)
    assert "INCH" in inch.entity
    assert step_source.declared_unit(b"#1 = CARTESIAN_POINT('',(0.,0.,0.));") is None


def test_a_centimetre_file_is_reported_in_mm(tmp_path):
    text = writer.part_step([writer.plate_prism((100.0, 50.0), ())], name="cm_plate", unit="mm")
    text = text.replace("SI_UNIT(.MILLI.,.METRE.)", "SI_UNIT(.CENTI.,.METRE.)")
    path = tmp_path / "cm.step"
    path.write_text(text)
    part = load_part(path)
    assert part.units == "mm"  # cm is not a unit results are written in
    assert np.allclose(part.bbox_mm[1], [1000.0, 500.0, 20.0], rtol=1e-6)


# ----------------------------------------------------------------------------- bodies
def test_an_assembly_lists_its_bodies_and_picks_one_by_name_or_index(capsys):
    path = str(PARTS / "two_bodies.step")
    assert main(["grasp", path, "-g", SMALL]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err
    assert "holds 2 bodies: 1 bracket_b (150 x 80 x 50 mm, closed)" in err
    assert "2 plate_a (120 x 80 x 2 mm, closed)" in err
    assert "--body NAME or --body INDEX" in err and "catalogue" in err

    bodies = load_bodies(path)
    assert [(b.index, b.name) for b in bodies] == [(1, "bracket_b"), (2, "plate_a")]
    bracket = load_part(path, body="bracket_b")
    assert bracket.body == "bracket_b" and bracket.closed
    assert load_part(path, body=1).triangles.shape == bracket.triangles.shape
    # Placed in the assembly: turned 90 degrees about z, moved 400 mm along x.
    lo, hi = bracket.bbox_mm
    assert np.allclose(lo, [250.0, 0.0, 0.0], atol=1e-4)
    assert np.allclose(hi, [400.0, 80.0, 50.0], atol=1e-4)
    plate = load_part(path, body="2")
    assert np.allclose(plate.bbox_mm[1], [120.0, 80.0, 2.0], atol=1e-4)
    with pytest.raises(InvalidInputError, match="no body 'plate_c'.*bracket_b"):
        load_part(path, body="plate_c")

    assert main(["-q", "grasp", path, "-g", SMALL, "--body", "plate_a", "--max-grasps", "1"]) == 0


def test_several_solids_in_one_part_are_split(tmp_path):
    solids = [
        writer.plate_prism((100.0, 50.0), ()),
        writer.plate_prism((40.0, 40.0), (), origin=(200, 0, 0)),
    ]
    path = tmp_path / "two_solids.step"
    path.write_text(writer.part_step(solids, name="sheet"))
    bodies = load_bodies(path)
    assert [b.name for b in bodies] == ["sheet#1", "sheet#2"]
    assert np.allclose(bodies[1].part.bbox_mm[0], [200.0, 0.0, 0.0], atol=1e-4)
    assert load_part(path, body="sheet#2").volume_mm3 == pytest.approx(40 * 40 * 2, rel=1e-6)
    with pytest.raises(InvalidInputError, match="2 bodies come from 'sheet'"):
        load_part(path, body="sheet")


# ----------------------------------------------------------------------------- bad files
def _bad_files(tmp_path) -> dict[str, Path]:
    good = (PARTS / "plate_holes.step").read_bytes()
    files = {
        "empty": b"",
        "truncated": good[: len(good) // 2],
        "not STEP": b"solid cube\nendsolid cube\n",
        "no solid": (
            b"ISO-10303-21;\nHEADER;\nFILE_DESCRIPTION((''),'2;1');\n"
            b"FILE_NAME('','',(''),(''),'','','');\nFILE_SCHEMA(('AUTOMOTIVE_DESIGN'));\n"
            b"ENDSEC;\nDATA;\n#1 = CARTESIAN_POINT('',(0.,0.,0.));\nENDSEC;\n"
            b"END-ISO-10303-21;\n"
        ),
        "bad header": b"ISO-10303-21;\njunk where the header goes\nDATA;\n"
        + good[good.index(b"DATA;") + 5 :],
        "bad syntax": good[: good.index(b"DATA;")]
        + b"DATA;\n#1 = = ((( CARTESIAN_POINT #;\nENDSEC;\nEND-ISO-10303-21;\n",
    }
    out = {}
    for k, (name, data) in enumerate(files.items()):
        path = tmp_path / f"bad{k}.step"
        path.write_bytes(data)
        out[name] = path
    return out


def test_bad_files_are_a_one_line_error_with_exit_2(tmp_path, capsys):
    expected = {
        "empty": "the file is empty",
        "truncated": "truncated",
        "not STEP": "not a STEP file",
        "no solid": "no solid or surface",
        "bad header": "cannot read this STEP file",
        "bad syntax": "the STEP file is corrupt (Open CASCADE: **** ERR StepFile : Incorrect Syntax",
    }
    for name, path in _bad_files(tmp_path).items():
        assert main(["grasp", str(path), "-g", SMALL]) == 2, name
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and str(path) in err, (name, err)
        assert expected[name] in err, (name, err)


def test_a_hung_conversion_is_stopped_and_reported(monkeypatch, capsys):
    monkeypatch.setattr(step_source, "_CHILD", "import time; time.sleep(60)")
    path = str(PARTS / "bent_bracket.step")
    with pytest.raises(SourceError, match="longer than 0.5 s and was stopped"):
        load_part(path, options={"timeout": 0.5})
    monkeypatch.undo()
    # A tiny limit on a good file: the same one-line error through the CLI.
    assert main(["grasp", path, "-g", SMALL, "--source-option", "timeout=0.001"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "--source-option timeout=SECONDS" in err


def test_a_crashed_conversion_is_reported(monkeypatch):
    # Killed as the kernel's out-of-memory killer would (SIGKILL leaves no core file).
    monkeypatch.setattr(step_source, "_CHILD", "import os, signal; os.kill(os.getpid(), 9)")
    with pytest.raises(
        SourceError, match=r"bent_bracket.step: the STEP conversion crashed \(SIGKILL\)"
    ):
        load_part(PARTS / "bent_bracket.step")
    monkeypatch.setattr(step_source, "_CHILD", "raise SystemExit('out of memory')")
    with pytest.raises(SourceError, match="failed \\(exit 1\\): out of memory"):
        load_part(PARTS / "bent_bracket.step")


def test_a_surface_only_file_is_an_open_mesh(tmp_path):
    """A sheet exported as its surfaces: no volume, so the no-mass rule applies."""
    import re

    text = writer.part_step([writer.plate_prism((100.0, 60.0), ((30.0, 30.0, 10.0),))], name="skin")
    top = re.search(r"CLOSED_SHELL\('',\(([^)]*)\)\)", text).group(1).split(",")[-1]
    text = re.sub(r"CLOSED_SHELL\('',\([^)]*\)\)", f"OPEN_SHELL('',({top}))", text)
    text = re.sub(r"MANIFOLD_SOLID_BREP\('',(#\d+)\)", r"SHELL_BASED_SURFACE_MODEL('',(\1))", text)
    text = text.replace(
        "ADVANCED_BREP_SHAPE_REPRESENTATION", "MANIFOLD_SURFACE_SHAPE_REPRESENTATION"
    )
    path = tmp_path / "skin.step"
    path.write_text(text)
    part = load_part(path)
    assert not part.closed and part.volume_mm3 is None
    assert part.area_mm2 == pytest.approx(100 * 60 - np.pi * 25, rel=1e-3)
    assert np.allclose(part.bbox_mm[0][2], 2.0) and np.allclose(part.bbox_mm[1][2], 2.0)


def test_two_parts_of_one_name_are_told_apart_by_number(tmp_path):
    plate = writer.plate_prism((50.0, 40.0), ())
    turned = writer.rotation_z(30.0, translation=(200.0, 0.0, 0.0))
    text = writer.assembly_step(
        [("plate", [plate], np.eye(4)), ("plate", [plate], turned)], name="pair"
    )
    path = tmp_path / "pair.step"
    path.write_text(text)
    assert sorted(b.name for b in load_bodies(path)) == ["plate#1", "plate#2"]
    assert np.allclose(load_part(path, body="plate#1").bbox_mm[0], 0.0, atol=1e-4)
    with pytest.raises(InvalidInputError, match="2 bodies come from 'plate'"):
        load_part(path, body="plate")
