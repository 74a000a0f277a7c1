"""Rerun recordings: the documented entity tree, read back from the file, equals the run."""

from __future__ import annotations

import dataclasses
import os
import re
import socket
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

from o3dgrasp import Settings, generate_grasps
from o3dgrasp._files import Outputs
from o3dgrasp.cli import main
from o3dgrasp.errors import SourceError
from o3dgrasp.part import make_part
from o3dgrasp.projection import view_slug
from o3dgrasp.recording import STEPS, log_result, open_recording, read_recording
from o3dgrasp.settings import describe
from o3dgrasp.testing import shapes

from .conftest import circle_gripper, plate_part

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs/recording.md"
PLATE = str(ROOT / "samples/parts/plate_holes.stl")
SMALL = str(ROOT / "samples/grippers/pad_small.toml")
LARGE = str(ROOT / "samples/grippers/pad_large.toml")


def record(path, part, grippers, settings):
    """Run and log the run into the file *path*, as the CLI's ``--rrd`` does."""
    with Outputs() as outputs:
        with open_recording(outputs, outputs.file(path, "--rrd")) as rec:
            result = generate_grasps(part, grippers, settings)
            log_result(result, rec)
        outputs.commit()
    return result


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """The 300 x 200 holed plate at 2 mm with two grippers, recorded to a file."""
    path = tmp_path_factory.mktemp("rec") / "plate.rrd"
    grippers = [circle_gripper(20.0), circle_gripper(40.0)]
    result = record(path, plate_part(), grippers, Settings(pixel_size_mm=2.0))
    return result, path, read_recording(path)


def documented_rows() -> list[tuple[str, str]]:
    """(path pattern, step) of every row of the entity table in docs/recording.md."""
    rows = re.findall(r"^\| `(/[^`]*)` \| [^|]+ \| ([^|]+) \|", DOC.read_text(), re.MULTILINE)
    assert len(rows) > 30, "the entity table of docs/recording.md was not found"
    return [(p, s.strip()) for p, s in rows]


def expand(pattern: str, result) -> list[str]:
    views = [view_slug(v.name) for v in result.views]
    kept = [view_slug(v.name) for v in result.views if v.kept]
    out = []
    for g in result.grippers if "{gripper}" in pattern else [None]:
        p = pattern.replace("{gripper}", g.gripper.name) if g else pattern
        names = kept if "{kept}" in p else views if "{view}" in p else [None]
        out += [p.replace("{kept}", n).replace("{view}", n) if n else p for n in names]
    return out


def test_every_documented_path_is_recorded_and_nothing_else(recorded):
    result, _, data = recorded
    documented = {p for pattern, _ in documented_rows() for p in expand(pattern, result)}
    recorded_paths = set(data) - {"/__properties"}
    assert documented - recorded_paths == set(), "documented but not recorded"
    assert recorded_paths - documented == set(), "recorded but not documented"
    # The test part has discarded views, and their status says why.
    status = data["/views/x_pos/status"].values["TextDocument:text"][0]
    assert "discarded" in status and "valid pixels" in status


def test_entities_sit_on_their_documented_step(recorded):
    result, _, data = recorded
    for pattern, step in documented_rows():
        for path in expand(pattern, result):
            entity = data[path]
            if step == "static":
                assert entity.static and entity.steps == (), path
            elif "–" in step:
                lo, hi = (int(s) for s in step.split("–"))
                assert entity.steps == tuple(range(lo, hi + 1)), path
            else:
                assert entity.steps == (int(step),), path
    log = data["/log"].values["TextLog:text"][0]
    assert log.startswith(f"{len(STEPS) - 1} selection")


