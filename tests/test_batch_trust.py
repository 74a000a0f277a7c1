"""``o3dgrasp batch`` where it must be trusted: a bad ``--scheduler``, a scheduler lost
mid-run, the counts it reports, ``--workers``, failed rows, ``--out-dir``, resuming and
manifests.

Every socket is on 127.0.0.1: a closed port, an HTTP server and a service banner in
threads of this process, and a real ``dask scheduler`` with a ``dask worker`` as
processes (one pair shared by the module, through which most batches run with a warm
worker; one pair of its own for the test that kills its scheduler).  Parts are small
plates and the sample hex plate, at 1-2 mm pixels.
"""

from __future__ import annotations

import contextlib
import hashlib
import http.server
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import psutil
import pytest

from o3dgrasp.batch import ClusterOptions, run_catalogue
from o3dgrasp.cli import main
from o3dgrasp.settings import Settings
from o3dgrasp.testing.meshes import box

from .conftest import write_mesh

ROOT = Path(__file__).resolve().parents[1]
SMALL = str(ROOT / "samples/grippers/pad_small.toml")
HEX = ROOT / "samples/parts/hex_plate.stl"
DASK = str(Path(sys.executable).parent / "dask")
FAST = ["--pixel-size", "2", "--max-grasps", "30"]


def _plate(path: Path, size=(120.0, 80.0, 2.0)) -> str:
    path.parent.mkdir(parents=True, exist_ok=True)
    v, t = box(size, center=(size[0] / 2, size[1] / 2, size[2] / 2))
    return write_mesh(path, v, t)


def _pair(path: Path) -> str:
    """Two plates side by side: a mesh file with two bodies."""
    path.parent.mkdir(parents=True, exist_ok=True)
    v1, t1 = box((100.0, 60.0, 2.0), center=(50.0, 30.0, 1.0))
    v2, t2 = box((60.0, 40.0, 2.0), center=(190.0, 20.0, 1.0))
    return write_mesh(path, np.vstack([v1, v2]), np.vstack([t1, t2 + len(v1)]))


def _rows(out_dir: Path) -> dict[str, dict]:
    doc = json.loads((out_dir / "catalogue.json").read_text())
    return {r["part"]: r for r in doc["parts"]}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


class _Dask:
    """A ``dask scheduler`` and one ``dask worker`` (one thread) as processes."""

    def __init__(self, folder: Path) -> None:
        folder.mkdir(parents=True, exist_ok=True)
        self.port = _free_port()
        self.address = f"tcp://127.0.0.1:{self.port}"
        self.file = folder / "scheduler.json"
        env = dict(
            os.environ,
            DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES="0",
            DASK_DISTRIBUTED__SCHEDULER__WORKER_SATURATION="1.0",
        )
        quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL, "cwd": folder}
        self.scheduler = subprocess.Popen(
            [DASK, "scheduler", "--host", "127.0.0.1", "--port", str(self.port),
             "--no-dashboard", "--scheduler-file", str(self.file)],
            env=env, **quiet,
        )  # fmt: skip
        end = time.monotonic() + 60
        while not self.file.exists():
            if self.scheduler.poll() is not None or time.monotonic() > end:
                raise RuntimeError("dask scheduler did not start")
            time.sleep(0.1)
        self.worker = subprocess.Popen(
            [DASK, "worker", self.address, "--nworkers", "1", "--nthreads", "1",
             "--memory-limit", "3GiB", "--no-dashboard"],
            env=env, **quiet,
        )  # fmt: skip

    def stop(self) -> None:
        _stop(self.worker)
        _stop(self.scheduler)


@pytest.fixture(scope="module")
def dask_cluster(tmp_path_factory):
    """The module's scheduler and worker, for every batch run through ``--scheduler``."""
    cluster = _Dask(tmp_path_factory.mktemp("dask"))
    try:
        yield cluster
    finally:
        cluster.stop()


@pytest.fixture(scope="module")
def doomed_cluster(tmp_path_factory):
    """A scheduler and worker of their own, for the test that kills the scheduler."""
    cluster = _Dask(tmp_path_factory.mktemp("doomed"))
    try:
        yield cluster
    finally:
        cluster.stop()


