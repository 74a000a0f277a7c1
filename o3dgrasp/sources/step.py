"""The STEP source: CAD parts (.step, .stp) tessellated by Open CASCADE through cascadio.

What happens to a file:

1. **checks**: readable, not empty, an ``ISO-10303-21`` header at its start and
   ``END-ISO-10303-21`` at its end (a truncated download fails here, in a moment);
2. **declared unit**: the length unit of its ``GLOBAL_UNIT_ASSIGNED_CONTEXT``, read from the
   text (``SI_UNIT(.MILLI.,.METRE.)``, ``CONVERSION_BASED_UNIT('INCH', …)``, …);
3. **tessellation** in a child process under a time limit (some files hang the OCCT reader,
   cascadio issue #19; a crash must not take the caller down): a fresh interpreter that loads
   only cascadio's extension module (not the package, which imports trimesh) and runs
   ``cascadio.to_glb_bytes`` with an absolute chordal tolerance in mm and an angular one;
4. **the GLB**, read with trimesh's ``load_scene``: one node per part instance, placed by the
   node's transform (the assembly placement); vertices come back in metres (cascadio
   converts from the declared unit) and are returned in the declared unit, with each part's
   name and, for triangles on planar B-rep faces, the plane's exact normal.

Registered as the ``step`` entry point of ``o3dgrasp.sources`` (:class:`StepSource`).
"""

from __future__ import annotations

import io
import math
import re
import signal
import subprocess
import sys
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import _checks, _progress
from ..errors import InvalidInputError, SourceError
from ..settings import UNITS_TO_MM
from . import Geometry, LoadOptions

__all__ = [
    "DEFAULT_ANGULAR_RAD",
    "DEFAULT_LINEAR_MM",
    "DEFAULT_TIMEOUT_S",
    "STEP_SUFFIXES",
    "DeclaredUnit",
    "StepSource",
    "Tessellation",
    "declared_unit",
]

STEP_SUFFIXES = (".step", ".stp")
#: Chordal tolerance: the largest distance between a triangle and the CAD surface, in mm
#: (a twentieth of a 0.5 mm pixel, so a curved flange stays round at any pixel size in use).
DEFAULT_LINEAR_MM = 0.02
#: Angular tolerance: the largest angle between neighbouring triangles on a curve, radians.
DEFAULT_ANGULAR_RAD = 0.25
#: How long the conversion may take before it is stopped, in seconds.
DEFAULT_TIMEOUT_S = 120.0

_OPTIONS = {
    "linear": f"chordal tolerance of the tessellation in mm (default {DEFAULT_LINEAR_MM:g})",
    "angular": f"angular tolerance of the tessellation in radians (default {DEFAULT_ANGULAR_RAD:g})",
    "timeout": f"seconds the conversion may take before it is stopped "
    f"(default {DEFAULT_TIMEOUT_S:g})",
}

#: Run in a fresh interpreter (``python -I -S -c``): load cascadio's compiled module alone
#: (the package would import trimesh, 0.7 s) from the path in argv[1], read the STEP bytes
#: from stdin and write the GLB to stdout; Open CASCADE's own messages go to stderr.
_CHILD = """\
import os, sys
from importlib.machinery import ExtensionFileLoader
from importlib.util import module_from_spec, spec_from_file_location
loader = ExtensionFileLoader("cascadio._core", sys.argv[1])
core = module_from_spec(spec_from_file_location("cascadio._core", sys.argv[1], loader=loader))
loader.exec_module(core)
data = sys.stdin.buffer.read()
out = os.dup(1)
os.dup2(2, 1)
glb = core.to_glb_bytes(data, tol_linear=float(sys.argv[2]), tol_angular=float(sys.argv[3]),
    tol_relative=False, merge_primitives=True, include_brep=True, brep_types={"plane"})
with os.fdopen(out, "wb") as f:
    f.write(glb)
"""


