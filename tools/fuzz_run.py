"""Running tools/fuzz.py's cases and judging them: each through the real command line
(``o3dgrasp grasp/evaluate``, one child process a case), or many through the readers in
one long-lived child (``fuzz.py --child``), restarted when a case kills or hangs it.

With ``warm=True`` the command-line cases run in children forked from one process that has
imported o3dgrasp's command line and its libraries (``fuzz.py --zygote``): each case is
still its own process (a native crash or a hang kills only it, and is judged as it would
be), running ``o3dgrasp.cli.main`` on the case's arguments as the ``o3dgrasp`` script does,
without paying the interpreter's start and the imports again.
"""

from __future__ import annotations

import os
import selectors
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from fuzz_cases import Case
from fuzz_seeds import FORMATS, ROOT, SAMPLES

PAD = SAMPLES / "grippers/pad_small.toml"
PLATE = SAMPLES / "parts/plate_holes.stl"
HEX_PLATE = SAMPLES / "parts/hex_plate.stl"
#: The script the reading child runs (``--child LISTING``).
FUZZ = Path(__file__).resolve().with_name("fuzz.py")


# ---------------------------------------------------------------------------- verdicts

@dataclass(frozen=True, slots=True)
class Outcome:
    case: Case
    verdict: str  # "ok", "error" (a clean exit 2) or a finding
    detail: str = ""

    @property
    def passed(self) -> bool:
        return self.verdict in ("ok", "error")


def judge(case: Case, returncode: int | None, *, stdout: str, stderr: str) -> Outcome:
    """Classify a finished CLI run (None: it hung and was killed)."""
    if returncode is None:
        return Outcome(case, "hang", "killed after the time limit")
    if returncode < 0 or returncode >= 128:
        signal = -returncode if returncode < 0 else returncode - 128
        return Outcome(case, f"signal {signal}", _last_line(stderr))
    if "Traceback" in stdout or "Traceback" in stderr:
        return Outcome(case, "traceback", _last_line(stderr))
    if returncode not in (0, 2):
        return Outcome(case, f"exit {returncode}", _last_line(stderr))
    # Native readers' own console lines (an o3dgrasp error may quote them, that is fine).
    noise = [line for line in (stdout + "\n" + stderr).splitlines()
             if line.lstrip().startswith(("[Open3D", "RPly")) or "Assimp" in line
             and not line.startswith("o3dgrasp:")]
    if noise:
        return Outcome(case, "native chatter", noise[0][:200])
    if returncode == 2:
        errors = [line for line in stderr.splitlines() if line.strip()]
        if len(errors) != 1 or not errors[0].startswith("o3dgrasp: error:"):
            return Outcome(case, "not one line", " | ".join(errors)[:300])
        if case.path.name not in errors[0] and case.path.parent.name not in errors[0]:
            return Outcome(case, "file not named", errors[0][:300])
        return Outcome(case, "error", errors[0][:300])
    return Outcome(case, "ok")


def _last_line(text: str) -> str:
    lines = [line for line in text.splitlines() if line.strip()]
    return lines[-1][:300] if lines else ""


def cli_command(case: Case) -> list[str]:
    """The ``o3dgrasp`` command line a case runs (its format decides the command)."""
    kind = FORMATS[case.format].kind
    common = ["--pixel-size", "2", "--mass", "1"]
    if kind == "poses":
        return ["pick", "--scene", str(SAMPLES / "bin/scan.npy"), "--poses", str(case.path),
                "--bin", "0,0,0,450,330,150", "--out", str(case.path.with_suffix(".picks"))]
    if kind == "grasps":
        return ["export", str(case.path), "-f", "moveit-grasps",
                "-o", str(case.path.with_suffix(".yaml"))]
    if kind == "manifest":
        return ["batch", str(case.path), "-g", str(PAD), "--workers", "1", "--pixel-size", "4",
                "--out-dir", str(case.path.with_suffix(".out"))]
    if kind == "gripper":
        return ["grasp", str(PLATE), "-g", str(case.path), *common]
    if kind == "csv":
        return ["evaluate", str(HEX_PLATE), "-g", str(PAD), "-m", str(case.path), "--no-plots",
                "--pixel-size", "2"]
    return ["grasp", str(case.path), "-g", str(PAD), *common]


def _environment() -> dict[str, str]:
    return dict(os.environ, CI="1", PYTHONPATH=str(ROOT))


def run_cli(case: Case, *, timeout_s: float = 60.0) -> Outcome:
    """Run one case through the real command line in a child process."""
    argv = [sys.executable, "-m", "o3dgrasp", "-q", *cli_command(case)]
    try:
        done = subprocess.run(
            argv, check=False, capture_output=True, text=True, errors="replace", timeout=timeout_s,
            cwd=case.path.parent, env=_environment(), stdin=subprocess.DEVNULL,
        )
    except subprocess.TimeoutExpired:
        return judge(case, None, stdout="", stderr="")
    return judge(case, done.returncode, stdout=done.stdout, stderr=done.stderr)