def _refusal(capsys, argv: list[str], *words: str) -> str:
    """Run *argv*: a refusal of one line within 15 s; its line."""
    t0 = time.monotonic()
    code = main(argv)
    seconds = time.monotonic() - t0
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    assert lines[0].startswith("o3dgrasp: error: ") and "Traceback" not in err
    for w in words:
        assert w in lines[0], lines[0]
    assert seconds < 15, (seconds, lines[0])
    return lines[0]


# ---------------------------------------------------------------- 1. --scheduler, asked first


class _Quiet(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args) -> None:
        pass


@contextlib.contextmanager
def _http_server():
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), _Quiet)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield server.server_address[1]
    finally:
        server.shutdown()
        server.server_close()


@contextlib.contextmanager
def _banner_server(banner: bytes):
    """Sends *banner* to whoever connects, then keeps the connection open."""
    listener = socket.create_server(("127.0.0.1", 0))
    listener.settimeout(0.2)
    held: list[socket.socket] = []
    stop = threading.Event()

    def serve():
        while not stop.is_set():
            try:
                conn, _ = listener.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            conn.sendall(banner)
            held.append(conn)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        yield listener.getsockname()[1]
    finally:
        stop.set()
        thread.join(5)
        for c in held:
            c.close()
        listener.close()


def _batch(cat: Path, out: Path, *extra: str) -> list[str]:
    return ["batch", str(cat), "-g", SMALL, *FAST, "--out-dir", str(out), *extra]


def test_a_bad_scheduler_address_is_refused_at_once_and_nothing_is_written(
    tmp_path, capsys, dask_cluster, doomed_cluster
):
    # (The clusters are not used here: they start while this test waits on the servers.)
    cat = tmp_path / "parts"
    _plate(cat / "a.stl")
    out = tmp_path / "out"
    closed = _free_port()
    _refusal(capsys, _batch(cat, out, "--scheduler", f"tcp://127.0.0.1:{closed}"),
             "--scheduler", f"tcp://127.0.0.1:{closed}", "no Dask scheduler answers",
             "connection refused")  # fmt: skip
    with _http_server() as port:  # Dask's client would wait ~10 min for it
        _refusal(capsys, _batch(cat, out, "--scheduler", f"127.0.0.1:{port}",
                                "--scheduler-timeout", "1.5"),
                 f"--scheduler 127.0.0.1:{port}", "not a Dask scheduler",
                 "sent nothing in 1.5 s")  # fmt: skip
    _refusal(capsys, _batch(cat, out, "--scheduler", f"127.0.0.1:{closed}",
                            "--scheduler-timeout", "0"),
             "`--scheduler-timeout` must be finite and > 0, got 0.0")  # fmt: skip
    with _banner_server(b"SSH-2.0-OpenSSH_9.6\r\n") as port:  # Dask: MemoryError
        _refusal(capsys, _batch(cat, out, "--scheduler", f"tcp://127.0.0.1:{port}"),
                 f"--scheduler tcp://127.0.0.1:{port}", "not a Dask scheduler",
                 "'SSH-2.0-OpenSSH_9.6'")  # fmt: skip
    assert not out.exists()


def test_a_bad_scheduler_file_is_one_line(tmp_path, capsys):
    cat = tmp_path / "parts"
    _plate(cat / "a.stl")
    out = tmp_path / "out"
    missing = tmp_path / "nope.json"
    _refusal(capsys, _batch(cat, out, "--scheduler", str(missing)),
             f"--scheduler {missing}", "no such scheduler file")  # fmt: skip
    bad = tmp_path / "bad.json"
    bad.write_text("{bad")  # Dask: AssertionError
    _refusal(capsys, _batch(cat, out, "--scheduler", str(bad)), str(bad), "not JSON")
    bad.write_text('{"type": "Scheduler"}')
    _refusal(capsys, _batch(cat, out, "--scheduler", str(bad)), str(bad), 'no "address"')
    closed = _free_port()
    bad.write_text(json.dumps({"address": f"tcp://127.0.0.1:{closed}"}))
    _refusal(capsys, _batch(cat, out, "--scheduler", str(bad)),
             str(bad), f"tcp://127.0.0.1:{closed}", "no Dask scheduler answers")  # fmt: skip
    assert not out.exists()


