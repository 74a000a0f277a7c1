"""A catalogue of parts: a folder of part files or a manifest (CSV or TOML) listing them.

Reading a catalogue reads no geometry: it lists the part files, the options each is read
with and the name its outputs get.  Which bodies a multi-body file holds is found when
the file is read, on a worker (:mod:`o3dgrasp.batch.work`).

Paths
-----
Every part gets the path string that ``o3dgrasp grasp`` would be given for it from the
same current folder, and that string is what its JSON document names (``part.path``):

- a folder catalogue: ``Path(CATALOGUE) / RELATIVE``, e.g. ``samples/parts/hex_plate.stl``
  for ``o3dgrasp batch samples/parts/``;
- a manifest: an absolute path as written, a relative one as ``Path(MANIFEST).parent /
  PATH`` (relative to the manifest's folder), e.g. ``lab/parts/a.stl`` for ``parts/a.stl``
  in ``lab/catalogue.csv``.  Gripper paths in a manifest are read the same way.

Names
-----
A part's outputs are named after its file's stem (``hex_plate.json``).  Files whose stems
collide (``plate.stl`` and ``plate.step``, or ``a/plate.stl`` and ``b/plate.stl``) get a
suffix made of what tells them apart (``plate-stl``, ``plate-step``; ``plate-a-stl``,
``plate-b-stl``), so a name depends only on the catalogue, never on the order parts
finish in.  A manifest may give a part's name itself (``name``).
"""

from __future__ import annotations

import csv
import hashlib
import io
import os
import re
from collections import defaultdict
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

from .. import _checks
from ..errors import InvalidInputError, SourceError
from ..settings import check_units

__all__ = [
    "MANIFEST_COLUMNS",
    "RESERVED_NAMES",
    "Catalogue",
    "PartEntry",
    "body_name",
    "part_suffixes",
    "read_catalogue",
]

#: The columns of a CSV manifest (and the keys of a TOML manifest's ``[[part]]`` tables).
MANIFEST_COLUMNS = (
    "path",
    "name",
    "body",
    "units",
    "mass",
    "density",
    "source",
    "options",
    "grippers",
)

#: Output names a part may not take: the batch's own files.
RESERVED_NAMES = frozenset({"catalogue", "index"})

_UNSAFE = re.compile(r"[^\w.\-+=@,]+")


@dataclass(frozen=True, slots=True)
class PartEntry:
    """One part file of a catalogue and how to read it.

    Attributes
    ----------
    path : str
        The file, as its JSON document names it (see the module docstring).
    name : str
        Its outputs' name, unique in the catalogue (``NAME.json``); a multi-body file's
        bodies add their label (``NAME.LABEL.json``).
    body : str or None
        Only this body of the file (its name or index); None: every body.
    units, source : str or None
        As ``--units`` and ``--source``; None: the run's.
    options : tuple of (str, str)
        Source options, on top of the run's ``--source-option``.
    mass_kg, density_g_cm3 : float or None
        As ``--mass`` and ``--density``; None: the run's.
    grippers : tuple of str
        Gripper files for this part; empty: the run's ``--gripper`` files.
    """

    path: str
    name: str
    body: str | None = None
    units: str | None = None
    source: str | None = None
    options: tuple[tuple[str, str], ...] = ()
    mass_kg: float | None = None
    density_g_cm3: float | None = None
    grippers: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True)
class Catalogue:
    """The parts of a catalogue, in a stable order (folder: by path; manifest: as listed).

    Attributes
    ----------
    location : str
        The folder or manifest, as given.
    kind : {"folder", "csv", "toml"}
    parts : tuple of PartEntry
    """

    location: str
    kind: str
    parts: tuple[PartEntry, ...]

    def __len__(self) -> int:
        return len(self.parts)


def part_suffixes() -> frozenset[str]:
    """The file suffixes the installed geometry sources read (``o3dgrasp sources``), lower case."""
    from ..sources import installed_sources

    return frozenset(s.lower() for e in installed_sources() if not e.broken for s in e.suffixes)


