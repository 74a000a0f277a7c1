"""Safe outputs: every file o3dgrasp writes goes through here.

A run's outputs are checked before any work (:meth:`Outputs.file`, :meth:`Outputs.folder`):
an existing target must be a regular file (a folder for a folder output), never a device,
FIFO or socket; no output may be one of the run's inputs or another output of the run;
and its folder must really take a new file (tried, not guessed from permission bits,
which say nothing to root or on /proc).  The data are then written into temporary files
beside their targets (:meth:`Outputs.stage`) and renamed into place together at the end
(:meth:`Outputs.commit`), so that a failure or Ctrl-C at any point before leaves every
old output as it was and no partial file behind.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import stat
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Self

from .errors import SourceError

__all__ = ["STDOUT", "Outputs", "write_atomic"]

#: The output name that means standard output (``--out -``).
STDOUT = "-"

_KINDS = {
    stat.S_IFCHR: "a character device",
    stat.S_IFBLK: "a block device",
    stat.S_IFIFO: "a FIFO",
    stat.S_IFSOCK: "a socket",
}


#: Kernel file systems: a rename there replaces a device node or a process's file.
_SYSTEM_TREES = ("dev", "proc", "sys")
_STDOUT_NAMES = ("/dev/stdout", "/dev/stderr", "/dev/fd/1", "/dev/fd/2")


def _describe(st: os.stat_result) -> str:
    return _KINDS.get(stat.S_IFMT(st.st_mode), "not a regular file")


def _identity(path: Path) -> tuple[str, tuple[int, int] | None]:
    """(resolved path, (device, inode) if it exists): two names of one file compare equal."""
    resolved = os.path.realpath(path)
    try:
        st = os.stat(resolved)
    except OSError:
        return resolved, None
    return resolved, (st.st_dev, st.st_ino)


def _reason(exc: OSError) -> str:
    return exc.strerror or type(exc).__name__


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


class Outputs:
    """The outputs of one run: checked up front, staged beside their targets, committed together.

    Use as a context manager; leaving the block by an exception discards what was staged::

        with Outputs(inputs=[part_path, gripper_path]) as out:
            json_path = out.file(args.out, "--out")
            ...                                   # the work
            out.stage(json_path, data)
            out.commit()

    Parameters
    ----------
    inputs : iterable of path-like
        The files the run reads; no output may be one of them.
    """

    def __init__(self, *, inputs: Iterable[str | os.PathLike[str]] = ()) -> None:
        self._inputs: dict = {}
        self._targets: dict[str, str] = {}  # resolved target -> the option that named it
        self._staged: list[tuple[Path, Path]] = []  # (temporary, target)
        self.add_inputs(inputs)

    def add_inputs(self, inputs: Iterable[str | os.PathLike[str]]) -> None:
        """More files the run reads, known only once its first inputs are read (the files a
        grasps JSON names): an output already reserved must not be one of them either."""
        for p in inputs:
            resolved, ident = _identity(Path(p))
            self._inputs[resolved] = str(p)
            if ident is not None:
                self._inputs[ident] = str(p)
        for target, what in self._targets.items():
            self._refuse_input(Path(target), what)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.discard()

    # ---------------------------------------------------------------- checks, before any work

    def file(self, path: str | os.PathLike[str], what: str) -> Path:
        """Check an output file *path* (named by the option *what*) and reserve it."""
        p = Path(path)
        self._claim(p, what)
        try:
            st = os.stat(p)
        except FileNotFoundError:
            st = None
        except OSError as exc:
            raise SourceError(f"{p}: cannot be written ({_reason(exc)})") from None
        if st is not None and stat.S_ISDIR(st.st_mode):
            raise SourceError(f"{p}: is a folder, not an output file ({what})")
        real = Path(os.path.realpath(p))
        # As named and as resolved: /dev/stdout is refused whatever the output is bound to.
        tree = next(
            (q.parts[1] for q in (Path(os.path.abspath(p)), real) if q.parts[1:2]
             and q.parts[1] in _SYSTEM_TREES),
            None,
        )
        stdout = str(real).startswith("/proc/self/fd/") or str(p) in _STDOUT_NAMES
        hint = f"; write to standard output with {what} -" if stdout else ""
        if st is not None and not stat.S_ISREG(st.st_mode):
            where = f" inside /{tree}, not a place for an output" if tree else ", not a regular file"
            raise SourceError(f"{p}: is {_describe(st)}{where} ({what}){hint}")
        if tree:
            raise SourceError(f"{p}: is inside /{tree}, not a place for an output ({what}){hint}")
        self._try_folder(real.parent, p)
        # The file a symbolic link names is replaced, not the link itself.
        return real

    def folder(
        self,
        path: str | os.PathLike[str],
        what: str,
        *,
        replaceable: Callable[[str], bool] = lambda name: False,
    ) -> Path:
        """Check an output folder *path* (existing or to be made) and reserve it.

        The folder is replaced whole at :meth:`commit`, so an existing one must hold
        nothing but files a run of *what* writes (``replaceable(name)`` is true for each):
        a folder with anything else in it, the current folder, or one holding an input
        is refused rather than emptied.
        """
        p = Path(path)
        self._claim(p, what)
        resolved = os.path.realpath(p)
        if os.path.realpath(os.getcwd()).startswith(resolved.rstrip(os.sep) + os.sep) or (
            os.path.realpath(os.getcwd()) == resolved
        ):
            raise SourceError(f"{p}: {what} would replace the current folder; name a new one")
        for key in self._inputs:
            if isinstance(key, str) and key.startswith(resolved.rstrip(os.sep) + os.sep):
                raise SourceError(f"{p}: {what} would replace the folder of the input {key}")
        if p.exists() or p.is_symlink():
            st = os.stat(p) if p.exists() else None
            if st is None or not stat.S_ISDIR(st.st_mode):
                raise SourceError(f"{p}: exists and is not a folder ({what})")
            others = sorted(
                e.name for e in os.scandir(p) if not (e.is_file() and replaceable(e.name))
            )
            if others:
                raise SourceError(
                    f"{p}: {what} replaces the folder whole, and it holds other files "
                    f"({', '.join(others[:3])}{', …' if len(others) > 3 else ''}); "
                    "give the output a folder of its own"
                )
        self._try_folder(p.parent if str(p.parent) else Path("."), p)
        return p

    def _refuse_input(self, p: Path, what: str) -> None:
        resolved, ident = _identity(p)
        for key in (resolved, ident):
            if key is not None and key in self._inputs:
                raise SourceError(
                    f"{p}: {what} would overwrite the input {self._inputs[key]}; "
                    "choose another output path"
                )

    def _claim(self, p: Path, what: str) -> None:
        self._refuse_input(p, what)
        resolved, _ = _identity(p)
        for done, other in self._targets.items():
            if (
                resolved == done
                or resolved.startswith(done + os.sep)
                or done.startswith(resolved + os.sep)
            ):
                raise SourceError(f"{p}: {what} and {other} name the same output")
        self._targets[resolved] = what

    @staticmethod
    def _try_folder(parent: Path, target: Path) -> None:
        if not parent.is_dir():
            raise SourceError(f"{target}: the folder {parent} does not exist")
        try:
            fd, probe = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".probe", dir=parent)
            os.close(fd)
            os.unlink(probe)
        except OSError as exc:
            raise SourceError(
                f"{target}: cannot write into the folder {parent} ({_reason(exc)})"
            ) from None

    # ---------------------------------------------------------------- writing, after the work

    def temporary(self, target: Path, *, folder: bool = False) -> Path:
        """A new temporary file (or folder) beside *target*, renamed over it by :meth:`commit`."""
        try:
            if folder:
                tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
            else:
                fd, name = tempfile.mkstemp(
                    prefix=f".{target.name}.", suffix=".tmp", dir=target.parent
                )
                os.close(fd)
                tmp = Path(name)
            # mkstemp/mkdtemp create private entries; give them the mode open()/mkdir() would
            os.chmod(tmp, (0o777 if folder else 0o666) & ~_umask())
        except OSError as exc:
            raise SourceError(f"{target}: cannot be written ({_reason(exc)})") from None
        self._staged.append((tmp, target))
        return tmp

    def stage(self, target: Path, data: bytes) -> None:
        """Write *data* into a temporary file beside *target*."""
        tmp = self.temporary(target)
        try:
            with open(tmp, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
        except OSError as exc:
            raise SourceError(f"{target}: cannot be written ({_reason(exc)})") from None

    def stage_folder(self, target: Path, files: dict[str, bytes]) -> None:
        """Write *files* (name -> bytes) into a temporary folder beside *target*."""
        tmp = self.temporary(target, folder=True)
        try:
            for name, data in files.items():
                (tmp / name).write_bytes(data)
        except OSError as exc:
            raise SourceError(f"{target}: cannot be written ({_reason(exc)})") from None

    def commit(self) -> None:
        """Rename every staged output into place, all or none.

        Each old target is kept aside until every rename has succeeded; if one fails, the
        ones already renamed are put back, so a failed run leaves every output as it was.
        """
        staged, self._staged = self._staged, []
        done: list[tuple[Path, Path | None]] = []  # (target, its old version aside)
        try:
            for tmp, target in staged:
                old = _set_aside(target, folder=tmp.is_dir())
                done.append((target, old))
                if tmp.is_dir():
                    os.rename(tmp, target)
                else:
                    os.replace(tmp, target)
        except OSError as exc:
            failed = target
            for target, old in reversed(done):
                _restore(target, old)
            for tmp, _ in staged:
                _remove(tmp)
            raise SourceError(f"{failed}: cannot be written ({_reason(exc)})") from None
        for _, old in done:
            if old is not None:
                _remove(old)

    def discard(self) -> None:
        """Remove whatever was staged and not committed."""
        staged, self._staged = self._staged, []
        for tmp, _ in staged:
            _remove(tmp)


def _set_aside(target: Path, *, folder: bool) -> Path | None:
    """Keep the old *target* under a temporary name beside it (None if there is none).

    A folder is moved aside (a folder cannot be renamed over a non-empty one); a file is
    hard-linked (copied where links are not possible), so it stays in place until the
    new one replaces it.
    """
    if not (target.exists() or target.is_symlink()):
        return None
    old = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".old", dir=target.parent))
    os.rmdir(old)
    if folder:
        os.rename(target, old)
    else:
        try:
            os.link(target, old, follow_symlinks=False)
        except OSError:
            shutil.copy2(target, old, follow_symlinks=False)
    return old


def _restore(target: Path, old: Path | None) -> None:
    """Undo one committed rename: the old version back, or no file if there was none."""
    with contextlib.suppress(OSError):
        if old is None:
            _remove(target)
        elif old.is_dir() and not old.is_symlink():
            _remove(target)
            os.rename(old, target)
        elif target.exists() and os.path.samefile(old, target):
            old.unlink()  # never replaced: the link aside is the same file (rename would no-op)
        else:
            os.replace(old, target)


def _remove(path: Path) -> None:
    with contextlib.suppress(OSError):
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        else:
            path.unlink()


def write_atomic(
    path: str | os.PathLike[str],
    data: bytes,
    *,
    inputs: Iterable[str | os.PathLike[str]] = (),
) -> Path:
    """Write one file safely: checked as :meth:`Outputs.file`, then renamed into place."""
    with Outputs(inputs=inputs) as out:
        target = out.file(path, "output")
        out.stage(target, data)
        out.commit()
    return target
