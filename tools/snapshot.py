"""Snapshot everything o3dgrasp produces, so that a restructuring can be shown to change none of it.

It drives the program only through its command line (``o3dgrasp.cli.main([...])`` in this
process for the grasp matrix, ``python -m o3dgrasp`` subprocesses wherever the exact stdout,
stderr or exit code matters) and ``o3dgrasp.recording.read_recording``, never through internal
modules, so the same tool runs on the old and the new package layout.  Every command runs with
its working directory at the checkout's root (``--root``, default: the checkout this file is
in), with relative input paths such as ``samples/parts/hex_plate.stl``, and with that
checkout's code first on the import path (``ROOT``, or ``ROOT/src`` if the package lives
there); the outputs go to the snapshot folder.  Categories (one folder each; ``--only``
takes a subset, and ``--compare`` then compares only those):

* ``grasp``: ``o3dgrasp grasp`` on every sample STL part x every sample gripper (plus two option
  variants for two grippers) and a few more option sets: the JSON as written, and the stdout
  and stderr of each run (``NAME.log``); ``--report`` PNGs of one run.
* ``pick``: ``o3dgrasp pick`` on ``samples/bin`` with the documented options and three option
  variants: ``picks.json`` (or the JSON on stdout), and each run's log.
* ``batch``: ``o3dgrasp batch samples/parts`` (``--workers 1 --pixel-size 2``): every part's JSON,
  ``catalogue.csv``, ``catalogue.json``, ``index.html`` and ``pictures/*.png``; a re-run of it
  (every part skipped); a CSV manifest with per-part options and a damaged part (exit 1).
* ``export``: one grasps document (two grippers, one with a turned flange and a ``[[body]]``)
  and every ``o3dgrasp export`` format with its options, each file and its log.
* ``help``: ``o3dgrasp --help``, every subcommand's ``--help``, and ``o3dgrasp sources``.
* ``errors``: 57 bad inputs across the commands (missing files, bad TOML, an
  ``electrostatic`` gripper, damaged meshes, bad grasps and POSES documents, bad option values,
  outputs onto inputs ...): ``exit code`` on the first line, then stderr (then stdout, after a
  ``--- stdout`` line, where there is any).
* ``recording``: ``--rrd`` of a grasp run per STL part, of one with the flanged gripper and of
  the bin check, read back with ``read_recording``: the sorted entity paths
  (``NAME.entities.txt``) and a canonical dump (``NAME.values.txt``): per entity its static flag
  and steps, per component its type, dtype, shape and the SHA-256 of its bytes (text inline).

Logs (``*.log``, ``help/*.txt``, ``errors/*.txt``) hold the exit code on the first line, then
stderr, then, where there is any, ``--- stdout`` and stdout.  Subprocesses run with
``COLUMNS=80`` (argparse wraps help to the terminal's width).

Comparison is of raw bytes, except that PNGs whose bytes differ are decoded (cv2) and compared
pixel for pixel (their metadata may legitimately differ).  Before storing, these are replaced
(everything else is stored byte for byte as the program wrote it):

* the version, which may be bumped: the ``"version": "..."`` entry line of every grasps JSON (a
  regex on the text; nothing else is touched), the recording's ``version`` value, and
  ``o3dgrasp X.Y.Z`` in ``o3dgrasp sources`` and in the recordings' run document.
* ``<OUT>``, ``<ROOT>``: the absolute paths of the snapshot folder (the outputs, and the inputs
  the tool writes to ``_work/``) and of the checkout, wherever they appear (logs, JSON, CSV,
  exports, recording text): they differ from one snapshot and checkout to the next.
* batch timings: the ``seconds`` column of ``catalogue.csv``, ``"seconds": N`` of
  ``catalogue.json``, each ``index.html`` row's seconds cell, ``in N s`` of the summary line,
  and the progress lines (``o3dgrasp batch: i/n parts ...``, one every 10 s) on its stderr.
* the manifest batch's ``digest`` column and key: it hashes the part's path string, which
  there is absolute (``<ROOT>/samples/...``), so it differs from one checkout to the next.
* recordings: ``RecordingInfo:start_time`` (the wall-clock start) and the seconds of the run
  document's ``## Timings`` table (``/run``, ``TextDocument:text``).

These were found by comparing two ``--raw`` snapshots (every normalisation off but the version)
of the same code, and one of a copy of the checkout at another path: they differ in exactly
these (the progress lines come and go with the machine's speed).  Two normal snapshots of the
same code are identical.

    .venv/bin/python tools/snapshot.py --root OLD_CHECKOUT --out /tmp/before
    .venv/bin/python tools/snapshot.py --root NEW_CHECKOUT --out /tmp/after --compare /tmp/before

(any checkout's copy of this tool can snapshot any checkout; ``--compare`` prints each
differing file, a line per category and a summary line, and exits 1 on any difference).
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import io
import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import _snapshot_cases as cases

CATEGORIES = ("grasp", "pick", "batch", "export", "help", "errors", "recording")
TIMEOUT_S = 300


def _code_dir(root: Path) -> Path:
    """Where the checkout's ``o3dgrasp`` package is imported from."""
    for candidate in (root, root / "src"):
        if (candidate / "o3dgrasp" / "__init__.py").is_file():
            return candidate
    raise SystemExit(f"snapshot: no o3dgrasp package in {root} or {root / 'src'}")


