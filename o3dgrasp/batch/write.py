"""Where a catalogue run's files go, written by the client through :mod:`o3dgrasp._files`.

::

    DIR/<part>.json               the part's JSON document (as ``o3dgrasp grasp --out``)
    DIR/pictures/<part>.png       its top-view grasp picture (for the index)
    DIR/reports/<part>/*.png      --report: its heatmaps and grasps per view
    DIR/recordings/<part>.rrd     --rrd: its Rerun recording
    DIR/catalogue.csv, .json      the summary (one row per part)
    DIR/index.html                every part with its picture and summary row

Each part's files are staged and renamed into place together as soon as the part
completes, so an interrupted run leaves whole files only; the summary and the index are
written at the end, also when the run is interrupted.

The folder must be new, empty, or an earlier batch's output: one whose ``catalogue.json``
is an o3dgrasp catalogue and whose every other file is one the batch wrote (its rows'
recorded outputs, its ``other_outputs``, the summary files; the staging files a killed
run left).  Anything else — a foreign ``index.html``, notes, the catalogue folder itself —
is refused before anything is written.  Each part's files are recorded with their sizes
and SHA-256 (:attr:`SummaryRow.outputs`), and a re-run skips a row only when they are all
there, intact (:meth:`CatalogueWriter.current`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path

from .._files import Outputs
from ..errors import O3dGraspError, SourceError
from .summary import Earlier, Record, SummaryRow, read_earlier, summary_csv, summary_json

__all__ = ["LAYOUT", "CatalogueWriter"]

#: Output kind -> its path under DIR (``{name}``: the part's name).
LAYOUT = {
    "json": "{name}.json",
    "picture": "pictures/{name}.png",
    "report": "reports/{name}",
    "rrd": "recordings/{name}.rrd",
}

SUMMARY_FILES = ("catalogue.csv", "catalogue.json", "index.html")

#: The folders the layout makes.
_FOLDERS = ("pictures", "reports", "recordings")


def _record(rel: str, data: bytes) -> Record:
    return (rel, len(data), hashlib.sha256(data).hexdigest())


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


class CatalogueWriter:
    """The output folder of a catalogue run.

    Creating it checks the folder before any work: it must be new, empty or an earlier
    batch's output (see the module docstring; anything else raises SourceError, nothing
    written), and is then made if missing and must take new files (:meth:`create`).

    Parameters
    ----------
    out_dir : path-like
    kinds : sequence of str
        The output kinds (keys of :data:`LAYOUT`) a part must have to be current; the
        index picture is not one of them (a part with no kept view has none).
    replaceable : callable
        Which files an existing folder output (a report) may hold (see
        :meth:`o3dgrasp._files.Outputs.folder`).
    inputs : iterable of path-like
        The run's inputs (a manifest, the gripper files): no output may be one of them.
    catalogue_folder : path-like, optional
        A folder catalogue: the output folder may not be it.
    create : bool
        Make the folder now (default); False: only check it (nothing is written) until
        :meth:`create`.

    Attributes
    ----------
    earlier : Earlier
        What the folder's ``catalogue.json`` said (its rows, to skip the current ones).
    """

    def __init__(
        self,
        out_dir: str | os.PathLike[str],
        *,
        kinds: Sequence[str] = ("json",),
        replaceable: Callable[[str], bool] = lambda name: False,
        inputs: Iterable[str | os.PathLike[str]] = (),
        catalogue_folder: str | os.PathLike[str] | None = None,
        create: bool = True,
    ) -> None:
        self.root = Path(out_dir)
        self.kinds = tuple(kinds)
        self._replaceable = replaceable
        self._inputs = [os.fspath(i) for i in inputs]
        self.earlier = self._check(catalogue_folder)
        if create:
            self.create()

    def _check(self, catalogue_folder) -> Earlier:
        """The folder rule (see the module docstring), reading only."""
        where = f"--out-dir {self.root}"
        if catalogue_folder is not None and os.path.realpath(self.root) == os.path.realpath(
            catalogue_folder
        ):
            raise SourceError(
                f"{where}: is the catalogue folder; give the outputs a folder of their own"
            )
        if not (self.root.exists() or self.root.is_symlink()):
            return Earlier()
        if not self.root.is_dir():
            raise SourceError(f"{where}: exists and is not a folder")
        try:
            found = _tree(self.root)
        except OSError as exc:
            raise SourceError(
                f"{where}: cannot be read ({exc.strerror or type(exc).__name__})"
            ) from None
        if not found:
            return Earlier()
        earlier = read_earlier(self.root / "catalogue.json")
        if earlier.ours:
            allowed = self._allowed(earlier)
            foreign = [f for f in found if not _belongs(f, allowed)]
        else:
            foreign = found
        if foreign:
            shown = ", ".join(foreign[:3]) + (", …" if len(foreign) > 3 else "")
            what = (
                f"its catalogue.json is not an o3dgrasp catalogue ({earlier.why})"
                if earlier.found and not earlier.ours
                else f"it holds files an o3dgrasp batch did not write ({shown})"
            )
            raise SourceError(
                f"{where}: {what}; --out-dir must be a new or empty folder, or an earlier "
                "batch's output"
            )
        return earlier

    def _allowed(self, earlier: Earlier) -> set[str]:
        allowed = set(SUMMARY_FILES)
        allowed.update(rel for rel, _, _ in earlier.other_outputs)
        for row in earlier.rows:
            allowed.update(rel for rel, _, _ in row.outputs)
            if not row.outputs:  # a catalogue.json that did not record them: its layout
                allowed.update(self._layout(row.part))
        return allowed

    def _layout(self, name: str) -> list[str]:
        """The files a part *name* of an earlier run may have left (by the layout)."""
        out = []
        for output in LAYOUT:
            rel = self.relative(output, name)
            p = self.root / rel
            if output == "report" and p.is_dir():
                out += [f"{rel}/{e.name}" for e in os.scandir(p) if e.is_file()]
            elif p.is_file():
                out.append(rel)
        return out

    def create(self) -> None:
        """Make the folder (if missing) and check that it takes the summary files."""
        try:
            self.root.mkdir(parents=True, exist_ok=True)
        except FileExistsError:
            raise SourceError(f"{self.root}: exists and is not a folder (--out-dir)") from None
        except OSError as exc:
            raise SourceError(
                f"{self.root}: cannot be made ({exc.strerror or type(exc).__name__})"
            ) from None
        with Outputs(inputs=self._inputs) as probe:
            for name in SUMMARY_FILES:
                probe.file(self.root / name, "--out-dir")

    def path(self, kind: str, name: str) -> Path:
        return self.root / LAYOUT.get(kind, "{name}." + kind).format(name=name)

    def relative(self, kind: str, name: str) -> str:
        """The output's path relative to the folder, with ``/`` (for links in the index)."""
        return LAYOUT.get(kind, "{name}." + kind).format(name=name)

    def exists(self, row: SummaryRow) -> bool:
        """Whether every output a part of this run has is there."""
        return all(self.path(kind, row.part).exists() for kind in self.kinds)

    def current(self, row: SummaryRow) -> bool:
        """Whether an earlier row's outputs are all there, intact: each recorded file has
        its recorded size and SHA-256, and every output this run needs (its *kinds*) is
        among them.  A row without records (an older catalogue.json) is not."""
        if not row.outputs:
            return False
        paths = {rel for rel, _, _ in row.outputs}
        for output in self.kinds:
            rel = self.relative(output, row.part)
            if output == "report":
                if not any(p.startswith(rel + "/") for p in paths):
                    return False
            elif rel not in paths:
                return False
        for rel, size, sha in row.outputs:
            p = self.root / rel
            try:
                if not p.is_file() or p.stat().st_size != size or _sha256(p) != sha:
                    return False
            except OSError:
                return False
        return True

    def records(self, name: str, files: Mapping[str, object]) -> tuple[Record, ...]:
        """The records of a part's files (kind -> bytes, or a folder's {name: bytes})."""
        out = []
        for kind, data in files.items():
            rel = self.relative(kind, name)
            if isinstance(data, Mapping):
                out += [_record(f"{rel}/{n}", bytes(b)) for n, b in data.items()]
            else:
                out.append(_record(rel, bytes(data)))
        return tuple(sorted(out))

    def write_part(
        self, name: str, files: Mapping[str, object], *, inputs: Iterable[str] = ()
    ) -> list[Path]:
        """Write one part's files (kind -> bytes, or a folder's {name: bytes}) together."""
        written = []
        with Outputs(inputs=[*self._inputs, *inputs]) as out:
            for kind, data in files.items():
                target = self.path(kind, name)
                try:
                    target.parent.mkdir(parents=True, exist_ok=True)
                except OSError as exc:
                    raise SourceError(
                        f"{target.parent}: cannot be made ({exc.strerror or type(exc).__name__})"
                    ) from None
                if isinstance(data, Mapping):
                    folder = out.folder(
                        target, f"--out-dir ({kind})", replaceable=self._replaceable
                    )
                    out.stage_folder(folder, dict(data))
                else:
                    out.stage(out.file(target, f"--out-dir ({kind})"), bytes(data))
                written.append(target)
            out.commit()
        return written

    def write_outcome(self, outcome, *, inputs: Iterable[str] = ()):
        """Write an outcome's files and let their bytes go; a part whose files cannot be
        written becomes a failed row (the batch goes on)."""
        if not outcome.files:
            return outcome
        row = outcome.row
        try:
            self.write_part(row.part, outcome.files, inputs=inputs)
        except O3dGraspError as exc:
            error = f"{row.file}: {exc}"
            row = dataclasses.replace(row, status="failed", error=error, digest="", outputs=())
            return dataclasses.replace(outcome, row=row, files={})
        row = dataclasses.replace(row, outputs=self.records(row.part, outcome.files))
        return dataclasses.replace(outcome, row=row, files={})

    def other_outputs(self, rows: Sequence[SummaryRow]) -> list[Record]:
        """The files earlier runs wrote here that no row of *rows* has, still there."""
        mine = {rel for row in rows for rel, _, _ in row.outputs}
        earlier = [*self.earlier.other_outputs]
        for row in self.earlier.rows:
            if row.outputs:
                earlier += row.outputs
            else:  # an older catalogue.json: what its layout left, recorded now
                earlier += [(rel, 0, "") for rel in self._layout(row.part)]
        out = {}
        for rel, size, sha in earlier:
            p = self.root / rel
            if rel in mine or rel in out or not p.is_file():
                continue
            out[rel] = (rel, size, sha) if sha else _record(rel, p.read_bytes())
        return sorted(out.values())

    def write_summary(
        self,
        rows: Sequence[SummaryRow],
        *,
        catalogue: str,
        settings: Mapping,
        index_html: bytes,
    ) -> None:
        """Write ``catalogue.csv``, ``catalogue.json`` and ``index.html`` together."""
        others = self.other_outputs(rows)
        with Outputs(inputs=self._inputs) as out:
            out.stage(out.file(self.root / "catalogue.csv", "--out-dir"), summary_csv(rows))
            out.stage(
                out.file(self.root / "catalogue.json", "--out-dir"),
                summary_json(rows, catalogue=catalogue, settings=settings, other_outputs=others),
            )
            out.stage(out.file(self.root / "index.html", "--out-dir"), index_html)
            out.commit()