def test_logged_heatmaps_equal_the_pipeline_arrays(recorded):
    result, path, data = recorded
    for r in result.grippers:
        for m in r.heatmaps:
            base = f"/grippers/{r.gripper.name}/views/{view_slug(m.view)}"
            h_c = data[f"{base}/H_c"].values["DepthImage:buffer"]
            np.testing.assert_array_equal(h_c, m.H_c.astype(np.float32))
            h_og = data[f"{base}/H_og"].values["DepthImage:buffer"]
            np.testing.assert_array_equal(h_og, m.H_og.astype(np.float32))
            cog = data[f"{base}/normalised/H_cog"].values["DepthImage:buffer"]
            np.testing.assert_array_equal(cog, m.normalised.cog.astype(np.float32))
            rough = data[f"{base}/roughness_mm"].values["DepthImage:buffer"]
            np.testing.assert_array_equal(rough, m.roughness_mm.astype(np.float32))  # NaN too
            classes = data[f"{base}/candidates"].values["SegmentationImage:buffer"]
            np.testing.assert_array_equal(classes == 1, m.candidates)
            np.testing.assert_array_equal(classes == 2, m.collision)
    for v in result.views:
        height = data[f"/views/{view_slug(v.name)}/height"].values["DepthImage:buffer"]
        np.testing.assert_array_equal(height, v.height_mm)
        mask = data[f"/views/{view_slug(v.name)}/mask"].values["SegmentationImage:buffer"]
        np.testing.assert_array_equal(mask.astype(bool), v.mask)

    # The same check with rerun's own reader, decoded by hand (API-FACTS §6).
    from rerun.chunk import RrdReader

    r = result.selected
    m = r.heatmaps[0]
    entity = f"/grippers/{r.gripper.name}/views/{view_slug(m.view)}/H_c"
    chunk = next(c for c in RrdReader(str(path)).stream().to_chunks() if c.entity_path == entity)
    rb = chunk.to_record_batch()
    buf = rb.column("DepthImage:buffer")[0].values[0].values.to_numpy()
    fmt = rb.column("DepthImage:format")[0].as_py()[0]
    logged = np.frombuffer(buf.tobytes(), np.float32).reshape(fmt["height"], fmt["width"])
    np.testing.assert_allclose(logged, m.H_c, rtol=1e-6, atol=1e-7)


def test_the_logged_grid_is_the_grid_the_picks_come_from(recorded):
    from o3dgrasp.grasps import bbox_center_mm, grid_cells

    result, _, data = recorded
    px = result.settings.pixel_size_mm
    masks = {v.name: v.mask for v in result.views}
    for r in result.grippers:
        for m, picks in zip(r.heatmaps, r.cells, strict=True):
            assert picks.center_mm == bbox_center_mm(masks[m.view], px)
            strips = data[f"/grippers/{r.gripper.name}/views/{view_slug(m.view)}/H_c/grid"]
            strips = strips.values["LineStrips2D:strips"]
            xs = np.unique([s[0][0] for s in strips if s[0][0] == s[1][0]])  # vertical lines
            ys = np.unique([s[0][1] for s in strips if s[0][1] == s[1][1]])
            rows, cols = np.nonzero(np.ones(m.H_c.shape, bool))
            cells = grid_cells(
                rows,
                cols,
                pixel_size_mm=px,
                grid_mm=result.settings.grid_mm,
                center_mm=bbox_center_mm(masks[m.view], px),
            )
            # a cell is half-open, [edge, next edge): a pixel centre on a line is right of it
            above = np.searchsorted(ys, rows + 0.5, side="right")
            left = np.searchsorted(xs, cols + 0.5, side="right")
            drawn = above * (len(xs) + 1) + left
            # the drawn lines cut the image into exactly the cells the picks come from
            pairs = np.unique(np.stack([cells, drawn]), axis=1)
            assert pairs.shape[1] == len(np.unique(cells)) == len(np.unique(drawn))