def run_cli_cases(cases: list[Case], *, jobs: int = 1, timeout_s: float = 60.0,
                  progress: Callable[[Outcome], None] | None = None,
                  warm: bool = False) -> list[Outcome]:
    """Every case through the command line, *jobs* at a time (``warm``: forked from a
    process that has imported it; see the module docstring)."""
    import threading
    from concurrent.futures import ThreadPoolExecutor

    local = threading.local()
    zygotes: list[_Zygote] = []

    def one(case: Case) -> Outcome:
        if not warm:
            return run_cli(case, timeout_s=timeout_s)
        if getattr(local, "zygote", None) is None:
            local.zygote = _Zygote()
            zygotes.append(local.zygote)
        return local.zygote.run(case, timeout_s=timeout_s)

    try:
        with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
            outcomes = []
            for outcome in pool.map(one, cases):
                outcomes.append(outcome)
                if progress:
                    progress(outcome)
    finally:
        for z in zygotes:
            z.close()
    return outcomes


class _Zygote:
    """A process that has imported the command line; it forks a child per case."""

    def __init__(self) -> None:
        self.child = subprocess.Popen(
            [sys.executable, str(FUZZ), "--zygote"], stdin=subprocess.PIPE,
            stdout=subprocess.PIPE, env=_environment(), cwd=ROOT, text=True,
        )
        if self.child.stdout.readline().strip() != "READY":
            raise RuntimeError("the fuzz zygote did not start")

    def run(self, case: Case, *, timeout_s: float) -> Outcome:
        import json

        out, err = case.path.with_suffix(".stdout"), case.path.with_suffix(".stderr")
        request = {"argv": ["-q", *cli_command(case)], "cwd": str(case.path.parent),
                   "stdout": str(out), "stderr": str(err), "timeout": timeout_s}
        self.child.stdin.write(json.dumps(request) + "\n")
        self.child.stdin.flush()
        answer = json.loads(self.child.stdout.readline())
        code = answer["code"]
        stdout = out.read_text("utf-8", "replace") if out.exists() else ""
        stderr = err.read_text("utf-8", "replace") if err.exists() else ""
        return judge(case, code, stdout=stdout, stderr=stderr)

    def close(self) -> None:
        self.child.stdin.close()
        try:
            self.child.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.child.kill()
            self.child.wait()