def _tree(root: Path) -> list[str]:
    """Every file and folder under *root*, relative, with ``/`` (folders end with ``/``)."""
    out = []
    for folder, dirs, files in os.walk(root):
        rel = os.path.relpath(folder, root)
        prefix = "" if rel == "." else rel.replace(os.sep, "/") + "/"
        out += [prefix + d + "/" for d in sorted(dirs)]
        out += [prefix + f for f in sorted(files)]
    return sorted(out)


def _belongs(rel: str, allowed: set[str]) -> bool:
    """Whether *rel* is an allowed output, a folder of the layout or of one, or (in) what
    the staging of one left (``.NAME.XXXXXXXX.tmp`` and the like)."""
    parts = rel.rstrip("/").split("/")
    for k, name in enumerate(parts):
        if name.startswith(".") and _staging("/".join(parts[:k]), name, allowed):
            return True
    if rel.endswith("/"):
        return rel.rstrip("/") in _FOLDERS or any(a.startswith(rel) for a in allowed)
    return rel in allowed


def _staging(folder: str, name: str, allowed: set[str]) -> bool:
    """Whether *name* in *folder* is a staging copy of an allowed entry there (or a
    folder probe): ``.NAME.RANDOM``, ``.NAME.RANDOM.tmp``, ``.NAME.RANDOM.old``."""
    prefix = f"{folder}/" if folder else ""
    names = {a[len(prefix) :].split("/")[0] for a in allowed if a.startswith(prefix)}
    return name.endswith(".probe") or any(name.startswith(f".{n}.") for n in names)
