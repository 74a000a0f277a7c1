"""The lab commands as a user meets them: grid, evaluate, fit-weights and grasp --report."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from o3dgrasp import Weights, lab
from o3dgrasp.cli import _lab as lab_cli
from o3dgrasp.cli import evaluate as evaluate_cli
from o3dgrasp.cli import main
from o3dgrasp.errors import InvalidInputError
from o3dgrasp.testing import shapes

from .conftest import write_mesh

ROOT = Path(__file__).resolve().parents[1]
HEX = str(ROOT / "samples/parts/hex_plate.stl")
SLOTS = str(ROOT / "samples/parts/rect_plate_slots.stl")
SMALL = str(ROOT / "samples/grippers/pad_small.toml")
CUPS = str(ROOT / "samples/grippers/cups_4.toml")
SAMPLE = str(ROOT / "samples/measurements/hex_plate_pad_small.csv")
PNG = b"\x89PNG\r\n\x1a\n"


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data.startswith(PNG), path
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


def _listing(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def test_grid_writes_the_points_and_a_picture(tmp_path, capsys):
    out = tmp_path / "points.csv"
    assert main(["grid", HEX, "-g", SMALL, "--spacing", "15", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    lines = out.read_text().splitlines()
    assert lines[0] == "id,x,y,z,approach_x,approach_y,approach_z"
    assert f"{len(lines) - 1} points, 15 mm apart, in view +z" in printed
    # The sample measurement file was made from this very grid.
    sample = [",".join(row.split(",")[:7]) for row in Path(SAMPLE).read_text().splitlines()]
    assert lines[1:] == sample[1:]
    xyz = np.array([[float(v) for v in row.split(",")[1:4]] for row in lines[1:]])
    # On a square grid every point's nearest neighbour is exactly one spacing away
    # (the grid follows the part's principal axes, not necessarily the file's).
    d = np.linalg.norm(xyz[:, None] - xyz[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    np.testing.assert_allclose(d.min(axis=1), 15.0, atol=2e-4)  # CSV has 4 decimals
    width, height = _png_size(tmp_path / "points.png")
    assert width > 800 and height > 600


def test_grid_in_metres_and_with_its_own_png_name(tmp_path, capsys):
    v, t = shapes.box((0.12, 0.08, 0.002), center=(0.06, 0.04, 0.001))
    part = write_mesh(tmp_path / "plate_m.stl", v, t)
    out, png = tmp_path / "p.csv", tmp_path / "look.png"
    args = ["-q", "grid", part, "-g", SMALL, "--units", "m", "--spacing", "0.02"]
    assert main([*args, "--out", str(out), "--png", str(png)]) == 0
    rows = [r.split(",") for r in out.read_text().splitlines()[1:]]
    x = sorted({float(r[1]) for r in rows})
    assert x == pytest.approx([0.01, 0.03, 0.05, 0.07, 0.09, 0.11])  # metres, centred
    assert png.exists() and not (tmp_path / "p.png").exists()


def test_evaluate_prints_table_1_and_writes_table_and_scatter(tmp_path, capsys):
    table = tmp_path / "table.json"
    argv = ["evaluate", HEX, "-g", SMALL, "-m", SAMPLE, "--out", str(table)]
    assert main([*argv, "--plots", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    assert "Pearson r" in printed and "average" in printed and "hex_plate" in printed
    doc = json.loads(table.read_text())
    row = doc["rows"][0]
    assert row["part"] == "hex_plate" and row["gripper"] == "pad_small" and row["n"] == 53
    assert 0.9 < row["pearson_r"] < 1 and row["p_value"] < 1e-10
    assert 459 < row["max_overlap"] < 460  # the pad fits fully somewhere: 255 x 1.8 + a bit
    assert doc["average"]["pearson_r"] == row["pearson_r"]
    assert _png_size(tmp_path / "hex_plate_pad_small_scatter.png")[0] > 600
    assert _listing(tmp_path) == ["hex_plate_pad_small_scatter.png", "table.json"]


def test_evaluate_several_sets_gives_the_whole_table(tmp_path, capsys):
    md = tmp_path / "table.md"
    sets = [f"{HEX}:{SMALL}:{SAMPLE}", f"{HEX}:{CUPS}:{SAMPLE}"]
    assert main(["-q", "evaluate", *sets, "--out", str(md), "--no-plots"]) == 0
    rows = md.read_text().splitlines()
    assert len(rows) == 5 and rows[2].startswith("| hex_plate | pad_small | 53 |")
    assert rows[3].startswith("| hex_plate | cups_4 | 53 |") and rows[4].startswith("| average |")
    assert _listing(tmp_path) == ["table.md"]


def test_sets_given_with_set_options_and_colon_forms_together(tmp_path, capsys):
    csv = tmp_path / "m.csv"
    csv.write_bytes(Path(SAMPLE).read_bytes())
    md = tmp_path / "table.md"
    argv = ["-q", "evaluate", f"{HEX}:{SMALL}:{csv}", "--set", HEX, CUPS, str(csv)]
    assert main([*argv, "--out", str(md), "--no-plots"]) == 0
    rows = md.read_text().splitlines()
    assert rows[2].startswith("| hex_plate | pad_small | 53 |")
    assert rows[3].startswith("| hex_plate | cups_4 | 53 |") and rows[4].startswith("| average |")
    # --set alone, with a path holding ':' that the colon form could not take.
    odd = tmp_path / "rig:run 1.csv"
    odd.write_bytes(csv.read_bytes())
    argv = ["-q", "evaluate", "--set", HEX, SMALL, str(odd), "--out", str(md), "--no-plots"]
    assert main(argv) == 0
    assert md.read_text().splitlines()[2].startswith("| hex_plate | pad_small | 53 |")


@pytest.mark.parametrize(
    ("text", "triple"),
    [
        ("a.stl:g.toml:m.csv", ("a.stl", "g.toml", "m.csv")),
        ("/p/a.stl:/g/g.toml:/m/m.csv", ("/p/a.stl", "/g/g.toml", "/m/m.csv")),
        (r"C:\parts\a.stl:C:\g.toml:m.csv", (r"C:\parts\a.stl", r"C:\g.toml", "m.csv")),
        (r"a.stl:g.toml:D:\rig\m.csv", ("a.stl", "g.toml", r"D:\rig\m.csv")),
        ("c:/parts/a.stl:d:/g.toml:e:/m.csv", ("c:/parts/a.stl", "d:/g.toml", "e:/m.csv")),
    ],
)
def test_colon_form_takes_windows_drive_letters(text, triple):
    assert lab_cli.split_colon_set(text, "evaluate") == triple


@pytest.mark.parametrize(
    "text",
    [
        r"C:\parts\a.stl:g.toml",  # two paths, the first with a drive: not three fields
        "C:/g.toml:m.csv",  # a part called C, or a drive? refused rather than guessed
        "a.stl:g.toml:run:1.csv",  # a ':' inside a file name
        "a.stl::m.csv",
    ],
)
def test_ambiguous_colon_forms_are_refused_with_a_pointer_to_set(text):
    with pytest.raises(InvalidInputError, match="is not PART:GRIPPER:CSV") as info:
        lab_cli.split_colon_set(text, "evaluate")
    assert "--set PART GRIPPER CSV" in str(info.value) and "\n" not in str(info.value)


def test_a_drive_letter_colon_form_reaches_the_files(tmp_path, capsys, monkeypatch):
    """The drive-letter form end to end: on POSIX a folder named "C:" plays the drive."""
    drive = tmp_path / "C:"
    drive.mkdir()
    (drive / "m.csv").write_bytes(Path(SAMPLE).read_bytes())
    monkeypatch.chdir(tmp_path)
    argv = ["-q", "evaluate", f"{HEX}:{SMALL}:C:/m.csv", "--out", "t.json", "--no-plots"]
    assert main(argv) == 0
    row = json.loads((tmp_path / "t.json").read_text())["rows"][0]
    assert row["n"] == 53 and row["measurements"] == "C:/m.csv"


def test_an_output_that_is_an_input_is_refused_before_any_work(tmp_path, capsys):
    csv = tmp_path / "m.csv"
    csv.write_bytes(Path(SAMPLE).read_bytes())
    argv = ["evaluate", "--set", HEX, SMALL, str(csv), "--out", str(csv)]
    err = _lab_error(capsys, argv, tmp_path)
    assert "would overwrite the input" in err and csv.read_bytes() == Path(SAMPLE).read_bytes()
    argv = ["fit-weights", "--set", HEX, SMALL, str(csv), "--plot", str(csv)]
    assert "would overwrite the input" in _lab_error(capsys, argv, tmp_path)


def test_scatter_plots_are_named_after_the_measurement_files():
    sets = [("a.stl", "g/small.toml", "m/a.csv"), ("b.stl", "g/small.toml", "m/b.csv")]
    assert evaluate_cli._plot_paths(sets, None) == [
        Path("m/a_scatter.png"),
        Path("m/b_scatter.png"),
    ]
    # The same measurement file with two grippers: the names tell them apart.
    sets = [("a.stl", "g/small.toml", "m/a.csv"), ("a.stl", "g/large.toml", "m/a.csv")]
    assert evaluate_cli._plot_paths(sets, "plots") == [
        Path("plots/a_1_small_scatter.png"),
        Path("plots/a_2_large_scatter.png"),
    ]


def test_evaluate_csv_table_and_combined_heatmap(tmp_path, capsys):
    out = tmp_path / "t.csv"
    argv = ["-q", "evaluate", HEX, "-g", SMALL, "-m", SAMPLE, "--heatmap", "H_c"]
    assert main([*argv, "--out", str(out), "--no-plots"]) == 0
    header, row, average = out.read_text().splitlines()
    assert header.startswith("part,gripper,n,pearson_r,p_value,spearman_rho,max_pressure")
    assert row.split(",")[-2] == "H_c" and average.startswith("average,,53,")
    assert _listing(tmp_path) == ["t.csv"]
    # The name --heatmap took before still works, and means the same heatmap.
    again = tmp_path / "again.csv"
    argv[-1] = "combined"
    assert main([*argv, "--out", str(again), "--no-plots"]) == 0
    assert again.read_text() == out.read_text()


def _lab_error(capsys, argv, folder):
    before = _listing(folder)
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith("o3dgrasp: error: ") and err.count("\n") == 1, err
    assert _listing(folder) == before  # nothing written, not even a temporary file
    return err


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("", "m.csv: the file is empty"),
        ("x,y,z\n1,2,3\n", "m.csv:1: no pressure column"),
        ("id,y,p1\n1,2,3\n", "m.csv:1: no column 'x'"),
        ("x,y,p1\n0,0,300\n10,x,3\n", "m.csv:3: column 2 ('y'): 'x' is not a finite number"),
        ("x,y,p1\n30,20,300\n0,0,3\n15,20,300\n", "m.csv:3: columns x, y: the point (x=0, y=0)"),
        ("x,y,p1\n30,20,300\n500,0,3\n15,20,300\n", "lies outside view +z"),
    ],
)
def test_evaluate_bad_measurements_are_one_line_exit_2_and_no_output(tmp_path, capsys, text, words):
    f = tmp_path / "m.csv"
    f.write_text(text)
    argv = ["evaluate", HEX, "-g", SMALL, "-m", str(f), "--out", str(tmp_path / "t.md")]
    assert words in _lab_error(capsys, argv, tmp_path)


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["evaluate", HEX, "-g", SMALL], "give both --gripper and --measurements"),
        (["evaluate", HEX, HEX, "-g", SMALL, "-m", SAMPLE], "give one PART"),
        (["evaluate", f"{HEX}:{SMALL}"], "is not PART:GRIPPER:CSV"),
        (["evaluate"], "give a PART with --gripper and --measurements, or measurement sets"),
        (["evaluate", "--set", HEX, SMALL, ""], "--set needs three non-empty paths"),
        (["evaluate", HEX, "-g", SMALL, "-m", SAMPLE, "--out", "t.xlsx"], ".md, .csv or .json"),
        (["evaluate", HEX, "-g", SMALL, "-m", SAMPLE, "--view", "+x"], "view +x was discarded"),
        (["evaluate", HEX, "-g", SMALL, "-m", "nope.csv"], "nope.csv: no such measurement file"),
        (["grid", HEX, "-g", SMALL, "--spacing", "0", "--out", "p.csv"], "`--spacing` must be"),
        (["grid", HEX, "-g", SMALL, "--spacing", "500", "--out", "p.csv"], "no grid point"),
        (["grid", HEX, "-g", SMALL, "--out", "p.png"], "would overwrite the CSV"),
        (["fit-weights", f"{HEX}:{SMALL}:{SAMPLE}", "--max-weight", "-1"], "--max-weight"),
        (["fit-weights", f"{HEX}:{SMALL}:{SAMPLE}", "--start", "og=0,ow=0"], "og + ow > 0"),
    ],
)
def test_lab_usage_errors(tmp_path, capsys, monkeypatch, argv, words):
    monkeypatch.chdir(tmp_path)
    assert words in _lab_error(capsys, argv, tmp_path)


def test_unwritable_outputs_fail_before_any_work(tmp_path, capsys):
    missing = str(tmp_path / "no" / "such.csv")
    err = _lab_error(capsys, ["grid", HEX, "-g", SMALL, "--out", missing], tmp_path)
    assert "does not exist" in err
    argv = ["evaluate", HEX, "-g", SMALL, "-m", SAMPLE, "--plots", str(tmp_path / "none")]
    assert "does not exist" in _lab_error(capsys, argv, tmp_path)


def test_fit_weights_end_to_end(tmp_path, capsys):
    # A second measured part, made like the sample: pressure from the true H_o plus noise.
    from o3dgrasp import Settings, generate_grasps, load_gripper, load_part

    part = load_part(SLOTS)
    result = generate_grasps(part, load_gripper(SMALL), Settings())
    view = lab.find_view(result, "+z")
    grid = lab.grid_points(
        view, spacing_mm=15.0, extent_mm=lab.part_extent_mm(view, part.vertices_mm)
    )
    maps = result.grippers[0].heatmaps_of("+z")
    rng = np.random.default_rng(11)
    pressure = 400 * lab.bilinear(maps.H_og, grid.pixel_xy_mm, pixel_size_mm=1.0)
    pressure += rng.normal(0, 20, len(pressure))
    lines = lab.grid_csv(grid).splitlines()
    lines[0] += ",p1"
    lines[1:] = [f"{row},{p:.1f}" for row, p in zip(lines[1:], pressure, strict=True)]
    csv = tmp_path / "slots.csv"
    csv.write_text("\n".join(lines) + "\n")

    out = tmp_path / "fit.json"
    sets = [f"{HEX}:{SMALL}:{SAMPLE}", "--set", SLOTS, SMALL, str(csv)]
    assert main(["fit-weights", *sets, "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "leave-one-part-out mean r" in printed and "use: --weights og=1.8,ow=0.01" in printed
    assert "s: the map is the same at every measured point" in printed
    doc = json.loads(out.read_text())
    # Both parts are flat: H_s is 1 at every point, so w_s cannot matter and is held.
    assert doc["fitted"] == ["cog"] and doc["held"] == ["og", "ow", "s"]
    assert doc["no_effect"] == ["s"] and doc["weights"]["s"] == 0.5
    assert doc["mean_r_fitted"] >= doc["mean_r_start"] and doc["gain"] >= 0
    assert doc["start"] == {"og": 1.8, "ow": 0.01, "cog": 1.5, "s": 0.5}
    assert [s["name"] for s in doc["sets"]] == ["hex_plate/pad_small", "rect_plate_slots/pad_small"]
    assert all("r_left_out" in s and "left_out_weights" in s for s in doc["sets"])
    assert _png_size(tmp_path / "fit.png")[0] > 1000
    # The fitted weights go straight back into the other commands' --weights.
    assert Weights.parse(doc["weights_option"]).as_dict() == pytest.approx(doc["weights"], rel=1e-5)


def test_grasp_report_writes_every_view_of_the_selected_gripper(tmp_path, capsys):
    v, t = shapes.plate_with_holes((80, 50), holes=((25, 25, 12),))
    part = write_mesh(tmp_path / "small_plate.stl", v, t)
    report = tmp_path / "report"
    out = tmp_path / "g.json"
    assert main(["grasp", part, "-g", SMALL, "--report", str(report), "--out", str(out)]) == 0
    assert "wrote 4 PNGs to" in capsys.readouterr().out
    kept = [view["name"] for view in json.loads(out.read_text())["views"] if view["kept"]]
    assert kept == ["+z", "-z"]
    # Views spelled as projection.view_slug spells them (as in a recording's entity paths).
    assert _listing(report) == [
        "grasps_z_neg.png",
        "grasps_z_pos.png",
        "heatmaps_z_neg.png",
        "heatmaps_z_pos.png",
    ]
    for name in _listing(report):
        width, height = _png_size(report / name)
        assert width >= 900 and height >= 400
    # Written beside its target and renamed into place: nothing is left over.
    assert sorted(p.name for p in tmp_path.iterdir()) == ["g.json", "report", "small_plate.stl"]


def test_grasp_report_into_a_file_fails_before_any_work(tmp_path, capsys):
    blocker = tmp_path / "report"
    blocker.write_text("not a folder")
    argv = ["grasp", HEX, "-g", SMALL, "--report", str(blocker), "--out", str(tmp_path / "g.json")]
    assert "is not a folder" in _lab_error(capsys, argv, tmp_path)


def test_cli_heatmap_names_are_the_librarys():
    assert evaluate_cli.HEATMAP_NAMES == tuple(lab.HEATMAPS)


@pytest.mark.parametrize("command", ["grid", "evaluate", "fit-weights"])
def test_lab_help_imports_nothing_heavy(command):
    code = (
        "import sys, contextlib, io\n"
        "from o3dgrasp.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        f"    try: main([{command!r}, '--help'])\n"
        "    except SystemExit: pass\n"
        "heavy = [m for m in ('open3d', 'scipy', 'cv2', 'rerun', 'numpy', 'matplotlib')"
        " if m in sys.modules]\n"
        "print(heavy)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    assert out.strip() == "[]"


def test_missing_matplotlib_is_one_line_with_the_install_command(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib -> ImportError
    argv = ["grid", HEX, "-g", SMALL, "--out", str(tmp_path / "p.csv")]
    assert "pip install matplotlib" in _lab_error(capsys, argv, tmp_path)
    # Without figures the lab commands still work.
    argv = ["-q", "evaluate", HEX, "-g", SMALL, "-m", SAMPLE, "--no-plots"]
    assert main(argv) == 0