def zygote_main() -> int:
    """``fuzz.py --zygote``: import the command line, then run each request (a JSON line on
    stdin) in a forked child whose fds 1 and 2 go to the request's files; answer with its
    exit code (negative: the signal that killed it; null: killed after the time limit)."""
    import json
    import traceback

    import o3dgrasp.cli
    import o3dgrasp.exports
    import o3dgrasp.lab
    import o3dgrasp.picking
    import o3dgrasp.pipeline
    from o3dgrasp._open3d import import_open3d

    import_open3d()
    print("READY", flush=True)
    for line in sys.stdin:
        request = json.loads(line)
        sys.stdout.flush()
        sys.stderr.flush()
        pid = os.fork()
        if pid == 0:  # the case's own process
            code = 1
            try:
                os.chdir(request["cwd"])
                null = os.open(os.devnull, os.O_RDONLY)
                os.dup2(null, 0)
                for fd, key in ((1, "stdout"), (2, "stderr")):
                    target = os.open(request[key], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
                    os.dup2(target, fd)
                sys.argv = ["o3dgrasp", *request["argv"]]
                try:
                    code = o3dgrasp.cli.main(request["argv"])
                except SystemExit as exc:
                    code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
                    if isinstance(exc.code, str):
                        print(exc.code, file=sys.stderr)
                except BaseException:  # noqa: BLE001 - as the interpreter would: a traceback
                    traceback.print_exc()
                    code = 1
            finally:
                try:
                    sys.stdout.flush()
                    sys.stderr.flush()
                finally:
                    os._exit(code or 0)
        deadline = time.monotonic() + float(request["timeout"])
        status = None
        while status is None:
            done, raw = os.waitpid(pid, os.WNOHANG)
            if done:
                status = raw
            elif time.monotonic() > deadline:
                os.kill(pid, 9)
                os.waitpid(pid, 0)
                break
            else:
                time.sleep(0.005)
        if status is None:
            code = None
        elif os.WIFSIGNALED(status):
            code = -os.WTERMSIG(status)
        else:
            code = os.WEXITSTATUS(status)
        print(json.dumps({"code": code}), flush=True)
    return 0


# -------------------------------------------------------------- readers in one child


def read_file(kind: str, path: str | Path, *, pipeline: bool = True) -> None:
    """Read one file as the command line does; raises what the readers raise.

    ``pipeline=False`` stops after the reader: a part file is read by its source's reader
    (``read_mesh`` and ``make_part``, or ``read_points``) without the scan pipeline
    (Open3D's outlier filter, normals, the height field) that ``load_bodies`` runs.
    """
    if kind == "gripper":
        from o3dgrasp.gripper import load_gripper

        load_gripper(path)
    elif kind == "poses":
        from o3dgrasp.document import read_poses

        read_poses(path)
    elif kind == "grasps":
        from o3dgrasp.document import read_grasps_document

        read_grasps_document(path)
    elif kind == "manifest":
        from o3dgrasp.batch.catalogue import read_catalogue

        read_catalogue(path)
    elif kind == "csv":
        from o3dgrasp.lab import read_measurements

        read_measurements(path)
    elif pipeline:
        from o3dgrasp.part import load_bodies

        load_bodies(path, pixel_size_mm=2.0)
    else:
        from o3dgrasp.part import make_part
        from o3dgrasp.sources import detect_source
        from o3dgrasp.sources.mesh import read_mesh
        from o3dgrasp.sources.pointcloud import read_points

        if detect_source(path)[0] == "mesh":
            make_part(*read_mesh(path), path=str(path))
        else:
            read_points(path)


def read_case(kind: str, path: str, *, pipeline: bool = True) -> str:
    """:func:`read_file` with its verdict as one line (runs in the reading child)."""
    from o3dgrasp.errors import O3dGraspError

    try:
        read_file(kind, path, pipeline=pipeline)
    except O3dGraspError as exc:
        text = str(exc)
        if "\n" in text:
            return f"not one line {text[:300]!r}"
        if Path(path).name not in text and Path(path).parent.name not in text:
            return f"file not named {text[:300]}"
        return "error " + text[:300]
    except MemoryError:
        return "MemoryError"
    except Exception as exc:  # noqa: BLE001 - that is the finding
        return f"traceback {type(exc).__name__}: {str(exc)[:300]}"
    return "ok"


def read_listing(listing: str, *, pipeline: bool) -> int:
    """Read the ``kind<TAB>path`` lines of *listing*; print ``BEGIN i`` and ``END i verdict``."""
    os.environ.setdefault("CI", "1")
    for index, line in enumerate(Path(listing).read_text().splitlines()):
        kind, _, path = line.partition("\t")
        print(f"BEGIN {index}", flush=True)
        verdict = read_case(kind, path, pipeline=pipeline).replace("\n", " ")
        print(f"END {index} {verdict}", flush=True)
    return 0


def run_read_cases(cases: list[Case], *, timeout_s: float = 30.0, pipeline: bool = True,
                   progress: Callable[[Outcome], None] | None = None) -> list[Outcome]:
    """Read every case in a long-lived child, restarted after a case kills or hangs it.

    ``pipeline=False``: the readers only (see :func:`read_file`).
    """
    flags = [] if pipeline else ["--readers-only"]
    outcomes: list[Outcome] = []
    todo = list(cases)
    with tempfile.TemporaryDirectory(prefix="o3dgrasp-fuzz-") as tmp:
        listing = Path(tmp) / "cases.txt"
        while todo:
            listing.write_text("".join(f"{FORMATS[c.format].kind}\t{c.path}\n" for c in todo))
            with open(Path(tmp) / "stderr.txt", "w+b") as errors:
                child = subprocess.Popen(
                    [sys.executable, str(FUZZ), "--child", str(listing), *flags],
                    stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=errors,
                    env=_environment(), cwd=ROOT,
                )
                done = _collect(child, todo, timeout_s=timeout_s, errors=errors)
            for outcome in done:
                outcomes.append(outcome)
                if progress:
                    progress(outcome)
            todo = todo[len(done):]
    return outcomes


def _collect(
    child: subprocess.Popen, todo: list[Case], *, timeout_s: float, errors
) -> list[Outcome]:
    """Outcomes of the cases the child finished, plus the one that killed it, if any."""
    selector = selectors.DefaultSelector()
    selector.register(child.stdout, selectors.EVENT_READ)
    buffer = b""
    done: list[Outcome] = []
    deadline = time.monotonic() + timeout_s
    while len(done) < len(todo):
        if not selector.select(max(0.0, deadline - time.monotonic())):
            child.kill()
            child.wait()
            done.append(Outcome(todo[len(done)], "hang", f"no answer in {timeout_s:g} s"))
            break
        chunk = os.read(child.stdout.fileno(), 65536)
        if not chunk:  # the child died in the middle of a case
            code = child.wait()
            errors.seek(0)
            stderr = errors.read().decode("utf-8", "replace")
            if len(done) < len(todo):
                outcome = judge(todo[len(done)], code if code else 1, stdout="", stderr=stderr)
                done.append(outcome if code else Outcome(outcome.case, "exit 0 early"))
            break
        buffer += chunk
        *lines, buffer = buffer.split(b"\n")
        for raw in lines:
            line = raw.decode("utf-8", "replace")
            if line.startswith("BEGIN "):
                deadline = time.monotonic() + timeout_s
            elif line.startswith("END "):
                _, _, verdict = line.split(" ", 2)
                case = todo[len(done)]
                word = verdict.split(" ", 1)
                if verdict == "ok":
                    done.append(Outcome(case, "ok"))
                elif word[0] == "error":
                    done.append(Outcome(case, "error", word[1] if len(word) > 1 else ""))
                else:
                    done.append(Outcome(case, verdict.split(":")[0][:40], verdict))
    selector.close()
    if child.poll() is None:
        child.kill()
    child.wait()
    child.stdout.close()
    return done