def test_two_grippers_are_kept_apart_and_the_selection_is_recorded(recorded):
    result, _, data = recorded
    names = [r.gripper.name for r in result.grippers]
    assert sorted(names) == ["pad20", "pad40"]
    for r in result.grippers:
        for m, picks in zip(r.heatmaps, r.cells, strict=True):
            base = f"/grippers/{r.gripper.name}/views/{view_slug(m.view)}/H_c"
            kept = data[f"{base}/kept"].values["Points2D:positions"]
            np.testing.assert_array_equal(
                kept, np.stack([picks.cols[picks.kept] + 0.5, picks.rows[picks.kept] + 0.5], 1)
            )
            best = data[f"{base}/best"].values["Points2D:positions"]
            assert len(best) == len(picks.rows) == len(kept) + (~picks.kept).sum()
        grasps = data[f"/world/grippers/{r.gripper.name}/grasps"].values
        np.testing.assert_allclose(
            grasps["Points3D:positions"], [g.position_mm for g in r.grasps], atol=1e-4
        )
        assert grasps["Points3D:labels"][0] == f"#1 {r.grasps[0].score:.3f} holds: yes"
    selection = data["/selection"].values
    assert selection["selected_gripper"] == [result.selected.gripper.name]
    assert selection["grippers"] == names
    np.testing.assert_allclose(
        selection["selection_scores"], [r.selection_score for r in result.grippers]
    )
    text = selection["TextDocument:text"][0]
    assert f"Selected gripper: {result.selected.gripper.name}" in text
    assert all(f"{r.selection_score:.4f}" in text for r in result.grippers)


def test_the_run_document_holds_the_settings_and_the_time_spent_recording(recorded):
    result, _, data = recorded
    text = data["/run"].values["TextDocument:text"][0]
    # the settings are the JSON output's (o3dgrasp.settings.describe), every one of them
    settings = describe(result.settings)
    table = text.split("## Settings")[1].split("## Timings")[0]
    rows = re.findall(r"^\| (\w+) \| [^|]+ \|$", table, re.MULTILINE)
    assert rows[1:] == list(settings), "the settings table is not describe(settings)"
    assert f"| pixel_size | {settings['pixel_size']:g} |" in text
    # ... and how long the logging took, beside the pipeline's own stages
    seconds = re.search(
        r"^\| recording \(up to this document\) \| ([0-9.]+) \|$", text, re.MULTILINE
    )
    assert seconds and float(seconds[1]) > 0
    assert all(f"| {stage} |" in text for stage in result.timings_s)


def test_3d_content_is_in_the_files_units_and_under_a_root(tmp_path):
    import rerun as rr

    v, t = shapes.box((0.12, 0.08, 0.002), center=(0.06, 0.04, 0.001))
    part = make_part(v, t, path="box_m.stl", units="m")
    result = generate_grasps(part, circle_gripper(20.0), Settings(pixel_size_mm=2.0))
    # A gripper with no grasp at all still gets its (empty) entities.
    nothing = dataclasses.replace(result.grippers[0], gripper=circle_gripper(30.0), grasps=())
    result = dataclasses.replace(result, grippers=(*result.grippers, nothing))
    rec = rr.RecordingStream("o3dgrasp_test")
    memory = rec.memory_recording()
    log_result(result, rec, root="parts/box")
    rec.flush()
    path = tmp_path / "m.rrd"
    path.write_bytes(memory.drain_as_bytes())
    data = read_recording(path)
    assert all(p.startswith("/parts/box/") for p in data if p != "/__properties")
    mesh = data["/parts/box/world/part"].values["Mesh3D:vertex_positions"]
    np.testing.assert_allclose(mesh.min(axis=0), [0, 0, 0], atol=1e-7)
    np.testing.assert_allclose(mesh.max(axis=0), [0.12, 0.08, 0.002], atol=1e-7)
    g = result.grippers[0].grasps[0]
    logged = data["/parts/box/world/grippers/pad20/grasps"].values["Points3D:positions"][0]
    np.testing.assert_allclose(logged, g.position_mm / 1000.0, atol=1e-7)
    frame = data["/parts/box/world/views/z_pos"].values
    view = next(v for v in result.views if v.name == "+z")
    np.testing.assert_allclose(frame["Transform3D:mat3x3"][0], view.object_from_pixel[:3, :3])
    np.testing.assert_allclose(
        frame["Transform3D:translation"][0], view.object_from_pixel[:3, 3] / 1000.0, atol=1e-9
    )
    empty = data["/parts/box/world/grippers/pad30/grasps"].values["Points3D:positions"]
    assert len(empty) == 0
    assert data["/parts/box/run"].values["units"] == ["m"]


