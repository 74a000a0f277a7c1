"""Where part geometry comes from: sources turn a file into a triangle mesh, found by entry points.

A *source* reads one family of files (CAD meshes, point-cloud scans, a site's own format)
and returns the part's :class:`Geometry`: a triangle mesh in the object frame, in the
units it declares.  Sources are registered in the entry-point group
``o3dgrasp.sources``; o3dgrasp's own ``mesh``, ``pointcloud`` and ``step`` sources are registered
there exactly as a third party's would be (see docs/plugins.md)::

    [project.entry-points."o3dgrasp.sources"]
    mesh = "o3dgrasp.sources.mesh:MeshSource"

The entry point names a class (instantiated without arguments) or an object with

``description`` : str
    One line for ``o3dgrasp sources``.
``suffixes`` : tuple of str
    The file suffixes it reads (for the listing and error messages only).
``accepts(path) -> bool``
    Whether the file is one of its own, judged by its content where the suffix is
    ambiguous (a PLY with faces is a mesh, one without is a point cloud).  It must be
    cheap and must not raise.
``load(path, options) -> Geometry``
    Read the file.  Bad input raises :class:`~o3dgrasp.errors.SourceError` (cannot
    read) or :class:`~o3dgrasp.errors.InvalidInputError` (bad geometry) with a one-line
    message that names the file.

A plugin that fails to import is listed as broken (``o3dgrasp sources``) and skipped when
sources are picked by content; it never stops the command line.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

from ..errors import InvalidInputError, O3dGraspError, SourceError

__all__ = [
    "ENTRY_POINT_GROUP",
    "Geometry",
    "LoadOptions",
    "Source",
    "SourceEntry",
    "detect_source",
    "get_source",
    "installed_sources",
    "read_geometry",
]

logger = logging.getLogger(__name__)

ENTRY_POINT_GROUP = "o3dgrasp.sources"

#: o3dgrasp's own sources, exactly as pyproject.toml registers them.  Each is used only
#: when the installed metadata lacks it (running from a source tree, or an install older
#: than its entry point), so that a stale install never loses a reader.
BUILTIN_SOURCES: dict[str, str] = {
    "mesh": "o3dgrasp.sources.mesh:MeshSource",
    "pointcloud": "o3dgrasp.sources.pointcloud:PointCloudSource",
    "step": "o3dgrasp.sources.step:StepSource",
}
_OWN_DISTRIBUTION = "o3dgrasp"


@dataclass(frozen=True, slots=True)
class LoadOptions:
    """What a source is told besides the path.

    Attributes
    ----------
    units : str or None
        The length unit the caller says the file is in (``mm``, ``m`` or ``in``); None
        when the caller said nothing: a source whose files declare their unit (STEP) uses
        the declaration, every other source millimetres.
    pixel_size_mm : float
        The projection pixel size the part will be used at; a source that samples
        (a point cloud) resolves the surface at this size.
    params : mapping of str to str
        Source-specific options (``--source-option KEY=VALUE``); a source rejects keys
        it does not know.
    """

    units: str | None = None
    pixel_size_mm: float = 1.0
    params: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "params", dict(self.params))


@dataclass(frozen=True, slots=True)
class Geometry:
    """What a source returns: the part as a triangle mesh, in the object frame.

    Attributes
    ----------
    vertices : (N, 3) float64
        In ``units``, in the file's own frame (results are reported in this frame).
    triangles : (M, 3) int64
        Indices into ``vertices``.
    units : str
        The length unit of ``vertices`` (normally ``LoadOptions.units``, mm when that is
        None; a STEP file's declared unit).
    seen_from : (3,) float64 or None
        For a one-sided scan: unit vector, object frame, from the part towards the
        sensor.  Only the view facing it is then used (the others show surfaces the
        scan never saw).  None for geometry that is complete on every side.
    summary : str
        One line for the log (``-v``), e.g. how many points a scan had.
    bodies : tuple of (str, (K,) int64)
        Named parts the file holds (a STEP assembly's parts): each name with the rows of
        ``triangles`` that make it. Empty: the mesh is split into its connected bodies
        (:mod:`o3dgrasp.sources.bodies`).
    plane_normals : (M, 3) float64 or None
        For triangles on a planar CAD face, the face's exact outward unit normal; NaN rows
        for the others (curved faces). None when the source knows no faces.
    """

    vertices: Any
    triangles: Any
    units: str = "mm"
    seen_from: Any = None
    summary: str = ""
    bodies: tuple = ()
    plane_normals: Any = None


@runtime_checkable
class Source(Protocol):
    """The interface a geometry source implements (see the module docstring)."""

    description: str
    suffixes: tuple[str, ...]

    def accepts(self, path: Path) -> bool: ...

    def load(self, path: Path, options: LoadOptions) -> Geometry: ...


@dataclass(frozen=True, slots=True)
class SourceEntry:
    """One registered source, loaded or broken.

    ``target`` is the entry point's ``module:attr``; ``distribution`` the package that
    registered it; ``error`` says why a broken one could not be loaded.
    """

    name: str
    target: str
    distribution: str
    source: Source | None
    error: str = ""

    @property
    def broken(self) -> bool:
        return self.source is None

    @property
    def builtin(self) -> bool:
        return self.distribution.split(" ")[0] == _OWN_DISTRIBUTION

    @property
    def description(self) -> str:
        if self.source is None:
            return ""
        text = getattr(self.source, "description", "") or (type(self.source).__doc__ or "")
        return text.strip().splitlines()[0] if text.strip() else ""

    @property
    def suffixes(self) -> tuple[str, ...]:
        return tuple(getattr(self.source, "suffixes", ()) or ())


def installed_sources() -> tuple[SourceEntry, ...]:
    """Every source registered in ``o3dgrasp.sources``, in the order they are tried.

    Plugins from other packages come first (each in name order), o3dgrasp's own last, so
    that a site plugin may take over a format the built-in sources also read.  A plugin
    that cannot be imported, or is not a source, is returned with ``broken`` True.
    """
    from importlib.metadata import entry_points

    found: list[tuple[str, str, str, Any]] = []
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        dist = getattr(ep, "dist", None)
        label = f"{dist.name} {dist.version}" if dist is not None else "?"
        found.append((ep.name, ep.value, label, ep))
    own = {name for name, _, label, _ in found if label.split(" ")[0] == _OWN_DISTRIBUTION}
    # Running from a source tree, or an install that predates some of the entry points
    # (an editable install made before the step source was added).
    for name, target in BUILTIN_SOURCES.items():
        if name not in own:
            found.append((name, target, f"{_OWN_DISTRIBUTION} (built in)", None))

    def is_own(label: str) -> bool:
        return label.split(" ")[0] == _OWN_DISTRIBUTION

    # Names are claimed o3dgrasp's own first, so a plugin can never shadow a built-in;
    # sources are tried plugins first.
    owner: dict[str, str] = {}
    for name, _, label, _ in sorted(found, key=lambda f: (not is_own(f[2]), f[0], f[2])):
        owner.setdefault(name, label)
    found.sort(key=lambda f: (is_own(f[2]), f[0], f[2]))
    entries: list[SourceEntry] = []
    loaded: set[str] = set()
    for name, target, label, ep in found:
        if owner[name] != label or name in loaded:
            error = f"name already taken by {owner[name]}"
            entries.append(SourceEntry(name, target, label, None, error))
        else:
            loaded.add(name)
            entries.append(_load_entry(name, target, label=label, ep=ep))
    return tuple(entries)


def _load_entry(name: str, target: str, *, label: str, ep) -> SourceEntry:
    try:
        obj = ep.load() if ep is not None else _load_target(target)
        if isinstance(obj, type):
            obj = obj()
    except Exception as exc:  # noqa: BLE001 - a broken plugin must never take the CLI down
        return SourceEntry(name, target, label, None, f"{type(exc).__name__}: {exc}")
    missing = [m for m in ("accepts", "load") if not callable(getattr(obj, m, None))]
    if missing:
        return SourceEntry(
            name, target, label, None, f"not a source: no {' or '.join(missing)}() method"
        )
    return SourceEntry(name, target, label, obj)


def _load_target(target: str):
    import importlib

    module, _, attr = target.partition(":")
    obj = importlib.import_module(module)
    for part in filter(None, attr.split(".")):
        obj = getattr(obj, part)
    return obj


def get_source(name: str) -> Source:
    """The installed source called *name*.

    Raises
    ------
    InvalidInputError
        No source has that name, or it is broken (the message says why).
    """
    entries = installed_sources()
    for entry in entries:
        if entry.name == name:
            if entry.broken:
                raise InvalidInputError(
                    f"source {name!r} ({entry.target}, from {entry.distribution}) is broken: "
                    f"{entry.error}"
                )
            return entry.source
    names = ", ".join(e.name for e in entries if not e.broken) or "none"
    raise InvalidInputError(f"unknown source {name!r} (installed: {names}; see `o3dgrasp sources`)")


def detect_source(path: str | os.PathLike[str]) -> tuple[str, Source]:
    """The first installed source that accepts *path* (see :func:`installed_sources`).

    Raises
    ------
    SourceError
        The file does not exist, or no source accepts it.
    """
    p = Path(path)
    if not p.exists():
        raise SourceError(f"{p}: no such file")
    entries = installed_sources()
    for entry in entries:
        if entry.broken:
            logger.info("source %r skipped: it is broken (%s)", entry.name, entry.error)
            continue
        try:
            accepted = bool(entry.source.accepts(p))
        except Exception as exc:  # noqa: BLE001 - a plugin's sniffing bug only makes it decline
            logger.info("source %r failed to inspect %s: %s", entry.name, p, exc)
            accepted = False
        if accepted:
            return entry.name, entry.source
    if not p.is_file():
        raise SourceError(f"{p}: not a regular file")
    readers = "; ".join(
        f"{e.name}: {' '.join(e.suffixes)}" for e in entries if not e.broken and e.suffixes
    )
    raise SourceError(
        f"{p}: unsupported format {p.suffix or '(no suffix)'!r}: no installed source reads it "
        f"({readers}; see `o3dgrasp sources`)"
    )


def read_geometry(
    path: str | os.PathLike[str], options: LoadOptions | None = None, *, source: str | None = None
) -> tuple[str, Geometry]:
    """Read *path* with the named source, or with the first that accepts the file.

    Returns
    -------
    name : str
        The source that read it.
    geometry : Geometry

    Raises
    ------
    SourceError, InvalidInputError
        From the source; any other exception a plugin raises becomes a SourceError
        that names the file and the source.
    """
    options = options or LoadOptions()
    if source is None:
        name, reader = detect_source(path)
    else:
        name, reader = source, get_source(source)
    try:
        geometry = reader.load(Path(path), options)
    except O3dGraspError:
        raise
    except Exception as exc:  # a plugin bug: still one line, naming who failed
        first = (str(exc).strip().splitlines() or [""])[0]
        raise SourceError(
            f"{path}: the {name!r} source failed: {type(exc).__name__}: {first}"
        ) from exc
    if not isinstance(geometry, Geometry):
        raise SourceError(
            f"{path}: the {name!r} source returned {type(geometry).__name__}, not a Geometry"
        )
    return name, geometry