class Harness:
    """Runs the program and writes normalised files into the snapshot folder."""

    def __init__(self, root: Path, out: Path, *, raw: bool = False) -> None:
        self.root = root.resolve()
        self.out = out.resolve()
        self.work = self.out / "_work"
        self.raw = raw  # store without the normalisations (to find what varies between runs)
        self.code = _code_dir(self.root)
        path = os.environ.get("PYTHONPATH")
        self.env = dict(os.environ, COLUMNS="80", LINES="50")
        self.env["PYTHONPATH"] = os.pathsep.join([str(self.code), *([path] if path else [])])
        self.env.pop("NO_COLOR", None)
        sys.path.insert(0, str(self.code))
        self._paths = sorted(
            {str(self.out): "<OUT>", str(self.root): "<ROOT>",
             os.path.relpath(self.out, self.root): "<OUT>"}.items(),
            key=lambda kv: -len(kv[0]),
        )

    # -- normalisation ---------------------------------------------------------------------
    def norm(self, text: str) -> str:
        """*text* with the snapshot folder's and the checkout's paths replaced."""
        if self.raw:
            return text
        for path, token in self._paths:
            if len(path) > 3:  # a relative path such as ".." is too short to be told apart
                text = text.replace(path, token)
        return text

    def vary(self, pattern: str, repl: str, text: str, flags: int = 0) -> str:
        """``re.sub``: a normalisation of what varies between runs (none with ``--raw``)."""
        return text if self.raw else re.sub(pattern, repl, text, flags=flags)

    @staticmethod
    def version(text: str) -> str:
        """``o3dgrasp 1.2.3`` written as ``o3dgrasp <version>`` (the version may be bumped)."""
        return re.sub(r"o3dgrasp \d+\.\d+[0-9A-Za-z.+-]*[0-9A-Za-z]", "o3dgrasp <version>", text)

    def log(self, code: int | str, stdout: str, stderr: str) -> str:
        text = f"{code}\n{stderr}"
        if stdout:
            text += ("" if text.endswith("\n") else "\n") + f"--- stdout\n{stdout}"
        return self.norm(text)

    def write(self, rel: str, text: str) -> Path:
        target = self.out / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(text.encode("utf-8", "surrogateescape"))
        return target

    @staticmethod
    def rewrite(path: Path, change) -> None:
        """Replace a file the program wrote by *change* of its text (other bytes kept exactly)."""
        text = path.read_bytes().decode("utf-8", "surrogateescape")
        path.write_bytes(change(text).encode("utf-8", "surrogateescape"))

    def keep_json(self, path: Path) -> None:
        """Store a grasps JSON the program wrote: ``version`` removed, paths replaced."""
        self.rewrite(path, lambda text: self.norm(cases.strip_version(text)))

    # -- running the program ---------------------------------------------------------------
    def cli(self, argv: list[str]) -> tuple[int, str, str]:
        """``o3dgrasp.cli.main(argv)`` in this process, cwd the root; (code, stdout, stderr)."""
        from o3dgrasp.cli import main

        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(argv)
            except SystemExit as exc:  # argparse
                code = exc.code if isinstance(exc.code, int) else 2
        return code, out.getvalue(), err.getvalue()

    def sub(self, argv: list[str], timeout: float = TIMEOUT_S) -> tuple[int | str, str, str]:
        """``python -m o3dgrasp argv`` in a subprocess, cwd the root; (code, stdout, stderr)."""
        try:
            p = subprocess.run(
                [sys.executable, "-m", "o3dgrasp", *argv], check=False, cwd=self.root,
                env=self.env,
                stdin=subprocess.DEVNULL, capture_output=True, timeout=timeout,
            )
        except subprocess.TimeoutExpired as exc:
            def text(b):
                return b.decode("utf-8", "surrogateescape") if b else ""

            return f"timeout after {timeout} s", text(exc.stdout), text(exc.stderr)
        return (p.returncode, p.stdout.decode("utf-8", "surrogateescape"),
                p.stderr.decode("utf-8", "surrogateescape"))

    def must(self, result: tuple, argv: list[str], expect: int = 0) -> tuple:
        if result[0] != expect:
            raise SystemExit(f"o3dgrasp {' '.join(argv)} exited {result[0]} (expected {expect})"
                             f":\n{result[2]}")
        return result

    # -- recordings ------------------------------------------------------------------------
    def _norm_text(self, text: str) -> str:
        """A recording's text: paths, the run document's timings, the package version."""
        text = self.version(self.norm(text))
        timings = re.compile(r"(## Timings\\n.*?)(?=\\n## |\Z)", re.DOTALL)  # escaped in JSON
        return timings.sub(
            lambda m: self.vary(r"(\\n\| [^|\\]+ \| )[-+0-9.eE]+( \|)", r"\1<s>\2", m[1]), text
        )

    def keep_recording(self, rrd: Path, name: str) -> None:
        from o3dgrasp.recording import read_recording

        entities = read_recording(rrd)
        self.write(f"recording/{name}.entities.txt", "\n".join(sorted(entities)) + "\n")
        dump = dump_recording(entities, self._norm_text, self.raw)
        self.write(f"recording/{name}.values.txt", dump)
        rrd.unlink()


