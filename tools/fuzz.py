"""Fuzz o3dgrasp's file readers with hostile inputs, each case in a child process.

Every case starts from a small valid file of one format (written here, or a sample
file), is damaged by one mutation (random bytes, truncation at a random offset, flipped
bytes, mutated numbers, mutated lines, a soup of the format's own words), and is handed
to o3dgrasp in a child process.  A case passes when the child ends with exit code 0 or 2,
prints no traceback, and an error is one line that names the file.  A signal (a native
reader's segmentation fault), a hang, any other exit code or a traceback is a finding.

    python tools/fuzz.py --cases 40 --seed 1                 # every format, the real CLI
    python tools/fuzz.py --mode read --cases 500 obj ply_mesh  # readers only, many cases
    python tools/fuzz.py --list
    python tools/fuzz.py --cases 200 --keep /tmp/fuzz_found  # keep each failing input

``--mode cli`` runs ``python -m o3dgrasp grasp/evaluate`` per case (slow, the whole
pipeline).  ``--mode read`` runs many cases in one long-lived child (``load_bodies``
with the scan pipeline, ``load_gripper``, ``read_measurements``), restarted when a case
kills it, so a crash still points at its case; ``--readers-only`` stops a part file
after its reader.  tests/test_fuzz.py runs a bounded, seeded sample of both.
"""

from __future__ import annotations

import argparse
import base64
import json
import os
import random
import re
import selectors
import struct
import subprocess
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "samples"
PAD = SAMPLES / "grippers/pad_small.toml"
PLATE = SAMPLES / "parts/plate_holes.stl"
HEX_PLATE = SAMPLES / "parts/hex_plate.stl"

# --------------------------------------------------------------------------- seed files

_BOX_SIZE = (40.0, 30.0, 2.0)
_BOX_QUADS = [  # outward, counter-clockwise seen from outside
    (0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7),
]


def _box() -> tuple[list[tuple[float, float, float]], list[tuple[int, int, int]]]:
    sx, sy, sz = _BOX_SIZE
    v = [(x, y, z) for z in (0.0, sz) for x, y in ((0, 0), (sx, 0), (sx, sy), (0, sy))]
    t = [tri for a, b, c, d in _BOX_QUADS for tri in ((a, b, c), (a, c, d))]
    return v, t


def _normal(v, tri) -> tuple[float, float, float]:
    a, b, c = (v[i] for i in tri)
    u = [b[k] - a[k] for k in range(3)]
    w = [c[k] - a[k] for k in range(3)]
    n = (u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0])
    length = sum(x * x for x in n) ** 0.5 or 1.0
    return tuple(x / length for x in n)


def stl_binary() -> bytes:
    v, t = _box()
    out = bytearray(b"o3dgrasp fuzz seed".ljust(80, b" ") + struct.pack("<I", len(t)))
    for tri in t:
        out += struct.pack("<3f", *_normal(v, tri))
        for i in tri:
            out += struct.pack("<3f", *v[i])
        out += b"\0\0"
    return bytes(out)


def stl_ascii() -> bytes:
    v, t = _box()
    lines = ["solid box"]
    for tri in t:
        lines += [" facet normal {:g} {:g} {:g}".format(*_normal(v, tri)), "  outer loop"]
        lines += ["   vertex {:g} {:g} {:g}".format(*v[i]) for i in tri]
        lines += ["  endloop", " endfacet"]
    return ("\n".join(lines + ["endsolid box"]) + "\n").encode()


def obj() -> bytes:
    v, _ = _box()
    lines = ["# box", "mtllib box.mtl", "o box", "g plate"]
    lines += ["v {:g} {:g} {:g}".format(*p) for p in v]
    lines += ["vt 0 0", "vt 1 0", "vt 1 1", "vn 0 0 -1", "vn 0 0 1", "usemtl steel", "s off"]
    for k, quad in enumerate(_BOX_QUADS):  # quads, in the three spellings
        forms = ("{}", "{}/1", "{}//2", "{}/2/1")
        lines.append("f " + " ".join(forms[k % 4].format(i + 1) for i in quad))
    return ("\n".join(lines) + "\n").encode()