def test_a_real_scheduler_passes_by_address_and_by_file(tmp_path, dask_cluster, capsys):
    cat = tmp_path / "parts"
    _plate(cat / "a.stl")
    for k, where in enumerate((dask_cluster.address, str(dask_cluster.file))):
        out = tmp_path / f"out{k}"
        assert main(["-q", *_batch(cat, out, "--scheduler", where)]) == 0
        assert _rows(out)["a"]["status"] == "ok"
    assert capsys.readouterr().err == ""
    from o3dgrasp.batch.probe import scheduler_address

    worker = next(iter(_worker_addresses(dask_cluster.address)))
    with pytest.raises(Exception, match="not a Dask scheduler .*a worker's"):
        scheduler_address(worker)


def _worker_addresses(address: str) -> list[str]:
    from distributed import Client

    with Client(address, timeout=10) as client:
        return list(client.scheduler_info(n_workers=-1)["workers"])


# ---------------------------------------------------------------- 3. counts agree


def test_the_progress_ends_at_the_summary_count(tmp_path, dask_cluster, capsys, monkeypatch):
    cat = tmp_path / "parts"
    _pair(cat / "pair.stl")  # two bodies, known once read
    _plate(cat / "plate.stl")
    (cat / "zz_corrupt.stl").write_bytes(b"solid broken\nfacet normal 0 0 nonsense\n")
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)  # the terminal's bar
    code = main(_batch(cat, tmp_path / "out", "--scheduler", dask_cluster.address))
    captured = capsys.readouterr()
    assert code == 1
    assert re.search(r"^done: 4 parts, 3 ok, 1 failed, 0 skipped", captured.out, re.MULTILINE)
    counts = re.findall(r"(\d+)/(\d+) \[", captured.err)  # tqdm: "k/N [elapsed<left, …]"
    assert counts and counts[-1] == ("4", "4"), captured.err


# ---------------------------------------------------------------- 5. a failed row names its file


def _killing_render(result):
    """Kills its own worker process on the marker part."""
    if "kill_me" in result.part.path:
        os.kill(os.getpid(), signal.SIGKILL)
    return {"json": b"{}\n"}


def test_a_failed_row_starts_with_its_file(tmp_path, dask_cluster, capsys):
    cat = tmp_path / "parts"
    _plate(cat / "kill_me.stl")
    (rows,) = [
        o.row
        for o in run_catalogue(
            str(cat), [SMALL], Settings(pixel_size_mm=2.0, max_grasps=10),
            render=_killing_render, cluster=ClusterOptions(scheduler=dask_cluster.address),
        )
    ]  # fmt: skip
    assert rows.status == "failed"
    assert rows.error == (
        f"{cat / 'kill_me.stl'}: the worker running it died (a crash, or its memory limit)"
    )
    # A limit no worker can live with is refused before any work.
    out = tmp_path / "out"
    _refusal(capsys, _batch(cat, out, "--memory-limit", "100MB"),
             "--memory-limit", "100MB", "less than a worker needs")  # fmt: skip
    assert not out.exists()


# ---------------------------------------------------------------- 6. --out-dir