def _digest(raw: bytes) -> str:
    return hashlib.sha256(raw).hexdigest()


def _describe(value, norm) -> str:
    """One line: a read-back value's type, dtype, shape and the hash of its bytes.

    Text (paths replaced by *norm* first) is written inline when short, else hashed.
    """
    import numpy as np

    if isinstance(value, np.ndarray):
        if value.dtype == object:
            return f"object-array {value.shape} {_digest(norm(repr(value.tolist())).encode())}"
        raw = np.ascontiguousarray(value).tobytes()
        return f"ndarray {value.dtype.str} {value.shape} {_digest(raw)}"
    if isinstance(value, list) and value and all(isinstance(v, str) for v in value):
        text = norm(json.dumps(value, ensure_ascii=False))
        if len(value) == 1 or len(text) <= 400:  # a document, a label, a few: whole, inline
            return f"text {text}"
        return f"text n={len(value)} len={len(text)} {_digest(text.encode())}"
    if isinstance(value, list) and value and all(isinstance(v, np.ndarray) for v in value):
        return f"arrays n={len(value)} " + _digest(
            b"".join(f"{v.dtype.str}{v.shape}".encode() + np.ascontiguousarray(v).tobytes()
                     for v in value)
        )
    text = norm(json.dumps(value, sort_keys=True, default=repr))
    return f"{type(value).__name__} {text if len(text) <= 400 else _digest(text.encode())}"


def dump_recording(entities: dict, norm=str, raw: bool = False) -> str:
    """A canonical text dump of what ``read_recording`` gives (``version`` left out).

    Unless *raw*, ``RecordingInfo:start_time`` (the wall-clock time the recording began) is
    written as ``<start time>``.
    """
    lines = []
    for path in sorted(entities):
        e = entities[path]
        lines.append(norm(f"{path}  static={e.static}  steps={list(e.steps)}"))
        for name in sorted(e.values):
            value = (
                "<version>" if name == "version"
                else "<start time>" if name == "RecordingInfo:start_time" and not raw
                else _describe(e.values[name], norm)
            )
            lines.append(f"  {name}  {value}")
    return "\n".join(lines) + "\n"


# -- comparing -------------------------------------------------------------------------------
def _files(folder: Path, categories) -> set[str]:
    return {
        p.relative_to(folder).as_posix()
        for c in categories if (folder / c).is_dir()
        for p in (folder / c).rglob("*") if p.is_file()
    }


def _same_pixels(a: Path, b: Path) -> bool:
    import cv2
    import numpy as np

    x, y = cv2.imread(str(a), cv2.IMREAD_UNCHANGED), cv2.imread(str(b), cv2.IMREAD_UNCHANGED)
    return x is not None and y is not None and x.dtype == y.dtype and np.array_equal(x, y)