def read_catalogue(
    location: str | os.PathLike[str],
    *,
    suffixes: Iterable[str] | None = None,
    exclude: Iterable[str | os.PathLike[str]] = (),
) -> Catalogue:
    """The parts of a catalogue folder or manifest.

    Parameters
    ----------
    location : path-like
        A folder (every part file in it and its subfolders, hidden ones left out) or a
        manifest: ``.csv`` with a header row of :data:`MANIFEST_COLUMNS` (``path``
        required), or ``.toml`` with one ``[[part]]`` table per part.
    suffixes : iterable of str, optional
        Which files of a folder are parts (default: :func:`part_suffixes`).
    exclude : iterable of path-like
        Folders not to look into (the batch's output folder).

    Raises
    ------
    SourceError
        *location* does not exist or cannot be read.
    InvalidInputError
        A manifest with an unknown column or key, a bad value (units, mass …), no parts.

    Examples
    --------
    >>> cat = read_catalogue("samples/parts")  # doctest: +SKIP
    >>> [p.name for p in cat.parts][:3]  # doctest: +SKIP
    ['bent_bracket-step', 'bent_bracket-stl', 'card_guide']
    """
    text = os.fspath(location)
    p = Path(text)
    if p.is_dir():
        wanted = frozenset(s.lower() for s in (suffixes or part_suffixes()))
        return Catalogue(text, "folder", tuple(_folder_entries(p, wanted, exclude)))
    if not p.exists():
        raise SourceError(f"{text}: no such catalogue (a folder of parts or a .csv/.toml manifest)")
    suffix = p.suffix.lower().lstrip(".")
    if suffix not in ("csv", "toml"):
        raise InvalidInputError(
            f"{text}: a catalogue is a folder of parts or a manifest (.csv or .toml), "
            f"not {p.suffix or 'a file without suffix'!r}"
        )
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise SourceError(
            f"{text}: cannot be read ({exc.strerror or type(exc).__name__})"
        ) from None
    rows = _csv_rows(raw, where=text) if suffix == "csv" else _toml_rows(raw, where=text)
    if not rows:
        raise InvalidInputError(f"{text}: the manifest lists no parts")
    return Catalogue(text, suffix, tuple(_manifest_entries(p, rows, where=text)))


# ---------------------------------------------------------------- folders


def _folder_entries(root: Path, suffixes: frozenset[str], exclude) -> list[PartEntry]:
    skip = {os.path.realpath(e) for e in exclude}
    found: list[str] = []
    for folder, dirs, files in os.walk(root):
        dirs[:] = sorted(
            d
            for d in dirs
            if not d.startswith(".") and os.path.realpath(os.path.join(folder, d)) not in skip
        )
        rel = os.path.relpath(folder, root)
        for f in sorted(files):
            if not f.startswith(".") and Path(f).suffix.lower() in suffixes:
                found.append(f if rel == "." else os.path.join(rel, f))
    found.sort(key=lambda r: Path(r).parts)
    names = _names(found)
    return [PartEntry(str(root / r), n) for r, n in zip(found, names, strict=True)]


# ---------------------------------------------------------------- manifests


def _csv_rows(raw: bytes, *, where: str) -> list[tuple[str, dict]]:
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise InvalidInputError(f"{where}: a CSV manifest must be UTF-8 text") from None
    # Lines starting with # are comments, blank lines nothing.
    lines = [
        (n, line)
        for n, line in enumerate(text.splitlines(), start=1)
        if line.strip() and not line.lstrip().startswith("#")
    ]
    if not lines:
        return []
    reader = csv.reader(io.StringIO("\n".join(line for _, line in lines)))
    rows = list(reader)
    header = [h.strip().lower() for h in rows[0]]
    _checks.known_keys(dict.fromkeys(header), MANIFEST_COLUMNS, where=where, what="the header row")
    if "path" not in header:
        raise InvalidInputError(f"{where}: the header row has no `path` column")
    out = []
    for (n, _), values in zip(lines[1:], rows[1:], strict=True):
        if len(values) > len(header):
            raise InvalidInputError(f"{where}: line {n}: more fields than columns")
        row = {h: v.strip() for h, v in zip(header, values, strict=False) if v.strip()}
        out.append((f"line {n}", row))
    return out


