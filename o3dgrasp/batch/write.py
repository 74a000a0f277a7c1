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
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path

from .._files import Outputs
from ..errors import O3dGraspError, SourceError
from .summary import SummaryRow, summary_csv, summary_json

__all__ = ["LAYOUT", "CatalogueWriter"]

#: Output kind -> its path under DIR (``{name}``: the part's name).
LAYOUT = {
    "json": "{name}.json",
    "picture": "pictures/{name}.png",
    "report": "reports/{name}",
    "rrd": "recordings/{name}.rrd",
}

SUMMARY_FILES = ("catalogue.csv", "catalogue.json", "index.html")


class CatalogueWriter:
    """The output folder of a catalogue run.

    Creating it checks the folder before any work: it is made if missing (with the
    folders the *kinds* need) and must take new files.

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
    """

    def __init__(
        self,
        out_dir: str | os.PathLike[str],
        *,
        kinds: Sequence[str] = ("json",),
        replaceable: Callable[[str], bool] = lambda name: False,
        inputs: Iterable[str | os.PathLike[str]] = (),
    ) -> None:
        self.root = Path(out_dir)
        self.kinds = tuple(kinds)
        self._replaceable = replaceable
        self._inputs = [os.fspath(i) for i in inputs]
        try:
            self.root.mkdir(parents=True, exist_ok=True)
        except FileExistsError:
            raise SourceError(f"{out_dir}: exists and is not a folder (--out-dir)") from None
        except OSError as exc:
            raise SourceError(
                f"{out_dir}: cannot be made ({exc.strerror or type(exc).__name__})"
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
        import dataclasses

        if not outcome.files:
            return outcome
        try:
            self.write_part(outcome.row.part, outcome.files, inputs=inputs)
        except O3dGraspError as exc:
            row = dataclasses.replace(outcome.row, status="failed", error=str(exc), digest="")
            return dataclasses.replace(outcome, row=row, files={})
        return dataclasses.replace(outcome, files={})

    def write_summary(
        self,
        rows: Sequence[SummaryRow],
        *,
        catalogue: str,
        settings: Mapping,
        index_html: bytes,
    ) -> None:
        """Write ``catalogue.csv``, ``catalogue.json`` and ``index.html`` together."""
        with Outputs(inputs=self._inputs) as out:
            out.stage(out.file(self.root / "catalogue.csv", "--out-dir"), summary_csv(rows))
            out.stage(
                out.file(self.root / "catalogue.json", "--out-dir"),
                summary_json(rows, catalogue=catalogue, settings=settings),
            )
            out.stage(out.file(self.root / "index.html", "--out-dir"), index_html)
            out.commit()