def test_out_dir_must_be_new_empty_or_an_earlier_output(tmp_path, dask_cluster, capsys):
    cat = tmp_path / "parts"
    _plate(cat / "a.stl")
    site = tmp_path / "site"
    site.mkdir()
    (site / "index.html").write_text("<p>someone's page</p>\n")
    line = _refusal(capsys, _batch(cat, site), f"--out-dir {site}", "did not write",
                    "index.html")  # fmt: skip
    assert "earlier batch's output" in line
    assert [p.name for p in site.iterdir()] == ["index.html"]
    assert (site / "index.html").read_text() == "<p>someone's page</p>\n"
    _refusal(capsys, _batch(cat, cat), f"--out-dir {cat}", "catalogue folder")
    assert sorted(p.name for p in cat.iterdir()) == ["a.stl"]

    out = tmp_path / "out"
    (out / "empty").mkdir(parents=True)  # an empty folder is taken as it is
    empty = out / "empty"
    assert main(["-q", *_batch(cat, empty, "--scheduler", dask_cluster.address)]) == 0
    assert main(["-q", *_batch(cat, empty, "--scheduler", dask_cluster.address)]) == 0
    assert _rows(empty)["a"]["status"] == "skipped"  # an earlier output: taken again
    (empty / "notes.txt").write_text("mine\n")
    before = {p: p.stat().st_mtime_ns for p in empty.rglob("*")}
    _refusal(capsys, _batch(cat, empty), f"--out-dir {empty}", "notes.txt")
    assert {p: p.stat().st_mtime_ns for p in empty.rglob("*")} == before


# ---------------------------------------------------------------- 7. resume checks what it skips