def _ply_header(fmt: str, vertex_props: list[str], counts: dict[str, int], *, face: bool) -> str:
    lines = ["ply", f"format {fmt} 1.0", "comment o3dgrasp fuzz seed"]
    lines.append(f"element vertex {counts['vertex']}")
    lines += [f"property float {p}" for p in vertex_props]
    if face:
        lines += [f"element face {counts['face']}", "property list uchar int vertex_indices"]
    return "\n".join(lines + ["end_header"]) + "\n"


def ply_mesh() -> bytes:
    v, t = _box()
    head = _ply_header("binary_little_endian", ["x", "y", "z"], {"vertex": 8, "face": 12}, face=True)
    body = b"".join(struct.pack("<3f", *p) for p in v)
    body += b"".join(struct.pack("<B3i", 3, *tri) for tri in t)
    return head.encode() + body


def ply_mesh_ascii() -> bytes:
    v, t = _box()
    head = _ply_header("ascii", ["x", "y", "z"], {"vertex": 8, "face": 12}, face=True)
    body = "".join("{:g} {:g} {:g}\n".format(*p) for p in v)
    body += "".join("3 {} {} {}\n".format(*tri) for tri in t)
    return (head + body).encode()


def off() -> bytes:
    v, _ = _box()
    lines = ["OFF", "# box", f"{len(v)} {len(_BOX_QUADS)} 0"]
    lines += ["{:g} {:g} {:g}".format(*p) for p in v]
    lines += ["4 " + " ".join(str(i) for i in quad) for quad in _BOX_QUADS]
    return ("\n".join(lines) + "\n").encode()


def _gltf_parts() -> tuple[dict, bytes]:
    v, t = _box()
    positions = b"".join(struct.pack("<3f", *p) for p in v)
    indices = b"".join(struct.pack("<3I", *tri) for tri in t)
    doc = {
        "asset": {"version": "2.0", "generator": "o3dgrasp fuzz"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "translation": [1.0, 2.0, 0.0]}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1, "mode": 4}]}],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": len(v), "type": "VEC3",
             "min": [0.0, 0.0, 0.0], "max": list(_BOX_SIZE)},
            {"bufferView": 1, "componentType": 5125, "count": 3 * len(t), "type": "SCALAR"},
        ],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": len(positions), "target": 34962},
            {"buffer": 0, "byteOffset": len(positions), "byteLength": len(indices),
             "target": 34963},
        ],
        "buffers": [{"byteLength": len(positions) + len(indices)}],
    }
    return doc, positions + indices


def glb() -> bytes:
    doc, binary = _gltf_parts()
    text = json.dumps(doc, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 4)
    binary += b"\0" * (-len(binary) % 4)
    chunks = struct.pack("<I4s", len(text), b"JSON") + text
    chunks += struct.pack("<I4s", len(binary), b"BIN\0") + binary
    return struct.pack("<4sII", b"glTF", 2, 12 + len(chunks)) + chunks


def gltf() -> bytes:
    doc, binary = _gltf_parts()
    uri = "data:application/octet-stream;base64," + base64.b64encode(binary).decode()
    doc["buffers"][0]["uri"] = uri
    return json.dumps(doc, indent=1).encode()


def _scan() -> list[tuple[float, float, float]]:
    """A 24 x 16 mm patch, 1 mm apart, gently curved (enough for the point-cloud source)."""
    rng = random.Random(7)
    return [
        (x + 0.1 * rng.random(), y + 0.1 * rng.random(), 0.02 * (x % 5) + 0.01 * rng.random())
        for y in range(16)
        for x in range(24)
    ]


def ply_cloud() -> bytes:
    pts = _scan()
    head = _ply_header(
        "binary_little_endian", ["x", "y", "z", "nx", "ny", "nz"], {"vertex": len(pts)}, face=False
    )
    return head.encode() + b"".join(struct.pack("<6f", *p, 0, 0, 1) for p in pts)


