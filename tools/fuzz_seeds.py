"""The formats tools/fuzz.py fuzzes: each one's suffix, which reader takes it, and its
small valid seed files (written here, or sample files), which the mutations damage.
"""

from __future__ import annotations

import base64
import json
import random
import struct
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "samples"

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


def poses() -> bytes:
    """samples/bin/POSES.json with its grasps JSONs by absolute path (a case lives elsewhere)."""
    doc = json.loads((SAMPLES / "bin/POSES.json").read_text())
    for inst in doc["instances"]:
        inst["grasps"] = str(SAMPLES / "bin" / inst["grasps"])
    lines = ",\n".join("  " + json.dumps(i) for i in doc["instances"])
    return ('{"units": "mm",\n "instances": [\n' + lines + "\n ]}\n").encode()


def grasps_doc() -> bytes:
    """A grasps JSON of the sample bin, its part and gripper files by absolute path, cut to
    its best 12 grasps per gripper (mutations then reach every kind of line)."""
    doc = json.loads((SAMPLES / "bin/hex_plate.json").read_text())
    doc["part"]["path"] = str((SAMPLES / "bin" / doc["part"]["path"]).resolve())
    for entry in doc["grippers"]:
        entry["path"] = str((SAMPLES / "bin" / entry["path"]).resolve())
        entry["grasps"] = entry["grasps"][:12]
    return (json.dumps(doc, indent=1) + "\n").encode()


_MANIFEST_PARTS = ("hex_plate.stl", "narrow_strip.stl")


def manifest_csv() -> bytes:
    rows = ["name,path,units,mass"] + [
        f"{Path(p).stem},{SAMPLES / 'parts' / p},mm,0.5" for p in _MANIFEST_PARTS
    ]
    return ("\n".join(rows) + "\n").encode()


def manifest_toml() -> bytes:
    tables = [
        f'[[part]]\nname = "{Path(p).stem}"\npath = "{SAMPLES / "parts" / p}"\nunits = "mm"\n'
        f"mass = 0.5\n"
        for p in _MANIFEST_PARTS
    ]
    return "\n".join(tables).encode()


@dataclass(frozen=True, slots=True)
class Format:
    """One kind of input: its suffix, what reads it, and its valid seed files."""

    name: str
    suffix: str
    kind: str  # "part", "gripper", "csv", "poses", "grasps" or "manifest"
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
        Format("poses", ".json", "poses", (poses,), True),
        Format("grasps", ".json", "grasps", (grasps_doc,), True),
        Format("manifest_csv", ".csv", "manifest", (manifest_csv,), True),
        Format("manifest_toml", ".toml", "manifest", (manifest_toml,), True),
    ]
}
