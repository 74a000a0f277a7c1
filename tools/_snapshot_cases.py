"""The cases of tools/snapshot.py: what each category runs, and the inputs it writes.

Each ``take_CATEGORY(h)`` runs the program through ``h`` (a ``snapshot.Harness``: ``h.cli``
in this process, ``h.sub`` in a subprocess, cwd the checkout's root) and writes its files
under ``h.out / CATEGORY``.  In argument lists ``@OUT`` stands for the snapshot folder and
``@WORK`` for its ``_work`` folder (inputs the tool writes; not compared).
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

PARTS = ("bent_bracket", "card_guide", "hex_plate", "l_bracket", "narrow_strip",
         "plate_holes", "rect_plate_slots", "ribbed_plate")  # samples/parts/*.stl
GRIPPERS = ("cup_mesh", "cups_4", "magnet_rect", "pad_large", "pad_small")  # samples/grippers
#: Options that open more of the pipeline than the defaults do (for cups_4 and pad_small).
EXTRA_RUNS = {
    "angles": ["--angle-step", "30"],
    "paper": ["--cog", "projection", "--smoothness", "paper", "--views", "world"],
}
COMMANDS = ("grasp", "batch", "export", "grid", "evaluate", "fit-weights", "pick", "sources")
BIN = "0,0,0,450,330,150"
PICK = ["pick", "--scene", "samples/bin/scan.npy", "--poses", "samples/bin/POSES.json"]


_VERSION = re.compile(r'^[ \t]*"version": "[^"\\\n]*",?[ \t]*\r?\n', re.MULTILINE)


def strip_version(text: str) -> str:
    """The JSON text without its (first, top-level) ``"version": "..."`` entry line."""
    return _VERSION.sub("", text, count=1)


def _part(stem: str) -> str:
    return f"samples/parts/{stem}.stl"


def _gripper(stem: str) -> str:
    return f"samples/grippers/{stem}.toml"


def expand(h, argv: list[str]) -> list[str]:
    return [a.replace("@OUT", str(h.out)).replace("@WORK", str(h.work)) for a in argv]


# -- inputs ----------------------------------------------------------------------------------
FLANGED = """\
# A rect foam pad on a turned, offset flange, with a holder and a connector as its body.
name = "flanged"
kind = "vacuum"
compliance = 2.0
vacuum_kpa = 65.0
seal = "foam"
max_open_fraction = 0.1
flange_from_tcp = [[0.8660254, -0.5, 0, 10], [0.5, 0.8660254, 0, -5], [0, 0, 1, 120], [0, 0, 0, 1]]
approach_distance = 30.0
retreat_distance = 40.0

[[pads]]
shape = "rect"
width = 30.0
height = 16.0
angle = 10.0

[[body]]
shape = "cylinder"
diameter = 40.0
z_min = 6.0
z_max = 40.0