def test_a_failed_run_leaves_no_file(tmp_path):
    with (
        pytest.raises(RuntimeError, match="boom"),
        Outputs() as outputs,
        open_recording(outputs, outputs.file(tmp_path / "x.rrd", "--rrd")),
    ):
        raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def test_the_file_is_complete_when_the_block_ends_and_in_place_only_on_commit(tmp_path):
    import rerun as rr

    target = tmp_path / "x.rrd"
    with Outputs() as outputs:
        with open_recording(outputs, outputs.file(target, "--rrd")) as rec:
            rec.log("points", rr.Points3D([[1.0, 2.0, 3.0]]))
        assert not target.exists(), "open_recording put the file in place itself"
        (staged,) = tmp_path.iterdir()  # the temporary file beside the target ...
        assert "/points" in read_recording(staged)  # ... is closed: it has its footer
        outputs.commit()
    assert [p.name for p in tmp_path.iterdir()] == ["x.rrd"]
    assert "/points" in read_recording(target)


def test_a_recording_file_needs_the_outputs_that_checked_it(tmp_path):
    with pytest.raises(TypeError, match="Outputs"), open_recording(rrd=tmp_path / "x.rrd"):
        pass
    assert list(tmp_path.iterdir()) == []


def test_cli_writes_a_recording_and_says_how_to_open_it(tmp_path, capsys):
    rrd = tmp_path / "run.rrd"
    args = ["grasp", PLATE, "-g", SMALL, "-g", LARGE, "--pixel-size", "3", "--rrd", str(rrd)]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert f"wrote {rrd}" in out and f"rerun {rrd}" in out
    assert [p.name for p in tmp_path.iterdir()] == ["run.rrd"]  # no temporary file left
    data = read_recording(rrd)
    assert data["/selection"].values["selected_gripper"] == ["pad_large"]
    assert {"/grippers/pad_small/views/z_pos/H_c", "/grippers/pad_large/views/z_pos/H_c"} <= set(
        data
    )


def _bad_paths(tmp_path):
    (tmp_path / "a_file").write_text("x")
    return {
        "missing directory": (tmp_path / "nowhere" / "run.rrd", "does not exist"),
        "a directory": (tmp_path, "is a folder"),
        "under a file": (tmp_path / "a_file" / "run.rrd", "cannot be written"),
    }


@pytest.mark.parametrize("case", ["missing directory", "a directory", "under a file"])
def test_bad_rrd_path_is_one_line_before_any_work(tmp_path, capsys, case):
    rrd, message = _bad_paths(tmp_path)[case]
    # The part does not exist either: reading it would be work, and would fail differently.
    code = main(["grasp", str(tmp_path / "no_part.stl"), "-g", SMALL, "--rrd", str(rrd)])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("o3dgrasp: error: ")
    assert str(rrd) in err and message in err and "no_part" not in err


def test_unwritable_rrd_directory_is_one_line_before_any_work(tmp_path, capsys, monkeypatch):
    # Simulated: the tests may run as root, for whom every directory is writable.
    import o3dgrasp._files

    real_mkstemp = tempfile.mkstemp

    def mkstemp(*args, dir=None, **kwargs):
        if dir is not None and Path(dir) == tmp_path:
            raise PermissionError(13, "Permission denied")
        return real_mkstemp(*args, dir=dir, **kwargs)

    monkeypatch.setattr(o3dgrasp._files.tempfile, "mkstemp", mkstemp)
    code = main(
        ["grasp", str(tmp_path / "no_part.stl"), "-g", SMALL, "--rrd", str(tmp_path / "r.rrd")]
    )
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "cannot write into the folder" in err


