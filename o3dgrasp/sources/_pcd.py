"""PCD files (Point Cloud Library) read with NumPy: the header and the data.

Open3D's PCD reader crashed the process with a segmentation fault on a damaged header
(``COUNT 1 2147483647 1``, found by tools/fuzz.py) and read a truncated file as
uninitialised memory, so PCD is read here: ASCII, binary and binary_compressed (LZF, in
Python).  :mod:`o3dgrasp.sources.headers` re-exports these names.
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import SourceError

__all__ = ["PcdError", "PcdField", "PcdHeader", "lzf_decompress", "pcd_header", "read_pcd"]

_MAX_HEADER_BYTES = 1 << 16


def _header_lines(path: str | os.PathLike[str], end: bytes) -> tuple[list[str], int] | None:
    """The header lines up to and including the line starting with *end*, and its length."""
    try:
        with open(path, "rb") as f:
            head = f.read(_MAX_HEADER_BYTES)
    except OSError:
        return None
    lines, offset = [], 0
    while offset < len(head):
        newline = head.find(b"\n", offset)
        if newline < 0:
            return None
        raw = head[offset:newline]
        offset = newline + 1
        try:
            line = raw.decode("ascii").strip()
        except UnicodeDecodeError:
            return None
        lines.append(line)
        if line.startswith(end.decode()):
            return lines, offset
    return None


_PCD_TYPES = {("F", 4): "f4", ("F", 8): "f8", ("I", 1): "i1", ("I", 2): "i2", ("I", 4): "i4",
              ("I", 8): "i8", ("U", 1): "u1", ("U", 2): "u2", ("U", 4): "u4", ("U", 8): "u8"}
_PCD_DATA = ("ascii", "binary", "binary_compressed")
#: More values per point than this is no point cloud (and would only exhaust memory).
_PCD_MAX_VALUES = 4096


@dataclass(frozen=True, slots=True)
class PcdField:
    name: str
    type: str  # NumPy type code, little-endian as PCD files are
    count: int


@dataclass(frozen=True, slots=True)
class PcdHeader:
    """A parsed PCD header; ``header_bytes`` is where the data starts."""

    points: int
    data: str  # "ascii", "binary" or "binary_compressed"
    fields: tuple[PcdField, ...]
    header_bytes: int

    @property
    def point_bytes(self) -> int:
        return sum(np.dtype(f.type).itemsize * f.count for f in self.fields)


class PcdError(SourceError):
    """A PCD file that cannot be read; ``reason`` says why without naming the file.

    ``truncated`` is True when the file ends before the points its header promises.
    """

    def __init__(self, path: Path, reason: str, *, truncated: bool = False) -> None:
        super().__init__(f"{path}: cannot read the PCD file ({reason})")
        self.path = path
        self.reason = reason
        self.truncated = truncated


class _PcdError(Exception):
    def __init__(self, reason: str, *, truncated: bool = False) -> None:
        super().__init__(reason)
        self.truncated = truncated


def _parse_pcd_header(lines: list[str], header_bytes: int) -> PcdHeader:
    values: dict[str, list[str]] = {}
    for line in lines:
        if line and not line.startswith("#"):
            key, *rest = line.split()
            values[key.upper()] = rest
    try:
        names = values["FIELDS"]
        sizes = [int(s) for s in values["SIZE"]]
        types = [t.upper() for t in values["TYPE"]]
        counts = [int(c) for c in values.get("COUNT", ["1"] * len(names))]
        data = values["DATA"][0].lower()
        if "POINTS" in values:
            points = int(values["POINTS"][0])
        else:
            points = int(values["WIDTH"][0]) * int(values.get("HEIGHT", ["1"])[0])
    except (KeyError, IndexError, ValueError):
        raise _PcdError("the header lacks FIELDS, SIZE, TYPE, POINTS or DATA, or has a word "
                        "where a number belongs") from None
    if not names or not len(names) == len(sizes) == len(types) == len(counts):
        raise _PcdError(f"the header lists {len(names)} FIELDS, {len(sizes)} SIZE, "
                        f"{len(types)} TYPE and {len(counts)} COUNT entries")
    if data not in _PCD_DATA:
        raise _PcdError(f"unknown DATA {data[:20]!r} (expected ascii, binary or binary_compressed)")
    if points < 0:
        raise _PcdError(f"POINTS {points} is negative")
    if any(c < 1 for c in counts) or sum(counts) > _PCD_MAX_VALUES:
        raise _PcdError(f"COUNT {' '.join(map(str, counts))[:40]}: each field needs 1 or more "
                        f"values, all of them at most {_PCD_MAX_VALUES} per point")
    fields = []
    for name, size, kind, count in zip(names, sizes, types, counts, strict=True):
        if (kind, size) not in _PCD_TYPES:
            raise _PcdError(f"the field {name!r} has TYPE {kind[:4]!r} and SIZE {size}")
        fields.append(PcdField(name, "<" + _PCD_TYPES[kind, size], count))
    return PcdHeader(points, data, tuple(fields), header_bytes)


def pcd_header(path: str | os.PathLike[str]) -> PcdHeader | None:
    """The PCD header of *path*, or None if it does not parse."""
    parsed = _header_lines(path, b"DATA")
    if parsed is None:
        return None
    try:
        return _parse_pcd_header(*parsed)
    except _PcdError:
        return None


def read_pcd(path: str | os.PathLike[str]) -> tuple[PcdHeader, dict[str, np.ndarray]]:
    """Read a PCD file (ASCII, binary or binary_compressed).

    Returns
    -------
    header : PcdHeader
    fields : dict
        ``{name: (N, count) float64}`` for every field.

    Raises
    ------
    PcdError
        No PCD header (``reason`` starts "no PCD header"), a malformed header, fewer
        points than the header promises (``truncated``), a word that is not a number, or
        compressed data that does not decompress.
    SourceError
        The file cannot be opened.
    """
    p = Path(path)
    parsed = _header_lines(p, b"DATA")
    if parsed is None:
        raise PcdError(p, "no PCD header: no DATA line in the first "
                          f"{_MAX_HEADER_BYTES} bytes")
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise SourceError(f"{p}: cannot read ({exc.strerror})") from None
    try:
        header = _parse_pcd_header(*parsed)
        body = memoryview(data)[header.header_bytes:]
        if header.data == "ascii":
            columns = _pcd_ascii(header, bytes(body))
        elif header.data == "binary":
            columns = _pcd_binary(header, body)
        else:
            columns = _pcd_compressed(header, body)
    except _PcdError as exc:
        raise PcdError(p, str(exc), truncated=exc.truncated) from None
    return header, columns


def _pcd_short(header: PcdHeader, have: int) -> _PcdError:
    return _PcdError(f"the header promises {header.points} points, the file holds {have}",
                     truncated=True)


def _pcd_ascii(header: PcdHeader, body: bytes) -> dict[str, np.ndarray]:
    width = sum(f.count for f in header.fields)
    rows = []
    for line in body.splitlines():
        words = line.split()
        if not words:
            continue
        if len(rows) == header.points:
            break
        if len(words) != width:
            raise _PcdError(f"point {len(rows) + 1}: expected {width} numbers, got "
                            f"{b' '.join(words)[:40].decode('ascii', 'replace')!r}")
        rows.append(words)
    if len(rows) < header.points:
        raise _pcd_short(header, len(rows))
    try:
        table = np.array(rows, dtype=np.float64).reshape(len(rows), width)
    except ValueError:
        raise _PcdError("the points hold a word that is not a number") from None
    out, at = {}, 0
    for f in header.fields:
        out[f.name] = table[:, at:at + f.count]
        at += f.count
    return out


def _pcd_binary(header: PcdHeader, body: memoryview) -> dict[str, np.ndarray]:
    dtype = np.dtype([(f"f{i}", f.type, (f.count,)) for i, f in enumerate(header.fields)])
    if header.points * dtype.itemsize > len(body):
        raise _pcd_short(header, len(body) // dtype.itemsize)
    records = np.frombuffer(body, dtype, count=header.points)
    return {f.name: records[f"f{i}"].reshape(header.points, f.count).astype(np.float64)
            for i, f in enumerate(header.fields)}


def _pcd_compressed(header: PcdHeader, body: memoryview) -> dict[str, np.ndarray]:
    """Two uint32 sizes, then LZF data holding each field for all points in turn."""
    if len(body) < 8:
        raise _pcd_short(header, 0)
    packed_size, size = struct.unpack_from("<II", body)
    if size != header.points * header.point_bytes:
        raise _PcdError(f"the compressed data unpacks to {size} bytes, {header.points} points "
                        f"take {header.points * header.point_bytes}")
    if 8 + packed_size > len(body):
        raise _PcdError(f"the compressed data is cut short ({len(body) - 8} of {packed_size} "
                        "bytes)", truncated=True)
    raw = lzf_decompress(bytes(body[8:8 + packed_size]), size)
    out, at = {}, 0
    for f in header.fields:
        n = header.points * f.count
        values = np.frombuffer(raw, f.type, count=n, offset=at)
        out[f.name] = values.reshape(header.points, f.count).astype(np.float64)
        at += n * np.dtype(f.type).itemsize
    return out


def lzf_decompress(data: bytes, size: int) -> bytes:
    """Decompress LZF data (liblzf's format, as PCD's binary_compressed uses) to *size* bytes.

    Raises ``_PcdError`` when the data is corrupt or does not unpack to exactly *size*.
    """
    out = bytearray()
    i, n = 0, len(data)
    while i < n:
        ctrl = data[i]
        i += 1
        if ctrl < 32:  # a run of ctrl + 1 literal bytes
            length = ctrl + 1
            if i + length > n or len(out) + length > size:
                raise _PcdError("the compressed data is corrupt (a literal run overflows)")
            out += data[i:i + length]
            i += length
            continue
        length = ctrl >> 5  # a back reference
        if length == 7:
            if i >= n:
                raise _PcdError("the compressed data is corrupt (cut inside a reference)")
            length += data[i]
            i += 1
        length += 2
        if i >= n:
            raise _PcdError("the compressed data is corrupt (cut inside a reference)")
        start = len(out) - ((ctrl & 0x1F) << 8) - data[i] - 1
        i += 1
        if start < 0 or len(out) + length > size:
            raise _PcdError("the compressed data is corrupt (a reference points outside)")
        if start + length <= len(out):
            out += out[start:start + length]
        else:  # overlapping: a repeating pattern
            period = len(out) - start
            pattern = bytes(out[start:])
            out += (pattern * (length // period + 1))[:length]
    if len(out) != size:
        raise _PcdError(f"the compressed data unpacks to {len(out)} of {size} bytes",
                        truncated=True)
    return bytes(out)