[[body]]
shape = "box"
width = 12.0
height = 10.0
x = 25.0
z_min = 15.0
z_max = 25.0
"""

TEXTS = {
    "flanged.toml": FLANGED,
    "electrostatic.toml": 'name = "estat"\nkind = "electrostatic"\ncompliance = 1.0\n\n'
    '[[pads]]\nshape = "circle"\ndiameter = 20.0\n',
    "bad_syntax.toml": 'name = "broken"\nkind = "vacuum"\n[[pads]\nshape = "circle"\n',
    "unknown_key.toml": 'name = "colourful"\ncolour = "red"\n\n[[pads]]\nshape = "circle"\n'
    "diameter = 20.0\n",
    "no_pads.toml": 'name = "nopads"\nkind = "vacuum"\ncompliance = 1.0\n',
    "magnet_vacuum.toml": 'name = "mv"\nkind = "magnetic"\nvacuum_kpa = 60.0\n'
    'holding_n_per_cm2 = 12.0\n\n[[pads]]\nshape = "rect"\nwidth = 40.0\nheight = 20.0\n',
    "bad_pad.toml": 'name = "badpad"\n\n[[pads]]\nshape = "hexagon"\ndiameter = 20.0\n',
    "empty.stl": "",
    "not_json.json": "{not json\n",
    "not_grasps.json": '{"units": "mm", "picks": []}\n',
    "manifest_bad.csv": "path,colour\n@ROOT/samples/parts/l_bracket.stl,red\n",
    "manifest_mass.csv": "path,mass\n@ROOT/samples/parts/l_bracket.stl,-1\n",
    "manifest.csv": "path,name,body,mass,density,source,grippers\n"
    "@ROOT/samples/parts/l_bracket.stl,bracket_light,,0.2,,,"
    "@ROOT/samples/grippers/cups_4.toml;@ROOT/samples/grippers/magnet_rect.toml\n"
    "@ROOT/samples/parts/two_bodies.step,,plate_a,,2.7,,\n"
    "damaged.stl,,,,,,\n"
    "@ROOT/samples/parts/narrow_strip.stl,strip,,,,mesh,\n",
}


def _poses(h, change=None) -> str:
    doc = json.loads((h.root / "samples/bin/POSES.json").read_text())
    for inst in doc["instances"]:
        inst["grasps"] = str(h.root / "samples/bin" / inst["grasps"])
    if change:
        change(doc)
    return json.dumps(doc, indent=1) + "\n"


def _scale(matrix, f):
    return [[v * f if i < 3 and j < 3 else v for j, v in enumerate(row)]
            for i, row in enumerate(matrix)]


def make_inputs(h) -> None:
    w, root = h.work, h.root
    for name, text in TEXTS.items():
        (w / name).write_text(text.replace("@ROOT", str(root)))
    stl = (root / _part("hex_plate")).read_bytes()
    (w / "damaged.stl").write_bytes(stl[: len(stl) // 2])
    shutil.copyfile(root / _part("l_bracket"), w / "victim.stl")
    shutil.copyfile(root / _gripper("pad_small"), w / "pad_copy.toml")
    shutil.copyfile(root / "samples/bin/l_bracket.json", w / "doc_copy.json")
    doc = json.loads((root / "samples/bin/l_bracket.json").read_text())
    grasp = doc["grippers"][0]["grasps"][1]
    grasp["matrix"] = _scale(grasp["matrix"], 2.0)
    (w / "nonrigid.json").write_text(json.dumps(doc, indent=1) + "\n")

    def instance(k, key, value):
        return lambda d: d["instances"][k].__setitem__(key, value)

    posed = {
        "poses_ok.json": None,
        "poses_nonrigid.json": lambda d: d["instances"][2].__setitem__(
            "world_from_object", _scale(d["instances"][2]["world_from_object"], 1.5)),
        "poses_shape.json": lambda d: d["instances"][1].__setitem__(
            "world_from_object", d["instances"][1]["world_from_object"][:3]),
        "poses_dup.json": instance(1, "id", "hex_covered"),
        "poses_units.json": lambda d: d.__setitem__("units", "km"),
        "poses_badgrasps.json": instance(0, "grasps", str(w / "not_json.json")),
        "poses_nograsps.json": instance(3, "grasps", str(w / "nope.json")),
    }
    for name, change in posed.items():
        (w / name).write_text(_poses(h, change))
    (w / "poses_bad.json").write_text('{"units": "mm", "instances": [\n')


# -- grasp -----------------------------------------------------------------------------------
GRASP_EXTRAS = {
    "hex_plate__cups_4__report": [
        _part("hex_plate"), "-g", _gripper("cups_4"), "--mass", "1.0", "--pixel-size", "2",
        "--report", "@OUT/grasp/hex_plate__cups_4__report"],
    "two_bodies_step__pad_large__plate_a": [
        "samples/parts/two_bodies.step", "--body", "plate_a", "-g", _gripper("pad_large")],
    "bent_bracket_step__cups_4__linear": [
        "samples/parts/bent_bracket.step", "-g", _gripper("cups_4"), "--source-option",
        "linear=0.05", "--pixel-size", "2"],
    "plate_holes_inch_step__magnet_rect": [
        "samples/parts/plate_holes_inch.step", "-g", _gripper("magnet_rect"), "--pixel-size",
        "2", "--body", "1"],
    "rect_plate_slots__options": [
        _part("rect_plate_slots"), "-g", _gripper("cups_4"), "-g", _gripper("magnet_rect"),
        "--max-grasps", "5", "--min-tolerance", "0.5", "--accel", "5", "--min-safety", "3",
        "--pick-tolerance", "0", "--weights", "og=1,s=1", "--overlap", "paper",
        "--approach-distance", "20", "--retreat-distance", "30", "--grid", "12x8",
        "--min-view-fraction", "0.3", "--show", "3"],
    "l_bracket__flanged__density": [
        _part("l_bracket"), "-g", "@WORK/flanged.toml", "-g", _gripper("pad_small"),
        "--density", "2.7", "--pixel-size", "2"],
}
#: --out - : the JSON goes to stdout (kept, version removed), the table to stderr.
GRASP_STDOUT = {"narrow_strip__pad_small__stdout": [
    _part("narrow_strip"), "-g", _gripper("pad_small"), "--mass", "0.1", "--out", "-"]}


def _grasp(h, name: str, argv: list[str], *, out: bool = True) -> None:
    target = h.out / "grasp" / f"{name}.json"
    target.parent.mkdir(parents=True, exist_ok=True)
    argv = ["grasp", *expand(h, argv), *(["--out", str(target)] if out else [])]
    code, stdout, stderr = h.must(h.cli(argv), argv)
    if out:
        h.keep_json(target)
    h.write(f"grasp/{name}.log", h.log(code, strip_version(stdout), stderr))


def take_grasp(h) -> None:
    for part in PARTS:
        for gripper in GRIPPERS:
            for label, extra in [("default", []), *EXTRA_RUNS.items()]:
                if label != "default" and gripper not in ("cups_4", "pad_small"):
                    continue
                _grasp(h, f"{part}__{gripper}__{label}",
                       [_part(part), "-g", _gripper(gripper), "--mass", "1.0", *extra])
    for name, argv in GRASP_EXTRAS.items():
        _grasp(h, name, argv)
    for name, argv in GRASP_STDOUT.items():
        _grasp(h, name, argv, out=False)


# -- pick ------------------------------------------------------------------------------------
PICK_RUNS = {
    "default": ["--bin", BIN],
    "tilt": ["--bin", BIN, "--max-tilt", "60", "--tolerance", "1.5", "--min-seen", "0.8"],
    "holds": ["--bin", BIN, "--allow-unknown-holds", "--gripper", "pad_small",
              "--approach-distance", "30"],
    "sensor_stdout": ["--sensor", "225,165,900", "--scan-pixel", "2.5", "--up", "+z"],
}


def take_pick(h) -> None:
    (h.out / "pick").mkdir(parents=True, exist_ok=True)
    for name, extra in PICK_RUNS.items():
        target = "-" if name.endswith("_stdout") else str(h.out / "pick" / f"{name}.json")
        argv = [*PICK, *extra, "--out", target]
        result = h.must(h.sub(argv), argv)
        if target != "-":
            h.rewrite(Path(target), h.norm)
        h.write(f"pick/{name}.log", h.log(*result))


# -- batch -----------------------------------------------------------------------------------
_CSV_FIELD = r'(?:[^,"\r\n]*|"(?:[^"]|"")*")'
_PROGRESS = r"^o3dgrasp batch: \d+/\d+ parts.*\n?"


def _batch_log(h, result) -> str:
    """The log: ``in N s`` of the summary and the (time-driven) progress lines normalised."""
    code, stdout, stderr = result
    stdout = h.vary(r"\bin [0-9.]+ s\b", "in <s> s", stdout)
    return h.log(code, stdout, h.vary(_PROGRESS, "", stderr, re.MULTILINE))


def _normalise_batch(h, folder: Path, columns: tuple[str, ...]) -> None:
    """A batch folder as stored: ``version`` out of the part JSONs, the *columns* normalised.

    ``catalogue.json`` records each output's size and SHA-256: a part JSON's hold its
    ``version`` (and a manifest's absolute paths), so they are normalised there too."""
    def catalogue(text: str) -> str:
        for column in (*columns, "size", "sha256"):
            text = h.vary(rf'("{column}": )("[^"]*"|[-+0-9.eE]+)', rf"\1<{column}>", text)
        return h.norm(text)

    for p in folder.glob("*.json"):
        h.rewrite(p, catalogue if p.name == "catalogue.json" else
                  lambda text: h.norm(strip_version(text)))
    def csv(text: str) -> str:
        head, newline, rows = text.partition("\n")
        for column in columns:
            k = head.rstrip("\r").split(",").index(column)
            rows = h.vary(rf"^((?:{_CSV_FIELD},){{{k}}})[^,\r\n]*", rf"\1<{column}>", rows,
                          re.MULTILINE)
        return h.norm(head + newline + rows)

    h.rewrite(folder / "catalogue.csv", csv)
    row_end = "</td><td></td></tr>"  # a row's last number is its seconds
    h.rewrite(folder / "index.html", lambda text: h.norm(h.vary(
        rf'<td class="num">[0-9.]+{row_end}', f'<td class="num"><seconds>{row_end}', text)))


def take_batch(h) -> None:
    b = h.out / "batch"
    b.mkdir(parents=True, exist_ok=True)
    common = ["--workers", "1", "--pixel-size", "2"]
    argv = ["batch", "samples/parts", "-g", _gripper("pad_small"), "--out-dir", str(b / "run"),
            *common]
    h.write("batch/run.log", _batch_log(h, h.must(h.sub(argv), argv)))
    shutil.copytree(b / "run", b / "rerun")  # a re-run: every part's output is current
    argv = ["batch", "samples/parts", "-g", _gripper("pad_small"), "--out-dir",
            str(b / "rerun"), *common]
    h.write("batch/rerun.log", _batch_log(h, h.must(h.sub(argv), argv)))
    argv = ["batch", str(h.work / "manifest.csv"), "-g", _gripper("pad_small"), "--out-dir",
            str(b / "manifest"), *common]
    h.write("batch/manifest.log", _batch_log(h, h.must(h.sub(argv), argv, expect=1)))
    _normalise_batch(h, b / "run", ("seconds",))
    _normalise_batch(h, b / "rerun", ("seconds",))
    # The manifest names its parts by absolute paths, which its digests hash: they differ
    # from one checkout (and snapshot folder) to the next.
    _normalise_batch(h, b / "manifest", ("seconds", "digest"))


# -- export ----------------------------------------------------------------------------------
EXPORTS = {
    "ros-posearray.yaml": ["-f", "ros-posearray"],
    "ros-posearray_ros1_frame.yaml": ["-f", "ros-posearray", "--ros", "1", "--frame", "part"],
    "moveit-grasps.yaml": ["-f", "moveit-grasps"],
    "moveit-grasps_cups_4.yaml": ["-f", "moveit-grasps", "-g", "cups_4"],
    "moveit-grasps_flanged_ros1.yaml": ["-f", "moveit-grasps", "-g", "flanged", "--ros", "1",
                                        "--frame", "part", "--flange-link", "flange"],
    "graspgen.json": ["-f", "graspgen"],
    "graspgen_flanged.json": ["-f", "graspgen", "-g", "flanged"],
    "csv_decimals.csv": ["-f", "csv", "--units", "mm", "--decimals", "3", "--max-grasps", "5"],
    "csv.csv": ["-f", "csv"],
    "csv_cups_4.csv": ["-f", "csv", "-g", "cups_4"],
    "csv_abb.csv": ["-f", "csv", "--units", "mm", "--rotation", "quat-wxyz"],
    "csv_ur.csv": ["-f", "csv", "--rotation", "rotvec", "-g", "flanged"],
    "csv_kuka.csv": ["-f", "csv", "--units", "mm", "--rotation", "euler-zyx-deg",
                     "-g", "flanged"],
    "csv_stdout": ["--format", "csv", "--units", "mm", "--rotation", "quat-xyzw", "-g", "cups_4",
                   "--out", "-"],
    "ros-posearray_stdout": ["-f", "ros-posearray", "-g", "flanged", "--out", "-"],
}


def take_export(h) -> None:
    e = h.out / "export"
    e.mkdir(parents=True, exist_ok=True)
    doc = h.work / "export_doc.json"
    argv = ["grasp", _part("l_bracket"), "-g", _gripper("cups_4"), "-g",
            str(h.work / "flanged.toml"), "--mass", "0.5", "--pixel-size", "2", "--out", str(doc)]
    h.must(h.cli(argv), argv)
    shutil.copyfile(doc, e / "doc.json")
    h.keep_json(e / "doc.json")
    for name, options in EXPORTS.items():
        stdout = name.endswith("_stdout")
        argv = ["export", str(doc), *options, *([] if stdout else ["--out", str(e / name)])]
        result = h.must(h.sub(argv), argv)
        if not stdout:
            h.rewrite(e / name, h.norm)
        h.write(f"export/{name.rsplit('.', 1)[0]}.log", h.log(*result))


# -- help ------------------------------------------------------------------------------------
def take_help(h) -> None:
    h.write("help/o3dgrasp.txt", h.log(*h.sub(["--help"])))
    for command in COMMANDS:
        h.write(f"help/{command}.txt", h.log(*h.sub([command, "--help"])))
    h.write("help/sources-output.txt", h.version(h.log(*h.sub(["sources"]))))


# -- errors ----------------------------------------------------------------------------------
_G = ["-g", _gripper("pad_small")]
_L = _part("l_bracket")
_POSES = ["pick", "--scene", "samples/bin/scan.npy", "--bin", BIN, "--poses"]
ERRORS = {
    "no-command": [],
    "unknown-command": ["frobnicate"],
    "grasp-no-gripper": ["grasp", _L],
    "grasp-missing-part": ["grasp", "samples/parts/nope.stl", *_G],
    "grasp-missing-gripper": ["grasp", _L, "-g", "samples/grippers/nope.toml"],
    "grasp-electrostatic": ["grasp", _L, "-g", "@WORK/electrostatic.toml"],
    "grasp-bad-toml": ["grasp", _L, "-g", "@WORK/bad_syntax.toml"],
    "grasp-unknown-key": ["grasp", _L, "-g", "@WORK/unknown_key.toml"],
    "grasp-no-pads": ["grasp", _L, "-g", "@WORK/no_pads.toml"],
    "grasp-magnet-vacuum": ["grasp", _L, "-g", "@WORK/magnet_vacuum.toml"],
    "grasp-bad-pad-shape": ["grasp", _L, "-g", "@WORK/bad_pad.toml"],
    "grasp-damaged-mesh": ["grasp", "@WORK/damaged.stl", *_G],
    "grasp-empty-file": ["grasp", "@WORK/empty.stl", *_G],
    "grasp-bad-units": ["grasp", _L, *_G, "--units", "km"],
    "grasp-units-contradict-step": ["grasp", "samples/parts/plate_holes_inch.step", *_G,
                                    "--units", "mm"],
    "grasp-out-onto-part": ["grasp", "@WORK/victim.stl", *_G, "--out", "@WORK/victim.stl"],
    "grasp-out-onto-gripper": ["grasp", _L, "-g", "@WORK/pad_copy.toml", "--out",
                               "@WORK/pad_copy.toml"],
    "grasp-out-folder": ["grasp", _L, *_G, "--out", "@WORK"],
    "grasp-out-dev-full": ["grasp", _L, *_G, "--out", "/dev/full"],
    "grasp-same-outputs": ["grasp", _L, *_G, "--out", "@WORK/x.json", "--rrd", "@WORK/x.json"],
    "grasp-pixel-too-coarse": ["grasp", _L, *_G, "--pixel-size", "20"],
    "grasp-pixel-not-number": ["grasp", _L, *_G, "--pixel-size", "fine"],
    "grasp-bad-weights": ["grasp", _L, *_G, "--weights", "foo=1"],
    "grasp-bad-grid": ["grasp", _L, *_G, "--grid", "12x"],
    "grasp-bad-views": ["grasp", _L, *_G, "--views", "diagonal"],
    "grasp-multibody-no-body": ["grasp", "samples/parts/two_bodies.step", *_G],
    "grasp-unknown-body": ["grasp", "samples/parts/two_bodies.step", *_G, "--body", "nope"],
    "grasp-unknown-source": ["grasp", _L, *_G, "--source", "nope"],
    "grasp-bad-source-option": ["grasp", _L, *_G, "--source-option", "nokey"],
    "grasp-negative-mass": ["grasp", _L, *_G, "--mass", "-1"],
    "export-missing": ["export", "@WORK/nope.json", "-f", "csv", "--out", "@WORK/x.csv"],
    "export-not-json": ["export", "@WORK/not_json.json", "-f", "csv", "--out", "@WORK/x.csv"],
    "export-not-grasps": ["export", "@WORK/not_grasps.json", "-f", "csv", "--out",
                          "@WORK/x.csv"],
    "export-ros-in-mm": ["export", "@WORK/export_doc.json", "-f", "ros-posearray", "--units",
                         "mm", "--out", "@WORK/never.yaml"],
    "export-nonrigid": ["export", "@WORK/nonrigid.json", "-f", "ros-posearray", "--out",
                        "@WORK/x.yaml"],
    "export-unknown-gripper": ["export", "samples/bin/l_bracket.json", "-f", "csv", "-g", "nope",
                               "--out", "@WORK/x.csv"],
    "export-bad-format": ["export", "samples/bin/l_bracket.json", "-f", "yaml", "--out",
                          "@WORK/x.yaml"],
    "export-bad-rotation": ["export", "samples/bin/l_bracket.json", "-f", "csv", "--rotation",
                            "euler", "--out", "@WORK/x.csv"],
    "export-bad-units": ["export", "samples/bin/l_bracket.json", "-f", "csv", "--units", "in",
                         "--out", "@WORK/x.csv"],
    "export-out-onto-input": ["export", "@WORK/doc_copy.json", "-f", "csv", "--out",
                              "@WORK/doc_copy.json"],
    "export-no-out": ["export", "samples/bin/l_bracket.json", "-f", "csv"],
    "pick-poses-nonrigid": [*_POSES, "@WORK/poses_nonrigid.json"],
    "pick-poses-bad-shape": [*_POSES, "@WORK/poses_shape.json"],
    "pick-poses-not-json": [*_POSES, "@WORK/poses_bad.json"],
    "pick-poses-duplicate-id": [*_POSES, "@WORK/poses_dup.json"],
    "pick-poses-bad-units": [*_POSES, "@WORK/poses_units.json"],
    "pick-grasps-not-json": [*_POSES, "@WORK/poses_badgrasps.json"],
    "pick-grasps-missing": [*_POSES, "@WORK/poses_nograsps.json"],
    "pick-missing-scene": ["pick", "--scene", "@WORK/nope.npy", "--poses", "@WORK/poses_ok.json"],
    "pick-bad-bin": ["pick", "--scene", "samples/bin/scan.npy", "--poses", "@WORK/poses_ok.json",
                     "--bin", "0,0,0,-1,330,150"],
    "pick-unknown-gripper": [*_POSES, "@WORK/poses_ok.json", "--gripper", "nope"],
    "pick-bad-up": [*_POSES, "@WORK/poses_ok.json", "--up", "sideways"],
    "pick-out-onto-poses": [*_POSES, "@WORK/poses_ok.json", "--out", "@WORK/poses_ok.json"],
    "batch-missing-catalogue": ["batch", "@WORK/nope", *_G, "--out-dir", "@WORK/b"],
    "batch-manifest-unknown-column": ["batch", "@WORK/manifest_bad.csv", *_G, "--out-dir",
                                      "@WORK/b"],
    "batch-manifest-bad-mass": ["batch", "@WORK/manifest_mass.csv", *_G, "--out-dir", "@WORK/b"],
    "evaluate-not-three-paths": ["evaluate", "a.stl:b.toml"],
    "grid-missing-part": ["grid", "samples/parts/nope.stl", *_G, "--out", "@WORK/g.csv"],
}


def take_errors(h) -> None:
    for name, argv in ERRORS.items():
        h.write(f"errors/{name}.txt", h.log(*h.sub(expand(h, argv), timeout=120)))


# -- recording -------------------------------------------------------------------------------
def take_recording(h) -> None:
    for part in PARTS:
        rrd = h.work / f"{part}.rrd"
        argv = ["-q", "grasp", _part(part), "-g", _gripper("cups_4"), "-g", _gripper("pad_small"),
                "--mass", "1.0", "--rrd", str(rrd)]
        h.must(h.cli(argv), argv)
        h.keep_recording(rrd, part)
    rrd = h.work / "l_bracket_flanged.rrd"
    argv = ["-q", "grasp", _L, "-g", str(h.work / "flanged.toml"), "--mass", "0.5",
            "--pixel-size", "2", "--rrd-grasps", "3", "--rrd", str(rrd)]
    h.must(h.cli(argv), argv)
    h.keep_recording(rrd, "l_bracket_flanged")
    rrd = h.work / "pick.rrd"
    argv = ["-q", *PICK, "--bin", BIN, "--rrd", str(rrd)]
    h.must(h.sub(argv), argv)
    h.keep_recording(rrd, "pick")