@dataclass(frozen=True, slots=True)
class Tessellation:
    """How a STEP file is turned into triangles (``--source-option`` keys in brackets).

    Attributes
    ----------
    linear_mm : float
        Chordal tolerance, mm [``linear``], whatever the file's unit.
    angular_rad : float
        Angular tolerance, radians [``angular``].
    timeout_s : float
        Time limit of the conversion, seconds [``timeout``].
    """

    linear_mm: float = DEFAULT_LINEAR_MM
    angular_rad: float = DEFAULT_ANGULAR_RAD
    timeout_s: float = DEFAULT_TIMEOUT_S

    @classmethod
    def from_params(cls, params, *, where: str) -> Tessellation:
        """From ``--source-option`` pairs (strings or numbers); unknown keys are refused."""
        _checks.known_keys(dict(params), _OPTIONS, where=where, what="the step source's options")

        def value(key: str, default: float) -> float:
            raw = params.get(key, default)
            if isinstance(raw, str):
                try:
                    raw = float(raw)
                except ValueError:
                    raise InvalidInputError(
                        f"{where}: `{key}` must be a number, got {params[key]!r}"
                    ) from None
            return _checks.positive(key, raw, where=where)

        return cls(
            value("linear", DEFAULT_LINEAR_MM),
            value("angular", DEFAULT_ANGULAR_RAD),
            value("timeout", DEFAULT_TIMEOUT_S),
        )


@dataclass(frozen=True, slots=True)
class DeclaredUnit:
    """The length unit a STEP file declares.

    Attributes
    ----------
    name : str
        ``mm``, ``m``, ``in`` (the units o3dgrasp reports in) or another (``cm``, ``ft``).
    mm_per_unit : float
    entity : str
        The declaration as the file writes it, for messages.
    """

    name: str
    mm_per_unit: float
    entity: str


_SI_PREFIX = {
    "$": ("m", 1000.0),
    ".MILLI.": ("mm", 1.0),
    ".CENTI.": ("cm", 10.0),
    ".DECI.": ("dm", 100.0),
    ".MICRO.": ("um", 1e-3),
    ".KILO.": ("km", 1e6),
}
_CONVERSION_NAMES = {"INCH": "in", "FOOT": "ft", "MILLIMETRE": "mm", "METRE": "m"}
_UNIT_CONTEXT = re.compile(rb"GLOBAL_UNIT_ASSIGNED_CONTEXT\s*\(\s*\(([^)]*)\)")
_LENGTH_UNIT = re.compile(rb"#(\d+)\s*=\s*(\([^;]*?LENGTH_UNIT[^;]*);", re.IGNORECASE)
_LENGTH_MEASURE = re.compile(
    rb"#(\d+)\s*=\s*LENGTH_MEASURE_WITH_UNIT\s*\(\s*LENGTH_MEASURE\s*\(\s*([-+0-9.Ee]+)\s*\)"
    rb"\s*,\s*#(\d+)",
    re.IGNORECASE,
)
_SI_UNIT = re.compile(rb"SI_UNIT\s*\(\s*(\$|\.\w+\.)\s*,\s*\.METRE\.\s*\)", re.IGNORECASE)
_CONVERSION = re.compile(
    rb"CONVERSION_BASED_UNIT\s*\(\s*'([^']*)'\s*,\s*#(\d+)\s*\)", re.IGNORECASE
)


def _length_unit(ref: int, units: dict, measures: dict, *, depth: int = 0) -> DeclaredUnit | None:
    """The length unit entity ``#ref`` (*units*: id -> text of every length unit entity,
    *measures*: id -> (value, unit id) of every length measure), or None."""
    body = units.get(ref)
    if body is None or depth > 4:
        return None
    conversion = _CONVERSION.search(body)
    if conversion is None:
        si = _SI_UNIT.search(body)
        prefix = si.group(1).decode("ascii").upper() if si else ""
        if prefix not in _SI_PREFIX:
            return None
        name, factor = _SI_PREFIX[prefix]
        return DeclaredUnit(name, factor, f"SI_UNIT({prefix},.METRE.)")
    label = conversion.group(1).decode("latin-1")
    value, base_ref = measures.get(int(conversion.group(2)), (None, None))
    base = _length_unit(base_ref, units, measures, depth=depth + 1) if value is not None else None
    if base is None:
        return None
    name = _CONVERSION_NAMES.get(label.upper(), label.lower() or "?")
    return DeclaredUnit(name, value * base.mm_per_unit, f"CONVERSION_BASED_UNIT('{label}')")


