"""PLY and PCD files read with NumPy: their headers and their data.

A PLY's faces decide whether it is a mesh or a point cloud, so sources look at the
header first (:func:`ply_elements`).  The data of both formats is read here
(:func:`read_ply`; :func:`read_pcd` lives in :mod:`o3dgrasp.sources._pcd`) rather than
by Open3D: a fuzz test (tools/fuzz.py,
docs/formats.md) crashed Open3D's PLY reader (RPly, on damaged meshes) and its PCD reader
with a segmentation fault; Open3D also read a PLY cloud lacking its ``y`` property as
points with ``y = 0`` and a truncated PCD as uninitialised memory.  Here every count in a
header is checked against what the file holds before anything is allocated, and every
failure is a :class:`~o3dgrasp.errors.SourceError` naming the file.
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import SourceError
from ._pcd import PcdError, PcdField, PcdHeader, pcd_header, read_pcd

__all__ = [
    "PcdError",
    "PcdField",
    "PcdHeader",
    "PlyElement",
    "PlyError",
    "PlyHeader",
    "PlyList",
    "PlyProperty",
    "pcd_header",
    "ply_elements",
    "ply_header",
    "read_pcd",
    "read_ply",
]

_MAX_HEADER_BYTES = 1 << 16


# ----------------------------------------------------------------------------------- PLY

_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}  # fmt: skip
_PLY_FORMATS = {"ascii": "", "binary_little_endian": "<", "binary_big_endian": ">"}


@dataclass(frozen=True, slots=True)
class PlyProperty:
    """One property of a PLY element: a value, or a list (``count_type`` set)."""

    name: str
    type: str  # NumPy type code of the value(s), "f4", "i4" ...
    count_type: str | None = None  # a list's count comes first, of this type


@dataclass(frozen=True, slots=True)
class PlyElement:
    name: str
    count: int
    properties: tuple[PlyProperty, ...]

    def property(self, *names: str) -> PlyProperty | None:
        """The first property called one of *names*, or None."""
        for name in names:
            for p in self.properties:
                if p.name == name:
                    return p
        return None


@dataclass(frozen=True, slots=True)
class PlyHeader:
    """A parsed PLY header; ``header_bytes`` is where the data starts."""

    format: str  # "ascii", "binary_little_endian" or "binary_big_endian"
    elements: tuple[PlyElement, ...]
    header_bytes: int

    def element(self, name: str) -> PlyElement | None:
        return next((e for e in self.elements if e.name == name), None)


@dataclass(frozen=True, slots=True)
class PlyList:
    """A list property of every record: ``counts`` (N,) int64, ``values`` (sum counts,)."""

    counts: np.ndarray
    values: np.ndarray


class PlyError(SourceError):
    """A PLY file that cannot be read; ``reason`` says why without naming the file."""

    def __init__(self, path: Path, reason: str) -> None:
        super().__init__(f"{path}: cannot read the PLY file ({reason})")
        self.path = path
        self.reason = reason


class _PlyError(Exception):
    """Why a PLY file cannot be read (:func:`read_ply` adds the file name)."""


class _TooFew(_PlyError):
    """The data ends before the records the header promises."""


def _parse_ply_header(head: bytes) -> PlyHeader:
    if not head.startswith(b"ply") or head[3:4] not in (b"\n", b"\r"):
        raise _PlyError("no PLY header: the file must start with a line 'ply'")
    raw_lines, start, end = [], 0, -1
    while (newline := head.find(b"\n", start)) >= 0:
        line = head[start:newline]
        start = newline + 1
        if line.strip() == b"end_header":
            end = start  # the data starts after this line's newline
            break
        raw_lines.append(line)
    if end < 0:
        raise _PlyError(f"no 'end_header' line in the first {len(head)} bytes")
    try:
        lines = [line.decode("ascii") for line in raw_lines[1:]]
    except UnicodeDecodeError:
        raise _PlyError("the header is not ASCII text") from None
    fmt = None
    elements: list[tuple[str, int, list[PlyProperty]]] = []
    for number, line in enumerate(lines, start=2):
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        where = f"header line {number}"
        if words[0] == "format":
            if len(words) != 3 or words[1] not in _PLY_FORMATS or fmt is not None:
                raise _PlyError(
                    f"{where}: expected 'format ascii|binary_little_endian|"
                    f"binary_big_endian 1.0', got {line.strip()[:60]!r}"
                )
            fmt = words[1]
        elif words[0] == "element":
            if len(words) != 3 or not words[2].isdigit():
                raise _PlyError(
                    f"{where}: expected 'element NAME COUNT', got {line.strip()[:60]!r}"
                )
            elements.append((words[1], int(words[2]), []))
        elif words[0] == "property":
            if not elements:
                raise _PlyError(f"{where}: a property before any element")
            if len(words) == 3 and words[1] in _PLY_TYPES:
                prop = PlyProperty(words[2], _PLY_TYPES[words[1]])
            elif (
                len(words) == 5
                and words[1] == "list"
                and words[2] in _PLY_TYPES
                and words[3] in _PLY_TYPES
                and not _PLY_TYPES[words[2]].startswith("f")
            ):
                prop = PlyProperty(words[4], _PLY_TYPES[words[3]], _PLY_TYPES[words[2]])
            else:
                raise _PlyError(
                    f"{where}: expected 'property TYPE NAME' or 'property list "
                    f"COUNT_TYPE TYPE NAME', got {line.strip()[:60]!r}"
                )
            elements[-1][2].append(prop)
        else:
            raise _PlyError(f"{where}: unexpected {line.strip()[:60]!r}")
    if fmt is None:
        raise _PlyError("the header has no 'format' line")
    return PlyHeader(
        fmt,
        tuple(PlyElement(name, count, tuple(props)) for name, count, props in elements),
        end,
    )


def ply_header(path: str | os.PathLike[str]) -> PlyHeader | None:
    """The PLY header of *path*, or None if it does not parse."""
    try:
        with open(path, "rb") as f:
            return _parse_ply_header(f.read(_MAX_HEADER_BYTES))
    except (OSError, _PlyError):
        return None


def ply_elements(path: str | os.PathLike[str]) -> dict[str, int] | None:
    """Element counts of a PLY header (``{"vertex": 8, "face": 12}``), or None if none parses."""
    header = ply_header(path)
    if header is None:
        return None
    return {e.name: e.count for e in header.elements}


def read_ply(
    path: str | os.PathLike[str],
) -> tuple[PlyHeader, dict[str, dict[str, np.ndarray | PlyList]]]:
    """Read a whole PLY file (ASCII or binary, either byte order).

    Returns
    -------
    header : PlyHeader
    elements : dict
        ``{element: {property: values}}``: a value property as an (N,) array of its type
        (float64 in an ASCII file), a list property as a :class:`PlyList`.

    Raises
    ------
    PlyError
        No PLY header, a malformed header, fewer records than the header promises, a
        word that is not a number (ASCII), or a list count that is negative or fractional.
    SourceError
        The file cannot be opened.
    """
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise SourceError(f"{p}: cannot read ({exc.strerror})") from None
    try:
        header = _parse_ply_header(data[:_MAX_HEADER_BYTES])
        body = memoryview(data)[header.header_bytes :]
        if header.format == "ascii":
            elements = _ascii_elements(header, body)
        else:
            elements = _binary_elements(header, body, _PLY_FORMATS[header.format])
    except _PlyError as exc:
        raise PlyError(p, str(exc)) from None
    return header, elements


def _binary_elements(header: PlyHeader, body: memoryview, endian: str) -> dict:
    out: dict[str, dict] = {}
    offset = 0
    for element in header.elements:
        values, offset = _binary_element(element, body, offset=offset, endian=endian)
        out[element.name] = values
    return out


def _too_few(element: PlyElement, have: int) -> _PlyError:
    return _TooFew(
        f"the header promises {element.count} {element.name} records, the file holds only {have}"
    )


def _binary_element(element: PlyElement, body: memoryview, *, offset: int, endian: str):
    n, props = element.count, element.properties
    left = len(body) - offset
    if not any(p.count_type for p in props):
        dtype = np.dtype([(f"f{i}", endian + p.type) for i, p in enumerate(props)])
        if n * dtype.itemsize > left:
            raise _too_few(element, left // max(dtype.itemsize, 1))
        records = np.frombuffer(body, dtype, count=n, offset=offset)
        values = {p.name: records[f"f{i}"] for i, p in enumerate(props)}
        return values, offset + n * dtype.itemsize
    if n == 0:
        return _empty(props), offset
    # Fast path: every record's lists as long as the first record's.  Records are read
    # in step up to the first one whose count differs, so that one shows it exactly.
    fields, pos, firsts = [], offset, []
    for i, p in enumerate(props):
        if p.count_type:
            size = np.dtype(p.count_type).itemsize
            if pos + size > len(body):
                raise _too_few(element, 0)
            count = int(np.frombuffer(body, endian + p.count_type, count=1, offset=pos)[0])
            if count < 0:
                raise _PlyError(f"{element.name} 0: the list {p.name!r} has {count} entries")
            firsts.append(count)
            fields += [(f"c{i}", endian + p.count_type), (f"f{i}", endian + p.type, (count,))]
            pos += size + count * np.dtype(p.type).itemsize
        else:
            fields.append((f"f{i}", endian + p.type))
            pos += np.dtype(p.type).itemsize
        if pos > len(body):  # the first record does not fit (nor a dtype that size)
            raise _too_few(element, 0)
    dtype = np.dtype(fields)
    if n * dtype.itemsize <= left:
        records = np.frombuffer(body, dtype, count=n, offset=offset)
        lists = [i for i, p in enumerate(props) if p.count_type]
        if all((records[f"c{i}"] == c).all() for i, c in zip(lists, firsts, strict=True)):
            values = {}
            for i, p in enumerate(props):
                if p.count_type:
                    counts = np.full(n, records[f"c{i}"][0], dtype=np.int64)
                    values[p.name] = PlyList(counts, records[f"f{i}"].reshape(-1))
                else:
                    values[p.name] = records[f"f{i}"]
            return values, offset + n * dtype.itemsize
    return _binary_walk(element, body, offset=offset, endian=endian)


def _binary_walk(element: PlyElement, body: memoryview, *, offset: int, endian: str):
    """Records one by one (lists of differing lengths); stops where the data runs out."""
    props = element.properties
    columns: list[list] = [[] for _ in props]
    counts: list[list[int]] = [[] for _ in props]
    formats = [
        (
            struct.Struct(endian + _struct_code(p.count_type)) if p.count_type else None,
            _struct_code(p.type),
        )
        for p in props
    ]
    pos = offset
    for record in range(element.count):
        for i, (count_format, code) in enumerate(formats):
            try:
                if count_format is not None:
                    (count,) = count_format.unpack_from(body, pos)
                    pos += count_format.size
                    if count < 0:
                        raise _PlyError(
                            f"{element.name} {record}: the list "
                            f"{props[i].name!r} has {count} entries"
                        )
                    item = struct.Struct(f"{endian}{count}{code}")
                    if pos + item.size > len(body):
                        raise _too_few(element, record)
                    columns[i].extend(item.unpack_from(body, pos))
                    counts[i].append(count)
                else:
                    item = struct.Struct(endian + code)
                    columns[i].extend(item.unpack_from(body, pos))
                pos += item.size
            except struct.error:
                raise _too_few(element, record) from None
    values = {}
    for i, p in enumerate(props):
        array = np.asarray(columns[i], dtype=p.type)
        values[p.name] = PlyList(np.asarray(counts[i], np.int64), array) if p.count_type else array
    return values, pos


def _struct_code(numpy_code: str) -> str:
    return {"i1": "b", "u1": "B", "i2": "h", "u2": "H", "i4": "i", "u4": "I", "f4": "f", "f8": "d"}[
        numpy_code
    ]


def _empty(props: tuple[PlyProperty, ...]) -> dict:
    return {
        p.name: PlyList(np.zeros(0, np.int64), np.zeros(0)) if p.count_type else np.zeros(0)
        for p in props
    }


def _ascii_elements(header: PlyHeader, body: memoryview) -> dict:
    words = bytes(body).split()
    numbers, bad = _ascii_numbers(words)
    out: dict[str, dict] = {}
    pos = 0
    for element in header.elements:
        try:
            out[element.name], pos = _ascii_element(element, numbers, pos)
        except _TooFew:
            if bad is None:
                raise
            raise _PlyError(
                f"in the {element.name} records: {bad[:40]!r} is not a number"
            ) from None
    return out


def _ascii_numbers(words: list[bytes]) -> tuple[np.ndarray, str | None]:
    """The words as float64, up to the first that is not a number (returned as text)."""
    try:
        return np.array(words, dtype=np.float64), None
    except ValueError:
        pass
    for index, word in enumerate(words):
        try:
            float(word)
        except ValueError:
            return np.array(words[:index], dtype=np.float64), word.decode("ascii", "replace")
    return np.array(words, dtype=np.float64), None  # pragma: no cover - numpy refused


def _ascii_element(element: PlyElement, numbers: np.ndarray, pos: int):
    n, props = element.count, element.properties
    k = len(props)
    left = len(numbers) - pos
    if not any(p.count_type for p in props):
        if n * k > left:
            raise _too_few(element, left // max(k, 1))
        block = numbers[pos : pos + n * k].reshape(n, k)
        return {p.name: block[:, i] for i, p in enumerate(props)}, pos + n * k
    if n == 0:
        return _empty(props), pos
    # Fast path as for binary data: every list as long as the first record's.
    layout, width, at = [], 0, pos
    for p in props:
        if p.count_type:
            if at >= len(numbers):
                raise _too_few(element, 0)
            count = _count(numbers[at], element, record=0, prop=p)
            layout.append((width, count))
            width += 1 + count
            at += 1 + count
        else:
            layout.append((width, None))
            width += 1
            at += 1
    if n * width <= left:
        block = numbers[pos : pos + n * width].reshape(n, width)
        if all(c is None or (block[:, w] == c).all() for w, c in layout):
            values = {}
            for p, (w, c) in zip(props, layout, strict=True):
                if c is None:
                    values[p.name] = block[:, w]
                else:
                    values[p.name] = PlyList(
                        np.full(n, c, np.int64), block[:, w + 1 : w + 1 + c].reshape(-1)
                    )
            return values, pos + n * width
    return _ascii_walk(element, numbers, pos)


def _ascii_walk(element: PlyElement, numbers: np.ndarray, pos: int):
    props = element.properties
    starts: list[list[int]] = [[] for _ in props]
    counts: list[list[int]] = [[] for _ in props]
    total = len(numbers)
    for record in range(element.count):
        for i, p in enumerate(props):
            if pos >= total:
                raise _too_few(element, record)
            if p.count_type:
                count = _count(numbers[pos], element, record=record, prop=p)
                if pos + 1 + count > total:
                    raise _too_few(element, record)
                starts[i].append(pos + 1)
                counts[i].append(count)
                pos += 1 + count
            else:
                starts[i].append(pos)
                pos += 1
    values = {}
    for i, p in enumerate(props):
        first = np.asarray(starts[i], np.int64)
        if p.count_type:
            c = np.asarray(counts[i], np.int64)
            index = np.repeat(first - np.cumsum(c) + c, c) + np.arange(int(c.sum()))
            values[p.name] = PlyList(c, numbers[index])
        else:
            values[p.name] = numbers[first]
    return values, pos


def _count(value: float, element: PlyElement, *, record: int, prop: PlyProperty) -> int:
    if not (np.isfinite(value) and value >= 0 and value == int(value) and value < 1 << 31):
        raise _PlyError(f"{element.name} {record}: the list {prop.name!r} has {value:g} entries")
    return int(value)