def _toml_rows(raw: bytes, *, where: str) -> list[tuple[str, dict]]:
    import tomllib

    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise InvalidInputError(f"{where}: not a valid TOML file: {exc}") from None
    _checks.known_keys(data, ("part",), where=where, what="the manifest")
    parts = data.get("part", [])
    if not isinstance(parts, list) or not all(isinstance(t, dict) for t in parts):
        raise InvalidInputError(f"{where}: `part` must be an array of tables ([[part]])")
    out = []
    for k, table in enumerate(parts, start=1):
        _checks.known_keys(
            table, MANIFEST_COLUMNS, where=f"{where}: part {k}", what="a [[part]] table"
        )
        out.append((f"part {k}", table))
    return out


def _manifest_entries(
    manifest: Path, rows: list[tuple[str, dict]], *, where: str
) -> list[PartEntry]:
    """The entries of a manifest's rows (*rows*: ("line N" / "part N", values))."""
    base = manifest.parent
    fields = [_fields(row, where=f"{where}: {here}", base=base) for here, row in rows]
    explicit = ["name" in f for f in fields]
    # A file listed twice (another body, other options) is named once, then suffixed.
    unique = list(dict.fromkeys(_relative(f["path"], base) for f in fields))
    named = dict(zip(unique, _names(unique), strict=True))
    for f in fields:
        f.setdefault("name", named[_relative(f["path"], base)])
    given = [f["name"] for f in fields]
    taken: dict[str, int] = defaultdict(int)
    for i, name in enumerate(given):
        if explicit[i]:
            continue
        taken[name.casefold()] += 1
        if taken[name.casefold()] > 1:  # the same file listed twice (other body or options)
            given[i] = f"{name}-{taken[name.casefold()]}"
    first: dict[str, int] = {}
    for i, name in enumerate(given):
        j = first.setdefault(name.casefold(), i)
        if j != i:
            raise InvalidInputError(
                f"{where}: two parts share the name {name!r}: {_row(rows, fields, j)} "
                f"and {_row(rows, fields, i)}; give one another `name`"
            )
    return [PartEntry(**{**f, "name": n}) for f, n in zip(fields, given, strict=True)]


def _row(rows: list[tuple[str, dict]], fields: list[dict], i: int) -> str:
    """A manifest row as an error names it: ``line 3 (parts/a.stl)``."""
    return f"{rows[i][0]} ({rows[i][1].get('path', fields[i]['path'])})"


def _relative(path: str, base: Path) -> str:
    try:
        return os.path.relpath(path, base)
    except ValueError:  # another drive
        return path


def _resolve(text: str, base: Path) -> str:
    return text if os.path.isabs(text) else str(base / text)