def declared_unit(text: bytes) -> DeclaredUnit | None | tuple[DeclaredUnit, ...]:
    """The length unit the STEP text *text* declares.

    Returns
    -------
    DeclaredUnit
        The one unit every representation context declares.
    tuple of DeclaredUnit
        Several different units (an assembly of parts drawn in different units).
    None
        No length unit is declared (Open CASCADE then reads millimetres).
    """
    units = {int(m.group(1)): m.group(2) for m in _LENGTH_UNIT.finditer(text)}
    if not units:
        return None
    measures = {
        int(m.group(1)): (float(m.group(2)), int(m.group(3)))
        for m in _LENGTH_MEASURE.finditer(text)
    }
    found: dict[tuple[str, float], DeclaredUnit] = {}
    for context in _UNIT_CONTEXT.finditer(text):
        for ref in re.findall(rb"#(\d+)", context.group(1)):
            unit = _length_unit(int(ref), units, measures)
            if unit is not None:
                found.setdefault((unit.name, round(unit.mm_per_unit, 9)), unit)
                break
    result = tuple(found.values())
    if not result:
        return None
    return result[0] if len(result) == 1 else result


def _read_checked(path: Path) -> bytes:
    """The file's bytes after the checks that need no CAD kernel."""
    from .._checks import readable_file

    data = readable_file(path).read_bytes()
    head = data[:4096].lstrip(b"\xef\xbb\xbf \t\r\n")
    if not head.upper().startswith(b"ISO-10303-21"):
        raise SourceError(f"{path}: not a STEP file (it does not start with ISO-10303-21;)")
    if b"END-ISO-10303-21" not in data[-4096:].upper():
        raise SourceError(
            f"{path}: the STEP file is truncated (it does not end with END-ISO-10303-21;)"
        )
    if re.search(rb"(?:^|;)\s*DATA\s*;", data, re.MULTILINE) is None:
        raise SourceError(f"{path}: the STEP file has no DATA section")
    return data


def _core_path() -> str:
    """The file of cascadio's compiled module, found without importing the package."""
    import importlib.machinery
    import importlib.util

    spec = importlib.util.find_spec("cascadio")
    if spec is None or not spec.submodule_search_locations:
        raise SourceError(
            "reading STEP files needs cascadio, which is not installed: pip install cascadio"
        )
    for folder in spec.submodule_search_locations:
        for suffix in importlib.machinery.EXTENSION_SUFFIXES:
            candidate = Path(folder) / f"_core{suffix}"
            if candidate.is_file():
                return str(candidate)
    raise SourceError(
        "cascadio is installed without its compiled module; reinstall it: "
        "pip install --force-reinstall cascadio"
    )


def _clean(stderr: bytes) -> str:
    """Open CASCADE's messages as one line (colour codes and blank lines dropped)."""
    text = re.sub(r"\x1b\[[0-9;]*m", "", stderr.decode("utf-8", "replace"))
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    return "; ".join(lines[-3:])


def convert(data: bytes, *, path: Path, tessellation: Tessellation) -> bytes:
    """STEP bytes -> GLB bytes, in a child process under ``tessellation.timeout_s``.

    Raises
    ------
    SourceError
        The child hung (killed at the limit), crashed or failed, or Open CASCADE could not
        read the file.
    InvalidInputError
        The file reads but holds nothing to tessellate (no solid or surface).
    """
    if not sys.executable:
        raise SourceError(f"{path}: no Python interpreter to run the STEP conversion in")
    command = [
        sys.executable,
        "-I",
        "-S",
        "-c",
        _CHILD,
        _core_path(),
        repr(tessellation.linear_mm),
        repr(tessellation.angular_rad),
    ]
    _progress.stage(f"{path} ({_size(len(data))}): converting the STEP file")
    try:
        done = subprocess.run(
            command, input=data, capture_output=True, timeout=tessellation.timeout_s, check=False
        )
    except subprocess.TimeoutExpired:
        raise SourceError(
            f"{path}: converting the STEP file took longer than {tessellation.timeout_s:g} s "
            "and was stopped (Open CASCADE never finishes some files); allow more with "
            "--source-option timeout=SECONDS"
        ) from None
    except OSError as exc:
        raise SourceError(f"{path}: cannot start the STEP conversion: {exc}") from None
    _progress.stage(f"{path} ({_size(len(data))}): converted; computing the grasps")
    messages = _clean(done.stderr)
    if done.returncode < 0:
        try:
            name = signal.Signals(-done.returncode).name
        except ValueError:
            name = f"signal {-done.returncode}"
        raise SourceError(f"{path}: the STEP conversion crashed ({name}) on this file")
    if done.returncode != 0:
        raise SourceError(
            f"{path}: the STEP conversion failed (exit {done.returncode}): "
            f"{messages or 'no message'}"
        )
    if not done.stdout:
        said = messages.lower()
        if "failed to read" in said or not said:
            raise SourceError(
                f"{path}: Open CASCADE cannot read this STEP file ({messages or 'no message'})"
            )
        if "syntax" in said:  # Open CASCADE skips what it cannot parse, then finds nothing
            raise SourceError(f"{path}: the STEP file is corrupt (Open CASCADE: {messages})")
        raise InvalidInputError(f"{path}: the STEP file holds no solid or surface to tessellate")
    return done.stdout