def compare(a: Path, b: Path, categories=CATEGORIES) -> int:
    names = sorted(_files(a, categories) | _files(b, categories))
    differ, pixels = [], []
    per = {c: [0, 0] for c in categories}  # files, differing files
    for n in names:
        count = per[n.split("/", 1)[0]]
        count[0] += 1
        fa, fb = a / n, b / n
        if not fa.is_file() or not fb.is_file():
            differ.append(f"{n} (only in {a if fa.is_file() else b})")
            count[1] += 1
        elif fa.read_bytes() != fb.read_bytes():
            if n.endswith(".png") and _same_pixels(fa, fb):
                pixels.append(n)
            else:
                differ.append(n)
                count[1] += 1
    for n in differ:
        print(f"differs: {n}")
    for n in pixels:
        print(f"same pixels, other PNG bytes: {n}")
    print("  ".join(f"{c}: {total - bad}/{total}" for c, (total, bad) in per.items()))
    print(f"{len(names) - len(differ)} of {len(names)} files identical ({len(pixels)} PNGs "
          f"by their pixels), {len(differ)} differ")
    return 1 if differ else 0


# -- taking ----------------------------------------------------------------------------------
def _check_install(h: Harness) -> list[str]:
    """Warnings: the installed entry points (which decide the geometry sources) vs pyproject."""
    import tomllib
    from importlib.metadata import entry_points

    notes = []
    try:
        project = tomllib.loads((h.root / "pyproject.toml").read_text())["project"]
        wanted = project.get("entry-points", {}).get("o3dgrasp.sources", {})
    except (OSError, KeyError, tomllib.TOMLDecodeError):
        return notes
    have = {ep.name: ep.value for ep in entry_points(group="o3dgrasp.sources")}
    for name, value in sorted(wanted.items()):
        if have.get(name) != value:
            notes.append(f"entry point {name} = {value!r} in pyproject.toml, installed: "
                         f"{have.get(name)!r} (reinstall the package into this environment)")
    return notes


def take(h: Harness, categories) -> None:
    import o3dgrasp

    where = Path(o3dgrasp.__file__).resolve()
    if not where.is_relative_to(h.code):
        raise SystemExit(f"snapshot: imported o3dgrasp from {where}, not from {h.code}")
    h.out.mkdir(parents=True, exist_ok=True)
    for c in (*categories, "_work"):
        shutil.rmtree(h.out / c, ignore_errors=True)
    h.work.mkdir()
    cases.make_inputs(h)
    notes = _check_install(h)
    for n in notes:
        print(f"snapshot: warning: {n}", file=sys.stderr)
    (h.out / "_meta.txt").write_text(
        f"root {h.root}\no3dgrasp {where}\npython {sys.executable}\n"
        + "".join(f"warning {n}\n" for n in notes)
    )
    cwd = os.getcwd()
    os.chdir(h.root)
    try:
        for c in categories:
            t0 = time.monotonic()
            getattr(cases, f"take_{c}")(h)
            count = sum(1 for p in (h.out / c).rglob("*") if p.is_file())
            print(f"{c}: {count} files in {time.monotonic() - t0:.1f} s", flush=True)
    finally:
        os.chdir(cwd)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="directory for the snapshot")
    parser.add_argument("--compare", type=Path, help="an earlier snapshot to compare with")
    parser.add_argument("--root", type=Path, default=Path(__file__).resolve().parents[1],
                        help="the checkout to snapshot (default: the one holding this tool)")
    parser.add_argument("--only", default=",".join(CATEGORIES),
                        help=f"comma-separated categories (default all: {','.join(CATEGORIES)})")
    parser.add_argument("--raw", action="store_true",
                        help="store without the normalisations (but the version): two raw "
                        "snapshots of the same code, compared, show what varies between runs")
    args = parser.parse_args()
    categories = [c for c in args.only.split(",") if c]
    if unknown := set(categories) - set(CATEGORIES):
        parser.error(f"unknown categories {sorted(unknown)}; known: {','.join(CATEGORIES)}")
    root, out = args.root.resolve(), args.out.resolve()
    if out == root or root.is_relative_to(out):
        parser.error("--out must not be the checkout or a folder above it")
    t0 = time.monotonic()
    take(Harness(root, out, raw=args.raw), categories)
    print(f"snapshot of {root} in {out}: {time.monotonic() - t0:.0f} s", flush=True)
    return compare(args.compare.resolve(), out, categories) if args.compare else 0


if __name__ == "__main__":
    sys.exit(main())