def _fields(row: Mapping, *, where: str, base: Path) -> dict:
    """A manifest row's values, checked, as :class:`PartEntry` keywords."""
    path = row.get("path")
    if path is None or (isinstance(path, str) and not path.strip()):
        raise InvalidInputError(f"{where}: `path` is missing")
    if not isinstance(path, str):
        raise InvalidInputError(
            f"{where}: `path` must be a string (one part file), got {path!r}"
        )
    out: dict = {"path": _resolve(path.strip(), base)}
    if "name" in row:
        name = _text("name", row["name"], where=where)
        if _safe(name) != name or name.casefold() in RESERVED_NAMES:
            raise InvalidInputError(
                f"{where}: `name` {name!r} is not a file name for outputs (letters, digits, "
                "._-+=@, only; not catalogue or index)"
            )
        out["name"] = name
    if "body" in row:
        body = row["body"]
        if isinstance(body, bool) or not isinstance(body, int | str):
            raise InvalidInputError(f"{where}: `body` must be a name or an index, got {body!r}")
        out["body"] = str(body).strip()
    if "units" in row:
        try:
            out["units"] = check_units(_text("units", row["units"], where=where))
        except InvalidInputError as exc:
            raise InvalidInputError(f"{where}: {exc}") from None
    for key, field in (("mass", "mass_kg"), ("density", "density_g_cm3")):
        if key in row:
            out[field] = _checks.positive(key, _number(key, row[key], where=where), where=where)
    if "source" in row:
        out["source"] = _text("source", row["source"], where=where)
    if "options" in row:
        out["options"] = _options(row["options"], where=where)
    if "grippers" in row:
        value = row["grippers"]
        items = value.split(";") if isinstance(value, str) else value
        if not isinstance(items, list | tuple) or not all(isinstance(g, str) for g in items):
            raise InvalidInputError(f"{where}: `grippers` must be a list of gripper files")
        out["grippers"] = tuple(_resolve(g.strip(), base) for g in items if g.strip())
    return out


def _text(key: str, value, *, where: str) -> str:
    if not isinstance(value, str) or not value.strip():
        raise InvalidInputError(f"{where}: `{key}` must be a non-empty text, got {value!r}")
    return value.strip()


def _number(key: str, value, *, where: str) -> float:
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            raise InvalidInputError(f"{where}: `{key}` must be a number, got {value!r}") from None
    return value


def _options(value, *, where: str) -> tuple[tuple[str, str], ...]:
    """``sensor=-z;linear=0.01`` (CSV) or a table (TOML) as sorted (key, value) pairs."""
    if isinstance(value, str):
        pairs = []
        for item in filter(None, (s.strip() for s in value.split(";"))):
            key, sep, v = item.partition("=")
            if not sep or not key.strip():
                raise InvalidInputError(f"{where}: `options` are KEY=VALUE;KEY=VALUE, got {item!r}")
            pairs.append((key.strip(), v.strip()))
    elif isinstance(value, dict):
        pairs = [(str(k), v if isinstance(v, str) else _toml_text(v)) for k, v in value.items()]
    else:
        raise InvalidInputError(f"{where}: `options` must be a table or KEY=VALUE;… text")
    if len({k for k, _ in pairs}) != len(pairs):
        raise InvalidInputError(f"{where}: `options`: a key is given twice")
    return tuple(sorted(pairs))


def _toml_text(value) -> str:
    # Source options are text, as on the command line (--source-option KEY=VALUE).
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


# ---------------------------------------------------------------- names


def _safe(text: str) -> str:
    return _UNSAFE.sub("_", text).lstrip(".") or "part"


def _names(relatives: list[str]) -> list[str]:
    """Unique output names for relative part paths, each decided by the paths alone."""
    stems = [_safe(Path(r).stem) for r in relatives]
    groups: dict[str, list[int]] = defaultdict(list)
    for i, s in enumerate(stems):
        groups[s.casefold()].append(i)
    names = list(stems)
    for key, members in groups.items():
        if len(members) == 1 and key not in RESERVED_NAMES:
            continue
        for i in members:
            p = Path(relatives[i])
            tell = [*p.parent.parts, p.suffix.lstrip(".").lower() or "file"]
            names[i] = _safe("-".join([stems[i], *(t for t in tell if t not in (".", ""))]))
    # Last resort (a name like another file's suffixed one): a hash of the path.
    seen: dict[str, int] = defaultdict(int)
    for n in names:
        seen[n.casefold()] += 1
    for i, n in enumerate(names):
        if seen[n.casefold()] > 1:
            names[i] = f"{n}-{hashlib.sha1(relatives[i].encode()).hexdigest()[:6]}"
    return names


def body_name(name: str, label: str) -> str:
    """The outputs' name of the body *label* of the part *name* (``two_bodies.plate_a``)."""
    return f"{name}.{_safe(label).replace('.', '_')}" if label else name