def ply_cloud_ascii() -> bytes:
    pts = _scan()
    head = _ply_header("ascii", ["x", "y", "z"], {"vertex": len(pts)}, face=False)
    return (head + "".join("{:.4f} {:.4f} {:.4f}\n".format(*p) for p in pts)).encode()


def _pcd_header(n: int, data: str) -> str:
    return (
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z\n"
        f"SIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {n}\nHEIGHT 1\n"
        f"VIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {data}\n"
    )


def pcd_ascii() -> bytes:
    pts = _scan()
    body = "".join("{:.4f} {:.4f} {:.4f}\n".format(*p) for p in pts)
    return (_pcd_header(len(pts), "ascii") + body).encode()


def pcd_binary() -> bytes:
    pts = _scan()
    body = b"".join(struct.pack("<3f", *p) for p in pts)
    return _pcd_header(len(pts), "binary").encode() + body


def pcd_compressed() -> bytes:
    """binary_compressed: field-major data, LZF-compressed (here as literal runs only)."""
    pts = _scan()
    raw = b"".join(struct.pack(f"<{len(pts)}f", *(p[k] for p in pts)) for k in range(3))
    packed = b"".join(bytes([len(raw[i:i + 32]) - 1]) + raw[i:i + 32]
                      for i in range(0, len(raw), 32))
    body = struct.pack("<II", len(packed), len(raw)) + packed
    return _pcd_header(len(pts), "binary_compressed").encode() + body


def xyz() -> bytes:
    return "".join("{:.4f} {:.4f} {:.4f}\n".format(*p) for p in _scan()).encode()


def xyzn() -> bytes:
    return "".join("{:.4f} {:.4f} {:.4f} 0 0 1\n".format(*p) for p in _scan()).encode()


def pts() -> bytes:
    points = _scan()
    lines = [str(len(points))] + ["{:.4f} {:.4f} {:.4f} 10 128 128 128".format(*p)
                                  for p in points]
    return ("\n".join(lines) + "\n").encode()


def npy() -> bytes:
    points = _scan()
    header = f"{{'descr': '<f8', 'fortran_order': False, 'shape': ({len(points)}, 3), }}"
    header = header.ljust(117) + "\n"
    body = b"".join(struct.pack("<3d", *p) for p in points)
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header.encode() + body


def _sample(path: Path) -> Callable[[], bytes]:
    return lambda: path.read_bytes()


@dataclass(frozen=True, slots=True)
class Format:
    """One kind of input: its suffix, what reads it, and its valid seed files."""

    name: str
    suffix: str
    kind: str  # "part", "gripper" or "csv"
    seeds: tuple[Callable[[], bytes], ...]
    text: bool


FORMATS: dict[str, Format] = {
    f.name: f
    for f in [
        Format("stl_binary", ".stl", "part", (stl_binary, _sample(SAMPLES / "parts/l_bracket.stl")),
               False),
        Format("stl_ascii", ".stl", "part", (stl_ascii,), True),
        Format("obj", ".obj", "part", (obj,), True),
        Format("ply_mesh", ".ply", "part", (ply_mesh,), False),
        Format("ply_mesh_ascii", ".ply", "part", (ply_mesh_ascii,), True),
        Format("off", ".off", "part", (off,), True),
        Format("glb", ".glb", "part", (glb,), False),
        Format("gltf", ".gltf", "part", (gltf,), True),
        Format("ply_cloud", ".ply", "part", (ply_cloud,), False),
        Format("ply_cloud_ascii", ".ply", "part", (ply_cloud_ascii,), True),
        Format("pcd_ascii", ".pcd", "part", (pcd_ascii,), True),
        Format("pcd_binary", ".pcd", "part", (pcd_binary,), False),
        Format("pcd_compressed", ".pcd", "part", (pcd_compressed,), False),
        Format("xyz", ".xyz", "part", (xyz,), True),
        Format("xyzn", ".xyzn", "part", (xyzn,), True),
        Format("pts", ".pts", "part", (pts,), True),
        Format("npy", ".npy", "part", (npy,), False),
        Format("gripper", ".toml", "gripper",
               tuple(_sample(p) for p in sorted((SAMPLES / "grippers").glob("*.toml"))), True),
        Format("csv", ".csv", "csv", (_sample(SAMPLES / "measurements/hex_plate_pad_small.csv"),),
               True),
    ]
}