def test_the_cli_checks_all_outputs_first_and_writes_them_together(tmp_path, capsys, monkeypatch):
    rrd, out = tmp_path / "run.rrd", tmp_path / "grasps.json"
    (tmp_path / "taken").mkdir()
    # --out is bad: nothing is done, not even the recording's file
    args = ["grasp", str(tmp_path / "no_part.stl"), "-g", SMALL, "--rrd", str(rrd)]
    assert main([*args, "--out", str(tmp_path / "taken")]) == 2
    assert "taken" in capsys.readouterr().err
    assert main([*args, "--out", str(rrd)]) == 2  # two outputs, one file
    assert "name the same output" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["taken"]
    # a run that fails after the recording was logged and closed leaves neither output
    import o3dgrasp.document.grasps

    def full(*args, **kwargs):
        raise SourceError("the disk is full")

    run = ["grasp", PLATE, "-g", SMALL, "--pixel-size", "4", "--rrd", str(rrd), "--out", str(out)]
    with monkeypatch.context() as m:
        m.setattr(o3dgrasp.document.grasps, "dumps", full)  # the JSON, made after the recording
        assert main(["-q", *run]) == 2
    assert "the disk is full" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["taken"]
    assert main(["-q", *run]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["grasps.json", "run.rrd", "taken"]
    assert read_recording(rrd)["/selection"].values["selected_gripper"] == ["pad_small"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_connect_streams_to_a_running_viewer_and_fails_fast_without_one(capsys):
    import rerun as rr

    port = _free_port()
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    code = main(["grasp", "no_part.stl", "-g", SMALL, "--connect", url])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "no Rerun viewer answers" in err

    server = rr.RecordingStream("o3dgrasp_test_viewer")  # a gRPC server, as `rerun` runs
    served = server.serve_grpc(grpc_port=port)
    try:
        assert (
            main(["-q", "grasp", PLATE, "-g", SMALL, "--pixel-size", "4", "--connect", served]) == 0
        )
    finally:
        server.disconnect()


def test_without_a_recording_rerun_is_never_imported_and_home_stays_empty(tmp_path):
    home = tmp_path / "home"
    home.mkdir()
    code = f"""
import sys
from o3dgrasp.cli import main
args = ["-q", "grasp", {PLATE!r}, "-g", {SMALL!r}, "--pixel-size", "4"]
assert main(args + ["--out", {str(tmp_path / "g.json")!r}]) == 0
assert "rerun" not in sys.modules, "a run without a recording imported rerun"
assert main(args + ["--rrd", {str(tmp_path / "r.rrd")!r}]) == 0
assert "rerun" in sys.modules
"""
    env = {**os.environ, "HOME": str(home), "CI": "1"}
    for var in ("XDG_CONFIG_HOME", "XDG_DATA_HOME", "XDG_CACHE_HOME", "XDG_STATE_HOME"):
        env.pop(var, None)
    proc = subprocess.run(
        [sys.executable, "-c", code], check=False, env=env, capture_output=True, text=True, cwd=ROOT
    )
    assert proc.returncode == 0, proc.stderr
    assert list(home.rglob("*")) == [], "writing a recording created files in HOME"
    assert (tmp_path / "r.rrd").stat().st_size > 0


def test_read_recording_names_a_bad_file(tmp_path):
    bad = tmp_path / "junk.rrd"
    bad.write_text("not a recording")
    with pytest.raises(SourceError, match="junk.rrd"):
        read_recording(bad)


def test_only_the_best_grasps_are_drawn_in_full(tmp_path):
    """The best N grasps get TCP axes, an approach arrow and a footprint; all are points."""
    from o3dgrasp._files import Outputs
    from o3dgrasp.recording import log_result, open_recording, read_recording

    part = make_part(*shapes.plate_with_holes(), path="plate")
    result = generate_grasps(part, [circle_gripper(20.0)], Settings(max_grasps=40))
    with Outputs() as outputs:
        rrd = outputs.file(tmp_path / "r.rrd", "--rrd")
        with open_recording(outputs, rrd) as rec:
            log_result(result, rec, detailed_grasps=7)
        outputs.commit()
    data = read_recording(rrd)
    base = "/world/grippers/pad20/grasps"
    assert len(data[base].values["Points3D:positions"]) == 40
    assert len(data[f"{base}/approach"].values["Arrows3D:vectors"]) == 7
    assert len(data[f"{base}/tcp"].values["Arrows3D:vectors"]) == 3 * 7
    assert len(data[f"{base}/footprint"].values["LineStrips3D:strips"]) >= 7