def _digest(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def test_resume_verifies_the_files_it_skips(tmp_path, dask_cluster):
    cat = tmp_path / "parts"
    for name, width in (("a", 120.0), ("b", 140.0), ("c", 160.0)):
        _plate(cat / f"{name}.stl", size=(width, 80.0, 2.0))
    out = tmp_path / "out"
    argv = ["-q", *_batch(cat, out, "--scheduler", dask_cluster.address)]
    assert main(argv) == 0
    rows = _rows(out)
    assert rows["a"]["outputs"]["a.json"] == {
        "size": (out / "a.json").stat().st_size, "sha256": _digest(out / "a.json")
    }  # fmt: skip
    assert set(rows["b"]["outputs"]) == {"b.json", "pictures/b.png"}
    first = {p: p.read_bytes() for p in out.rglob("*.*") if p.name != "catalogue.json"}
    kept = {p: p.stat().st_mtime_ns for p in (out / "c.json", out / "pictures" / "c.png")}

    (out / "a.json").write_bytes(first[out / "a.json"][:100])  # truncated
    (out / "pictures" / "b.png").unlink()  # deleted
    assert main(argv) == 0
    status = {k: r["status"] for k, r in _rows(out).items()}
    assert status == {"a": "ok", "b": "ok", "c": "skipped"}
    assert (out / "a.json").read_bytes() == first[out / "a.json"]  # byte-identical again
    assert (out / "pictures" / "b.png").read_bytes() == first[out / "pictures" / "b.png"]
    assert {p: p.stat().st_mtime_ns for p in kept} == kept  # intact: not rewritten

    # A catalogue.json without the records (an older o3dgrasp): its rows cannot be
    # verified, so they are computed again (and recorded).
    doc = json.loads((out / "catalogue.json").read_text())
    for row in doc["parts"]:
        del row["outputs"]
    del doc["other_outputs"]
    (out / "catalogue.json").write_text(json.dumps(doc))
    assert main(argv) == 0
    assert {r["status"] for r in _rows(out).values()} == {"ok"}
    assert all(r["outputs"] for r in _rows(out).values())


# ---------------------------------------------------------------- 8. manifests


@pytest.mark.parametrize(
    "name, text, words",
    [
        ("cat.csv", "path,name\nparts/a.stl,x\nparts/b.stl,y\nparts/c.stl,x\n",
         ["'x'", "line 2 (parts/a.stl)", "line 4 (parts/c.stl)"]),
        ("cat.toml", ('[[part]]\npath = "parts/a.stl"\nname = "x"\n'
                      '[[part]]\npath = "parts/b.stl"\nname = "x"\n'),
         ["'x'", "part 1 (parts/a.stl)", "part 2 (parts/b.stl)"]),
        ("cat.toml", '[[part]]\npath = ["a.stl"]\n', ["part 1", "`path` must be a string"]),
    ],
)  # fmt: skip
def test_manifest_errors_name_the_rows(tmp_path, capsys, name, text, words):
    for part in ("a", "b", "c"):
        _plate(tmp_path / "parts" / f"{part}.stl")
    (tmp_path / name).write_text(text)
    line = _refusal(capsys, _batch(tmp_path / name, tmp_path / "out"), str(tmp_path / name),
                    *words)  # fmt: skip
    assert "missing" not in line
    assert not (tmp_path / "out").exists()


# ---------------------------------------------------------------- 4. --workers is bounded


def _descendants(leave_out: set[int] = frozenset()) -> set[int]:
    """The processes under this one (the test's), but *leave_out*."""
    try:
        kids = psutil.Process(os.getpid()).children(recursive=True)
    except psutil.Error:
        return set()
    return {k.pid for k in kids} - leave_out


def test_workers_are_bounded_by_the_parts_cores_and_memory(tmp_path, capsys):
    cat = tmp_path / "parts"
    _plate(cat / "a.stl")
    seconds, most = {}, {}
    for n in (1, 999):
        leave_out = _descendants()  # the clusters of other tests: not the batch's
        peak = [0]
        stop = threading.Event()

        def watch(peak=peak, stop=stop, leave_out=leave_out):
            while not stop.is_set():
                peak[0] = max(peak[0], len(_descendants(leave_out)))
                stop.wait(0.05)

        watcher = threading.Thread(target=watch, daemon=True)
        watcher.start()
        t0 = time.monotonic()
        code = main(_batch(cat, tmp_path / f"out{n}", "--workers", str(n)))
        seconds[n] = time.monotonic() - t0
        stop.set()
        watcher.join()
        most[n] = peak[0]
        assert code == 0
    err = [x for x in capsys.readouterr().err.splitlines() if "warning" in x]
    assert len(err) == 1 and err[0].startswith("o3dgrasp: warning: --workers 999: starting 1 ")
    assert "1 part to compute" in err[0]
    assert most[999] <= 4, most
    assert seconds[999] <= 3 * seconds[1], seconds


# ---------------------------------------------------------------- 2. a scheduler lost mid-run


def test_a_lost_scheduler_ends_the_run_and_a_rerun_finishes_it(
    tmp_path, dask_cluster, doomed_cluster
):
    cat = tmp_path / "parts"
    cat.mkdir()
    for k in range(6):
        shutil.copy(HEX, cat / f"p{k}.stl")
    out = tmp_path / "out"
    doomed = doomed_cluster
    try:
        argv = [sys.executable, "-m", "o3dgrasp", "batch", str(cat), "-g", SMALL, "--pixel-size",
                "1", "--out-dir", str(out), "--scheduler", doomed.address]  # fmt: skip
        batch = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        end = time.monotonic() + 180
        while not list(out.glob("p*.json")):
            assert batch.poll() is None and time.monotonic() < end, batch.communicate()
            time.sleep(0.05)
        doomed.scheduler.kill()
        lost = time.monotonic()
        stdout, stderr = batch.communicate(timeout=90)
        after = time.monotonic() - lost
    finally:
        doomed.stop()
    assert batch.returncode == 1 and after < 60, (after, stderr)
    assert "Traceback" not in stderr and "distributed." not in stderr, stderr
    assert all(line.startswith("o3dgrasp") for line in stderr.splitlines()), stderr
    rows = _rows(out)
    assert len(rows) == 6 and re.search(r"^done: 6 parts, ", stdout, re.MULTILINE)
    finished = {k for k, r in rows.items() if r["status"] == "ok"}
    assert finished and len(finished) < 6
    for k, r in rows.items():
        if k not in finished:
            assert r["status"] == "failed"
            assert r["error"].startswith(f"{cat / k}.stl: the scheduler {doomed.address} ")
            assert "was lost" in r["error"]
    assert sorted(p.stem for p in out.glob("p*.json")) == sorted(finished)

    code = main(["-q", "batch", str(cat), "-g", SMALL, "--pixel-size", "1", "--out-dir",
                 str(out), "--scheduler", dask_cluster.address])  # fmt: skip
    assert code == 0
    status = {k: r["status"] for k, r in _rows(out).items()}
    assert status == {k: "skipped" if k in finished else "ok" for k in rows}