def _size(n: int) -> str:
    return f"{n / 2**20:.1f} MB" if n >= 2**20 else f"{max(1, round(n / 1024))} kB"


def _natural(text: str) -> list:
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", text)]


def read_glb(glb: bytes, *, path: Path, metres_to_unit: float) -> Geometry:
    """The part instances of cascadio's GLB as one :class:`Geometry` (``units`` left mm;
    the caller sets it), each instance placed by its node's transform."""
    import cascadio  # noqa: F401 - registers cascadio's B-rep extension with trimesh
    import trimesh

    try:
        scene = trimesh.load_scene(io.BytesIO(glb), file_type="glb")
    except Exception as exc:  # noqa: BLE001 - a bad GLB is the converter's fault: one line
        raise SourceError(f"{path}: cannot read the tessellated STEP file: {exc}") from None
    nodes = sorted(scene.graph.nodes_geometry, key=_natural)
    product = _product_names(glb, list(scene.geometry))
    names = [product.get(scene.graph[node][1], scene.graph[node][1]) for node in nodes]
    shared = Counter(names)  # a product placed twice: NAME#1, NAME#2
    vertices, triangles, normals, groups = [], [], [], []
    offset = rows = 0
    seen: dict[str, int] = {}
    for node, name in zip(nodes, names, strict=True):
        matrix, key = scene.graph[node]
        mesh = scene.geometry[key]
        if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
            continue
        rotation, shift = np.asarray(matrix[:3, :3], float), np.asarray(matrix[:3, 3], float)
        v = (np.asarray(mesh.vertices, dtype=np.float64) @ rotation.T + shift) * metres_to_unit
        f = np.asarray(mesh.faces, dtype=np.int64)
        if np.linalg.det(rotation) < 0:  # a mirrored instance: keep the winding outward
            f = f[:, ::-1]
        normals.append(_facing(_plane_normals(mesh, rotation, len(f)), v, f))
        vertices.append(v)
        triangles.append(f + offset)
        if shared[name] > 1:
            seen[name] = seen.get(name, 0) + 1
            name = f"{name}#{seen[name]}"
        groups.append((name, np.arange(rows, rows + len(f), dtype=np.int64)))
        offset += len(v)
        rows += len(f)
    if not triangles:
        raise InvalidInputError(f"{path}: the STEP file holds no solid or surface to tessellate")
    return Geometry(
        np.concatenate(vertices),
        np.concatenate(triangles),
        bodies=tuple(groups),
        plane_normals=np.concatenate(normals),
    )


def _product_names(glb: bytes, keys: list[str]) -> dict[str, str]:
    """trimesh's geometry names -> the GLB's mesh names (the STEP product names): trimesh
    renames a second ``plate`` to ``plate_1``; its geometries keep the GLB's mesh order."""
    import json
    import struct

    try:
        (length,) = struct.unpack_from("<I", glb, 12)
        meshes = json.loads(glb[20 : 20 + length])["meshes"]
        names = [str(m.get("name") or "") for m in meshes]
    except (struct.error, ValueError, KeyError, TypeError):
        return {}
    if len(names) != len(keys):
        return {}
    return {key: name or key for key, name in zip(keys, names, strict=True)}


