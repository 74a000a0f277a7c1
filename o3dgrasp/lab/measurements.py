"""The measurement CSV: points ``x, y`` (optionally ``z``) and pressure repeats per point.

Points are as the file has them, in the part file's frame and units; :attr:`Measurements.xyz_mm`
gives them in mm.  Pressures are taken as recorded (mbar of vacuum in the paper).
"""

from __future__ import annotations

import csv
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import _checks
from ..errors import InvalidInputError, SourceError

__all__ = ["Measurements", "read_measurements"]

# Pressure repeats: "p", "p1", "p_2", "pressure", "pressure 3", optionally with a unit in
# brackets ("p1 [mbar]", "pressure_2 (mbar)").
_PRESSURE_RE = re.compile(r"^(p|pressure)[ _-]?\d*$")
_UNIT_RE = re.compile(r"\s*[\[(][^\])]*[\])]\s*$")


@dataclass(frozen=True, slots=True)
class Measurements:
    """Pressure measurements read from a CSV file.

    Attributes
    ----------
    path : str
    lines : (n,) int64
        Line number (1-based) of each point in the file, for error messages.
    xyz : (n, 3) float64
        Points as written, in the part file's units; z is NaN when the file has none.
    has_z : bool
    mm_per_unit : float
    pressure : (n, k) float64
        The k repeats per point (mbar, as recorded); NaN for an empty cell.
    pressure_columns : tuple of str
        Header names of the repeat columns.
    """

    path: str
    lines: np.ndarray
    xyz: np.ndarray
    has_z: bool
    mm_per_unit: float
    pressure: np.ndarray
    pressure_columns: tuple[str, ...]

    def __len__(self) -> int:
        return len(self.lines)

    @property
    def xyz_mm(self) -> np.ndarray:
        return self.xyz * self.mm_per_unit

    @property
    def pressure_mean(self) -> np.ndarray:
        """Mean over the repeats of each point, (n,)."""
        return np.nanmean(self.pressure, axis=1)

    @property
    def pressure_spread(self) -> np.ndarray:
        """Sample standard deviation of each point's repeats, (n,); NaN with one repeat."""
        count = np.count_nonzero(~np.isnan(self.pressure), axis=1)
        mean = self.pressure_mean
        sq = np.nansum((self.pressure - mean[:, None]) ** 2, axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(count > 1, np.sqrt(sq / (count - 1)), np.nan)


@dataclass(frozen=True, slots=True)
class _Header:
    """The header of a measurement file: what a cell's error message names."""

    path: Path
    names: tuple[str, ...]
    line: int
    decimal_comma: bool


def _column_key(name: str) -> str:
    return _UNIT_RE.sub("", name.strip().lower()).strip()


def _sniff_delimiter(header: str) -> str:
    for delimiter in (",", ";", "\t"):
        if delimiter in header:
            return delimiter
    return ","


def _parse_number(text: str, *, decimal_comma: bool) -> float:
    cleaned = text.strip()
    if decimal_comma:
        cleaned = cleaned.replace(",", ".")
    value = float(cleaned)  # ValueError for anything that is not a number
    if not math.isfinite(value):
        raise ValueError(text)
    return value


def _read_text(p: Path) -> str:
    if not p.is_file():
        raise SourceError(f"{p}: no such measurement file")
    try:
        return p.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise SourceError(f"{p}: not a UTF-8 text file") from None
    except OSError as exc:
        raise SourceError(f"{p}: cannot read ({exc.strerror})") from None


def _split_rows(p: Path, text: str) -> tuple[_Header, list[tuple[int, list[str]]]]:
    """The header and the data rows ``(line number, fields)``, skipping blanks and comments."""
    rows: list[tuple[int, list[str]]] = []
    header: list[str] | None = None
    header_line = 0
    delimiter = ","
    for number, line in enumerate(text.splitlines(), start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        if header is None:
            delimiter = _sniff_delimiter(line)
        fields = next(csv.reader([line], delimiter=delimiter))
        if header is None:
            header, header_line = fields, number
        else:
            rows.append((number, fields))
    if header is None:
        raise InvalidInputError(f"{p}: the file is empty (expected a header line and points)")
    return _Header(p, tuple(header), header_line, decimal_comma=delimiter != ","), rows


def _columns(header: _Header) -> tuple[dict[str, int], list[int]]:
    """The 1-based column of each known name, and the 0-based pressure columns."""
    p, names, line = header.path, header.names, header.line
    keys = [_column_key(h) for h in names]
    seen: dict[str, int] = {}
    for col, key in enumerate(keys, start=1):
        if key in seen:
            raise InvalidInputError(
                f"{p}:{line}: column {col} {names[col - 1].strip()!r} repeats column {seen[key]}"
            )
        seen[key] = col
    listed = ", ".join(h.strip() for h in names)
    for needed in ("x", "y"):
        if needed not in seen:
            raise InvalidInputError(f"{p}:{line}: no column {needed!r} (the header has: {listed})")
    pressure_cols = [c for c, key in enumerate(keys) if _PRESSURE_RE.match(key)]
    if not pressure_cols:
        raise InvalidInputError(
            f"{p}:{line}: no pressure column (expected p1, p2, ... or pressure, "
            f"pressure_1, ...; the header has: {listed})"
        )
    return seen, pressure_cols


def read_measurements(path: str | os.PathLike[str], *, mm_per_unit: float = 1.0) -> Measurements:
    """Read a measurement CSV: ``x, y`` (optionally ``z``) and one or more pressure columns.

    The first line that is neither blank nor a ``#`` comment is the header.  Column names
    are matched case-insensitively, ignoring a trailing unit in brackets (``p1 [mbar]``).
    Pressure repeats are the columns named ``p``, ``p1``, ``p_2``, ``pressure``,
    ``pressure_3`` ...; other columns (``id``, ``approach_x`` ...) are ignored.  The
    delimiter is taken from the header (comma, semicolon or tab); with semicolons or tabs a
    decimal comma is accepted.  An empty pressure cell is a missing repeat; every point
    needs at least one.

    Parameters
    ----------
    path : path-like
    mm_per_unit : float
        Millimetres per unit of the file's coordinates (the part file's units).

    Raises
    ------
    SourceError
        Missing, unreadable or not UTF-8 text.
    InvalidInputError
        Empty file, missing columns, a non-numeric cell, a row of the wrong length: the
        message names the file, the line and the column.

    Examples
    --------
    >>> m = read_measurements("samples/measurements/hex_plate_pad_small.csv")
    >>> len(m), m.pressure_columns[:2]
    (53, ('p1', 'p2'))
    """
    mm_per_unit = _checks.positive("mm_per_unit", mm_per_unit)
    p = Path(path)
    header, rows = _split_rows(p, _read_text(p))
    seen, pressure_cols = _columns(header)
    if not rows:
        raise InvalidInputError(f"{p}: no measurement rows after the header on line {header.line}")

    coord_cols = [seen["x"] - 1, seen["y"] - 1] + ([seen["z"] - 1] if "z" in seen else [])
    xyz = np.full((len(rows), 3), np.nan)
    pressure = np.full((len(rows), len(pressure_cols)), np.nan)
    lines = np.empty(len(rows), dtype=np.int64)
    for k, row in enumerate(rows):
        number, fields = row
        if len(fields) != len(header.names):
            raise InvalidInputError(
                f"{p}:{number}: expected {len(header.names)} columns like the header, "
                f"got {len(fields)}"
            )
        lines[k] = number
        for target, col in enumerate(coord_cols):
            xyz[k, target] = _cell(header, row, col, empty_ok=False)
        for target, col in enumerate(pressure_cols):
            pressure[k, target] = _cell(header, row, col, empty_ok=True)
        if np.isnan(pressure[k]).all():
            names = ", ".join(header.names[c].strip() for c in pressure_cols)
            raise InvalidInputError(f"{p}:{number}: no pressure value (columns {names} are empty)")
    return Measurements(
        path=str(p),
        lines=lines,
        xyz=xyz,
        has_z="z" in seen,
        mm_per_unit=mm_per_unit,
        pressure=pressure,
        pressure_columns=tuple(header.names[c].strip() for c in pressure_cols),
    )


def _cell(header: _Header, row: tuple[int, list[str]], col: int, *, empty_ok: bool) -> float:
    """The number in column *col* (0-based) of *row*; NaN for an empty cell if *empty_ok*."""
    number, fields = row
    raw = fields[col]
    where = f"{header.path}:{number}: column {col + 1} ({header.names[col].strip()!r})"
    if not raw.strip():
        if empty_ok:
            return math.nan
        raise InvalidInputError(f"{where} is empty")
    try:
        return _parse_number(raw, decimal_comma=header.decimal_comma)
    except ValueError:
        raise InvalidInputError(f"{where}: {raw.strip()!r} is not a finite number") from None