# ------------------------------------------------------------------------------ mutations

_HOSTILE_NUMBERS = [
    b"nan", b"-nan", b"inf", b"-inf", b"1e309", b"-1e309", b"1e-320", b"0", b"-0", b"-1",
    b"-2", b"255", b"256", b"65536", b"2147483647", b"2147483648", b"4294967295",
    b"4294967296", b"-2147483649", b"18446744073709551616", b"99999999999999999999999",
    b"0x10", b"1,5", b"1.2.3", b"", b"+", b"-", b"e", b"1e", b"a", b"1_000", b"\xff",
]
_HOSTILE_WORDS = [0, 1, 0xFF, 0x7FFFFFFF, 0x80000000, 0xFFFFFFFF, 0x7FC00000, 0x7F800000,
                  0x3F800000, 0x00800000, 0x0000FFFF, 0x10000000]
_NUMBER = re.compile(rb"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def _random_bytes(data: bytes, rng: random.Random) -> bytes:
    return rng.randbytes(rng.choice([1, 7, 84, 100, 500, 2048, 5000]))


def _header_then_random(data: bytes, rng: random.Random) -> bytes:
    keep = rng.randint(1, min(len(data), 400))
    return data[:keep] + rng.randbytes(rng.randint(0, 2000))


def _truncate(data: bytes, rng: random.Random) -> bytes:
    return data[: rng.randrange(0, len(data))]


def _flip_bytes(data: bytes, rng: random.Random) -> bytes:
    out = bytearray(data)
    for _ in range(rng.choice([1, 2, 5, 20])):
        out[rng.randrange(len(out))] = rng.randrange(256)
    return bytes(out)


def _overwrite_words(data: bytes, rng: random.Random) -> bytes:
    out = bytearray(data)
    for _ in range(rng.choice([1, 2, 4])):
        at = rng.randrange(0, max(1, len(out) - 4))
        out[at:at + 4] = struct.pack("<I", rng.choice(_HOSTILE_WORDS))
    return bytes(out[: len(data)])


def _mutate_numbers(data: bytes, rng: random.Random) -> bytes:
    spans = [m.span() for m in _NUMBER.finditer(data)]
    if not spans:
        return _flip_bytes(data, rng)
    chosen = sorted(rng.sample(spans, min(len(spans), rng.choice([1, 2, 3, 8]))), reverse=True)
    out = data
    for start, end in chosen:
        out = out[:start] + rng.choice(_HOSTILE_NUMBERS) + out[end:]
    return out


def _mutate_lines(data: bytes, rng: random.Random) -> bytes:
    lines = data.split(b"\n")
    for _ in range(rng.choice([1, 2, 4])):
        i = rng.randrange(len(lines))
        op = rng.choice(["delete", "duplicate", "swap", "garbage", "split", "repeat"])
        if op == "delete" and len(lines) > 1:
            del lines[i]
        elif op == "duplicate":
            lines.insert(i, lines[i])
        elif op == "swap":
            j = rng.randrange(len(lines))
            lines[i], lines[j] = lines[j], lines[i]
        elif op == "garbage":
            lines.insert(i, rng.choice([b"garbage line", b"v a b c", b"f 1 2", b"f 0 0 0",
                                        b"f -99 1 2", b"element vertex -1", b"end_header",
                                        b"DATA ascii", b"\x00\x00", rng.randbytes(12)]))
        elif op == "split":
            lines[i : i + 1] = lines[i].split(b" ", 1)
        elif op == "repeat":
            lines.extend([lines[i]] * rng.choice([10, 1000]))
    return b"\n".join(lines)


def _word_soup(data: bytes, rng: random.Random) -> bytes:
    """Lines made of the seed's own words and hostile numbers, in random order."""
    words = data.split() or [b"x"]
    lines = []
    for _ in range(rng.randint(1, 60)):
        n = rng.randint(1, 7)
        line = [rng.choice(words) if rng.random() < 0.7 else rng.choice(_HOSTILE_NUMBERS)
                for _ in range(n)]
        lines.append(b" ".join(line))
    head = data.split(b"\n", 1)[0] if rng.random() < 0.5 else b""
    return b"\n".join([head, *lines]) + b"\n"


MUTATIONS: dict[str, Callable[[bytes, random.Random], bytes]] = {
    "random": _random_bytes,
    "header+random": _header_then_random,
    "truncate": _truncate,
    "flip": _flip_bytes,
    "words": _overwrite_words,
    "numbers": _mutate_numbers,
    "lines": _mutate_lines,
    "soup": _word_soup,
}


@dataclass(frozen=True, slots=True)
class Case:
    """One hostile input: which format and mutation made it, and where it is."""

    index: int
    format: str
    mutation: str
    path: Path


def make_cases(
    folder: Path,
    formats: Iterable[str],
    cases_per_format: int,
    *,
    seed: int,
    mutations: Iterable[str] = tuple(MUTATIONS),
) -> list[Case]:
    """Write *cases_per_format* mutated files per format into *folder* (deterministic).

    The first cases of a format take the *mutations* in turn, the rest at random.
    """
    folder.mkdir(parents=True, exist_ok=True)
    mutations = list(mutations)
    out: list[Case] = []
    for name in formats:
        fmt = FORMATS[name]
        rng = random.Random(f"{seed}:{name}")
        seeds = [s() for s in fmt.seeds]
        for k in range(cases_per_format):
            mutation = mutations[k] if k < len(mutations) else rng.choice(mutations)
            data = MUTATIONS[mutation](rng.choice(seeds), rng)
            out.append(_write_case(folder / f"{name}_{k:04d}", fmt, data,
                                   index=len(out), mutation=mutation))
    return out


def seed_cases(folder: Path, formats: Iterable[str]) -> list[Case]:
    """Every valid seed file of *formats*, unchanged (each must read)."""
    out: list[Case] = []
    for name in formats:
        fmt = FORMATS[name]
        for k, make in enumerate(fmt.seeds):
            out.append(_write_case(folder / f"{name}_seed{k}", fmt, make(),
                                   index=len(out), mutation="none"))
    return out


def _write_case(case_dir: Path, fmt: Format, data: bytes, *, index: int, mutation: str) -> Case:
    case_dir.mkdir(parents=True, exist_ok=True)
    path = case_dir / f"case{fmt.suffix}"
    path.write_bytes(data)
    if fmt.kind == "gripper":  # a gripper that names its mesh finds it beside it
        (case_dir / "cup_mesh.stl").write_bytes((SAMPLES / "grippers/cup_mesh.stl").read_bytes())
    return Case(index, fmt.name, mutation, path)


# ---------------------------------------------------------------------------- verdicts

@dataclass(frozen=True, slots=True)
class Outcome:
    case: Case
    verdict: str  # "ok", "error" (a clean exit 2) or a finding
    detail: str = ""

    @property
    def passed(self) -> bool:
        return self.verdict in ("ok", "error")


def judge(case: Case, returncode: int | None, *, stdout: str, stderr: str) -> Outcome:
    """Classify a finished CLI run (None: it hung and was killed)."""
    if returncode is None:
        return Outcome(case, "hang", "killed after the time limit")
    if returncode < 0 or returncode >= 128:
        signal = -returncode if returncode < 0 else returncode - 128
        return Outcome(case, f"signal {signal}", _last_line(stderr))
    if "Traceback" in stdout or "Traceback" in stderr:
        return Outcome(case, "traceback", _last_line(stderr))
    if returncode not in (0, 2):
        return Outcome(case, f"exit {returncode}", _last_line(stderr))
    # Native readers' own console lines (an o3dgrasp error may quote them, that is fine).
    noise = [line for line in (stdout + "\n" + stderr).splitlines()
             if line.lstrip().startswith(("[Open3D", "RPly")) or "Assimp" in line
             and not line.startswith("o3dgrasp:")]
    if noise:
        return Outcome(case, "native chatter", noise[0][:200])
    if returncode == 2:
        errors = [line for line in stderr.splitlines() if line.strip()]
        if len(errors) != 1 or not errors[0].startswith("o3dgrasp: error:"):
            return Outcome(case, "not one line", " | ".join(errors)[:300])
        if case.path.name not in errors[0] and case.path.parent.name not in errors[0]:
            return Outcome(case, "file not named", errors[0][:300])
        return Outcome(case, "error", errors[0][:300])
    return Outcome(case, "ok")


def _last_line(text: str) -> str:
    lines = [line for line in text.splitlines() if line.strip()]
    return lines[-1][:300] if lines else ""


def cli_command(case: Case) -> list[str]:
    """The ``o3dgrasp`` command line a case runs (its format decides the command)."""
    kind = FORMATS[case.format].kind
    common = ["--pixel-size", "2", "--mass", "1"]
    if kind == "gripper":
        return ["grasp", str(PLATE), "-g", str(case.path), *common]
    if kind == "csv":
        return ["evaluate", str(HEX_PLATE), "-g", str(PAD), "-m", str(case.path), "--no-plots",
                "--pixel-size", "2"]
    return ["grasp", str(case.path), "-g", str(PAD), *common]


def _environment() -> dict[str, str]:
    return dict(os.environ, CI="1", PYTHONPATH=str(ROOT))


def run_cli(case: Case, *, timeout_s: float = 60.0) -> Outcome:
    """Run one case through the real command line in a child process."""
    argv = [sys.executable, "-m", "o3dgrasp", "-q", *cli_command(case)]
    try:
        done = subprocess.run(
            argv, check=False, capture_output=True, text=True, errors="replace", timeout=timeout_s,
            cwd=case.path.parent, env=_environment(), stdin=subprocess.DEVNULL,
        )
    except subprocess.TimeoutExpired:
        return judge(case, None, stdout="", stderr="")
    return judge(case, done.returncode, stdout=done.stdout, stderr=done.stderr)


def run_cli_cases(cases: list[Case], *, jobs: int = 1, timeout_s: float = 60.0,
                  progress: Callable[[Outcome], None] | None = None) -> list[Outcome]:
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        outcomes = []
        for outcome in pool.map(lambda c: run_cli(c, timeout_s=timeout_s), cases):
            outcomes.append(outcome)
            if progress:
                progress(outcome)
    return outcomes


# -------------------------------------------------------------- readers in one child


def read_file(kind: str, path: str | Path, *, pipeline: bool = True) -> None:
    """Read one file as the command line does; raises what the readers raise.

    ``pipeline=False`` stops after the reader: a part file is read by its source's reader
    (``read_mesh`` and ``make_part``, or ``read_points``) without the scan pipeline
    (Open3D's outlier filter, normals, the height field) that ``load_bodies`` runs.
    """
    if kind == "gripper":
        from o3dgrasp.gripper import load_gripper

        load_gripper(path)
    elif kind == "csv":
        from o3dgrasp.lab import read_measurements

        read_measurements(path)
    elif pipeline:
        from o3dgrasp.part import load_bodies

        load_bodies(path, pixel_size_mm=2.0)
    else:
        from o3dgrasp.part import make_part
        from o3dgrasp.sources import detect_source
        from o3dgrasp.sources.mesh import read_mesh
        from o3dgrasp.sources.pointcloud import read_points

        if detect_source(path)[0] == "mesh":
            make_part(*read_mesh(path), path=str(path))
        else:
            read_points(path)


def read_case(kind: str, path: str, *, pipeline: bool = True) -> str:
    """:func:`read_file` with its verdict as one line (runs in the reading child)."""
    from o3dgrasp.errors import O3dGraspError

    try:
        read_file(kind, path, pipeline=pipeline)
    except O3dGraspError as exc:
        text = str(exc)
        if "\n" in text:
            return f"not one line {text[:300]!r}"
        if Path(path).name not in text and Path(path).parent.name not in text:
            return f"file not named {text[:300]}"
        return "error " + text[:300]
    except MemoryError:
        return "MemoryError"
    except Exception as exc:  # noqa: BLE001 - that is the finding
        return f"traceback {type(exc).__name__}: {str(exc)[:300]}"
    return "ok"


def _child(listing: str, *, pipeline: bool) -> int:
    """Read the ``kind<TAB>path`` lines of *listing*; print ``BEGIN i`` and ``END i verdict``."""
    os.environ.setdefault("CI", "1")
    for index, line in enumerate(Path(listing).read_text().splitlines()):
        kind, _, path = line.partition("\t")
        print(f"BEGIN {index}", flush=True)
        verdict = read_case(kind, path, pipeline=pipeline).replace("\n", " ")
        print(f"END {index} {verdict}", flush=True)
    return 0


def run_read_cases(cases: list[Case], *, timeout_s: float = 30.0, pipeline: bool = True,
                   progress: Callable[[Outcome], None] | None = None) -> list[Outcome]:
    """Read every case in a long-lived child, restarted after a case kills or hangs it.

    ``pipeline=False``: the readers only (see :func:`read_file`).
    """
    flags = [] if pipeline else ["--readers-only"]
    outcomes: list[Outcome] = []
    todo = list(cases)
    with tempfile.TemporaryDirectory(prefix="o3dgrasp-fuzz-") as tmp:
        listing = Path(tmp) / "cases.txt"
        while todo:
            listing.write_text("".join(f"{FORMATS[c.format].kind}\t{c.path}\n" for c in todo))
            with open(Path(tmp) / "stderr.txt", "w+b") as errors:
                child = subprocess.Popen(
                    [sys.executable, str(Path(__file__).resolve()), "--child", str(listing),
                     *flags],
                    stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=errors,
                    env=_environment(), cwd=ROOT,
                )
                done = _collect(child, todo, timeout_s=timeout_s, errors=errors)
            for outcome in done:
                outcomes.append(outcome)
                if progress:
                    progress(outcome)
            todo = todo[len(done):]
    return outcomes


def _collect(
    child: subprocess.Popen, todo: list[Case], *, timeout_s: float, errors
) -> list[Outcome]:
    """Outcomes of the cases the child finished, plus the one that killed it, if any."""
    selector = selectors.DefaultSelector()
    selector.register(child.stdout, selectors.EVENT_READ)
    buffer = b""
    done: list[Outcome] = []
    deadline = time.monotonic() + timeout_s
    while len(done) < len(todo):
        if not selector.select(max(0.0, deadline - time.monotonic())):
            child.kill()
            child.wait()
            done.append(Outcome(todo[len(done)], "hang", f"no answer in {timeout_s:g} s"))
            break
        chunk = os.read(child.stdout.fileno(), 65536)
        if not chunk:  # the child died in the middle of a case
            code = child.wait()
            errors.seek(0)
            stderr = errors.read().decode("utf-8", "replace")
            if len(done) < len(todo):
                outcome = judge(todo[len(done)], code if code else 1, stdout="", stderr=stderr)
                done.append(outcome if code else Outcome(outcome.case, "exit 0 early"))
            break
        buffer += chunk
        *lines, buffer = buffer.split(b"\n")
        for raw in lines:
            line = raw.decode("utf-8", "replace")
            if line.startswith("BEGIN "):
                deadline = time.monotonic() + timeout_s
            elif line.startswith("END "):
                _, _, verdict = line.split(" ", 2)
                case = todo[len(done)]
                word = verdict.split(" ", 1)
                if verdict == "ok":
                    done.append(Outcome(case, "ok"))
                elif word[0] == "error":
                    done.append(Outcome(case, "error", word[1] if len(word) > 1 else ""))
                else:
                    done.append(Outcome(case, verdict.split(":")[0][:40], verdict))
    selector.close()
    if child.poll() is None:
        child.kill()
    child.wait()
    child.stdout.close()
    return done


# ------------------------------------------------------------------------------- report


def summarise(outcomes: list[Outcome]) -> str:
    """One line per format: how many cases passed, and each kind of finding with a case."""
    lines = []
    by_format: dict[str, list[Outcome]] = {}
    for o in outcomes:
        by_format.setdefault(o.case.format, []).append(o)
    for name, group in by_format.items():
        verdicts = Counter(o.verdict for o in group)
        bad = {v: n for v, n in verdicts.items() if v not in ("ok", "error")}
        line = f"{name:16s} {len(group):4d} cases: {verdicts['ok']} read, {verdicts['error']} refused"
        if bad:
            line += "; FINDINGS " + ", ".join(f"{v} x{n}" for v, n in sorted(bad.items()))
            by_mutation = Counter(o.case.mutation for o in group if not o.passed)
            line += " (from " + ", ".join(f"{m} {n}" for m, n in by_mutation.most_common()) + ")"
        lines.append(line)
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("formats", nargs="*", help="formats to fuzz (default: all; see --list)")
    parser.add_argument("--cases", type=int, default=20, help="cases per format (default 20)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--mode", choices=("cli", "read"), default="cli",
                        help="cli: the whole command per case; read: many cases in one "
                             "long-lived child, through load_bodies (fast)")
    parser.add_argument("--jobs", type=int, default=1, help="cases run at once (cli mode)")
    parser.add_argument("--timeout", type=float, default=60.0, help="seconds per case")
    parser.add_argument("--keep", type=Path, help="copy each failing input into this folder")
    parser.add_argument("--verbose", "-v", action="store_true", help="print every finding")
    parser.add_argument("--list", action="store_true", help="list the formats and mutations")
    parser.add_argument("--seeds", action="store_true",
                        help="run the valid seed files only (each must be read)")
    parser.add_argument("--readers-only", action="store_true",
                        help="read mode: stop after the reader (no scan pipeline, no make_part "
                             "splitting into bodies)")
    parser.add_argument("--child", metavar="LISTING", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        return _child(args.child, pipeline=not args.readers_only)
    if args.list:
        for f in FORMATS.values():
            print(f"{f.name:16s} {f.suffix:6s} {f.kind}")
        print("mutations:", ", ".join(MUTATIONS))
        return 0
    unknown = sorted(set(args.formats) - set(FORMATS))
    if unknown:
        parser.error(f"unknown format {unknown[0]!r} (see --list)")
    formats = args.formats or list(FORMATS)
    start = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="o3dgrasp-fuzz-") as tmp:
        if args.seeds:
            cases = seed_cases(Path(tmp), formats)
        else:
            cases = make_cases(Path(tmp), formats, args.cases, seed=args.seed)

        def show(o: Outcome) -> None:
            if not o.passed and args.verbose:
                print(f"  {o.case.format}/{o.case.mutation} #{o.case.index}: {o.verdict}: "
                      f"{o.detail}", flush=True)

        if args.mode == "cli":
            outcomes = run_cli_cases(cases, jobs=args.jobs, timeout_s=args.timeout, progress=show)
        else:
            outcomes = run_read_cases(cases, timeout_s=args.timeout,
                                      pipeline=not args.readers_only, progress=show)
        if args.keep:
            args.keep.mkdir(parents=True, exist_ok=True)
            for o in outcomes:
                if not o.passed:
                    target = args.keep / f"{o.case.path.parent.name}{o.case.path.suffix}"
                    target.write_bytes(o.case.path.read_bytes())
    print(summarise(outcomes))
    failed = sum(not o.passed for o in outcomes)
    print(f"{len(outcomes)} cases ({args.mode}, seed {args.seed}) in "
          f"{time.monotonic() - start:.0f} s: {failed} findings")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