def _facing(normals: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """*normals* turned to the side the triangles' winding faces: a B-rep plane's normal is
    its surface's, which a reversed face (``same_sense`` false) points the other way."""
    facet = np.cross(
        vertices[faces[:, 1]] - vertices[faces[:, 0]], vertices[faces[:, 2]] - vertices[faces[:, 0]]
    )
    flip = np.einsum("ij,ij->i", facet, normals) < 0  # False on NaN rows
    return np.where(flip[:, None], -normals, normals)


def _plane_normals(mesh, rotation: np.ndarray, count: int) -> np.ndarray:
    """(count, 3): each triangle's B-rep plane normal (rotated into place), NaN off planes."""
    out = np.full((count, 3), np.nan)
    index = getattr(mesh, "face_attributes", {}).get("brep_index")
    primitives = (mesh.metadata.get("cascadio") or {}).get("brep_primitives") or []
    if index is None or len(index) != count or not primitives:
        return out
    table = np.full((len(primitives) + 1, 3), np.nan)
    for k, primitive in enumerate(primitives):
        normal = getattr(primitive, "normal", None)
        if normal is not None:
            n = np.asarray(normal, dtype=np.float64)
            table[k] = rotation @ n / np.linalg.norm(n)
    index = np.asarray(index, dtype=np.int64)
    index = np.where((index >= 0) & (index < len(primitives)), index, len(primitives))
    return table[index]


class StepSource:
    """STEP CAD files (AP203/AP214/AP242), tessellated by Open CASCADE (cascadio)."""

    description = "STEP CAD parts and assemblies (.step, .stp), tessellated by Open CASCADE"
    suffixes = STEP_SUFFIXES
    options = _OPTIONS

    def accepts(self, path: Path) -> bool:
        return path.suffix.lower() in STEP_SUFFIXES

    def load(self, path: Path, options: LoadOptions) -> Geometry:
        tessellation = Tessellation.from_params(options.params, where=str(path))
        data = _read_checked(path)
        declared = declared_unit(data)
        units, metres_to_unit, note = _result_units(declared, options.units, path=path)
        started = time.perf_counter()
        glb = convert(data, path=path, tessellation=tessellation)
        seconds = time.perf_counter() - started
        geometry = read_glb(glb, path=path, metres_to_unit=metres_to_unit)
        planar = int(np.isfinite(geometry.plane_normals[:, 0]).sum())
        summary = (
            f"{len(geometry.bodies)} part instance(s), {len(geometry.triangles)} triangles "
            f"({planar} on planar faces) at {tessellation.linear_mm:g} mm / "
            f"{tessellation.angular_rad:g} rad, {note}, converted in {seconds:.2f} s"
        )
        return Geometry(
            geometry.vertices,
            geometry.triangles,
            units,
            summary=summary,
            bodies=geometry.bodies,
            plane_normals=geometry.plane_normals,
        )


def _result_units(declared, asked: str | None, *, path: Path) -> tuple[str, float, str]:
    """The unit results are given in, the factor from cascadio's metres to it, and a note
    for the summary; a contradiction between the caller's *asked* unit and the file's
    declaration is an error."""
    if isinstance(declared, DeclaredUnit):
        if asked is not None and asked != declared.name:
            raise InvalidInputError(
                f"{path}: --units {asked} contradicts the file, which declares its lengths in "
                f"{declared.name} ({declared.entity}); leave --units out to use the file's unit"
            )
        if declared.name in UNITS_TO_MM and math.isclose(
            declared.mm_per_unit, UNITS_TO_MM[declared.name], rel_tol=1e-9
        ):
            units, note = declared.name, f"declared in {declared.name}"
        else:
            units, note = "mm", f"declared in {declared.name} ({declared.entity}), results in mm"
        return units, 1000.0 / UNITS_TO_MM[units], note
    if declared:  # several units: each part was converted from its own
        units = asked or "mm"
        listed = ", ".join(u.name for u in declared)
        return units, 1000.0 / UNITS_TO_MM[units], f"declared in {listed}, results in {units}"
    # No declaration: Open CASCADE read the numbers as mm; they are in the caller's unit.
    return asked or "mm", 1000.0, f"no unit declared, read as {asked or 'mm'}"
