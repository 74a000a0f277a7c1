"""``o3dgrasp batch`` and :mod:`o3dgrasp.batch`: catalogues on Dask distributed.

Small parts (boxes) at a 2 mm pixel keep the runs quick.  One run uses the command's own
LocalCluster; the others share one LocalCluster started here (through ``--scheduler``),
and one test starts a real ``dask scheduler`` and ``dask worker`` as processes.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from o3dgrasp.batch import ClusterOptions, read_catalogue, run_catalogue
from o3dgrasp.batch.catalogue import MANIFEST_COLUMNS
from o3dgrasp.cli import main
from o3dgrasp.errors import InvalidInputError
from o3dgrasp.settings import Settings
from o3dgrasp.testing.meshes import box

from .conftest import write_mesh

ROOT = Path(__file__).resolve().parents[1]
SMALL = str(ROOT / "samples/grippers/pad_small.toml")
LARGE = str(ROOT / "samples/grippers/pad_large.toml")
BIN = Path(sys.executable).parent
FAST = ["--pixel-size", "2", "--max-grasps", "30"]


def _plate(path: Path, size=(120.0, 80.0, 2.0)) -> str:
    path.parent.mkdir(parents=True, exist_ok=True)
    v, t = box(size, center=(size[0] / 2, size[1] / 2, size[2] / 2))
    return write_mesh(path, v, t)


def _pair(path: Path) -> str:
    """Two plates side by side, 20 mm apart: a mesh file with two bodies."""
    v1, t1 = box((100.0, 60.0, 2.0), center=(50.0, 30.0, 1.0))
    v2, t2 = box((60.0, 40.0, 2.0), center=(190.0, 20.0, 1.0))
    return write_mesh(path, np.vstack([v1, v2]), np.vstack([t1, t2 + len(v1)]))


def _catalogue(root: Path) -> Path:
    cat = root / "parts"
    _plate(cat / "plate.stl")
    _plate(cat / "strip.stl", size=(200.0, 30.0, 2.0))
    _plate(cat / "sub" / "plate.stl", size=(90.0, 90.0, 3.0))
    _pair(cat / "pair.stl")
    (cat / "corrupt.stl").write_bytes(b"solid broken\nfacet normal 0 0 nonsense\n")
    (cat / "notes.txt").write_text("not a part\n")
    return cat


def _grasp_json(tmp: Path, part: str, *extra: str) -> bytes:
    """What ``o3dgrasp grasp`` writes for *part* (the same path string the batch names)."""
    out = tmp / f"grasp_{abs(hash((part, extra)))}.json"
    assert main(["-q", "grasp", part, *extra, "--out", str(out)]) == 0
    return out.read_bytes()


def _rows(out_dir: Path) -> dict[str, dict]:
    doc = json.loads((out_dir / "catalogue.json").read_text())
    return {r["part"]: r for r in doc["parts"]}


@pytest.fixture(scope="module")
def shared_cluster():
    """A LocalCluster for the tests that reach it through --scheduler (workers stay warm)."""
    import dask
    from distributed import LocalCluster

    config = {
        "distributed.scheduler.allowed-failures": 1,
        "distributed.scheduler.worker-saturation": 1.0,
    }
    with dask.config.set(config):
        cluster = LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            memory_limit="3GiB",
            silence_logs=50,
            # no HTTP server on Dask's usual port 8787 (taken by a second test run: a warning)
            scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
        )
    try:
        yield cluster.scheduler_address
    finally:
        cluster.close()


@pytest.fixture(scope="module")
def first_run(tmp_path_factory):
    """One batch on the command's own LocalCluster of two workers."""
    root = tmp_path_factory.mktemp("batch")
    cat = _catalogue(root)
    out = root / "out"
    argv = ["-q", "batch", str(cat), "-g", SMALL, "-g", LARGE, *FAST]
    code = main([*argv, "--out-dir", str(out), "--workers", "2"])
    return root, cat, out, code


# ---------------------------------------------------------------- catalogues, no cluster


def test_a_folder_lists_part_files_and_names_collisions_stably(tmp_path):
    for name in ("a/plate.stl", "b/plate.stl", "plate.step", "card.stl", "x/catalogue.stl"):
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_bytes(b"")
    (tmp_path / "readme.md").write_text("")
    (tmp_path / ".hidden.stl").write_bytes(b"")
    (tmp_path / ".git").mkdir()
    (tmp_path / ".git" / "x.stl").write_bytes(b"")
    cat = read_catalogue(str(tmp_path))
    names = {Path(p.path).relative_to(tmp_path).as_posix(): p.name for p in cat.parts}
    assert names == {
        "a/plate.stl": "plate-a-stl",
        "b/plate.stl": "plate-b-stl",
        "plate.step": "plate-step",
        "card.stl": "card",
        "x/catalogue.stl": "catalogue-x-stl",  # "catalogue" is the summary's name
    }
    assert all(p.path.startswith(str(tmp_path)) for p in cat.parts)
    assert read_catalogue(str(tmp_path)) == cat  # the same names every time


def test_manifests_give_per_part_options(tmp_path):
    (tmp_path / "cat.csv").write_text(
        "path,units,mass,body,options,grippers,name\n"
        "# a comment\n"
        "parts/a.stl,m,0.5,,sensor=-z;k=v,g1.toml;g2.toml,\n"
        "parts/b.stl,,,2,,,bee\n"
    )
    cat = read_catalogue(str(tmp_path / "cat.csv"))
    a, b = cat.parts
    assert a.path == str(tmp_path / "parts/a.stl") and a.name == "a"
    assert a.units == "m" and a.mass_kg == 0.5 and a.options == (("k", "v"), ("sensor", "-z"))
    assert a.grippers == (str(tmp_path / "g1.toml"), str(tmp_path / "g2.toml"))
    assert (b.name, b.body, b.grippers) == ("bee", "2", ())
    (tmp_path / "cat.toml").write_text(
        '[[part]]\npath = "parts/a.stl"\ndensity = 2.7\n[part.options]\nsensor = "-z"\n'
        '[[part]]\npath = "parts/a.stl"\nbody = 1\n'
    )
    a, a2 = read_catalogue(str(tmp_path / "cat.toml")).parts
    assert (a.density_g_cm3, a.options, a.name) == (2.7, (("sensor", "-z"),), "a")
    assert (a2.body, a2.name) == ("1", "a-2")  # the same file twice: a stable suffix


@pytest.mark.parametrize(
    "text, words",
    [
        ("path,colour\na.stl,red\n", "unknown key 'colour' in the header row"),
        ("units\nmm\n", "no `path` column"),
        ("path,units\na.stl,feet\n", "line 2: unknown units 'feet'"),
        ("path,mass\na.stl,-1\n", "`mass` must be finite and > 0"),
        ("path\n", "lists no parts"),
    ],
)
def test_a_bad_manifest_is_one_line_exit_2(tmp_path, capsys, text, words):
    (tmp_path / "cat.csv").write_text(text)
    code = main(["batch", str(tmp_path / "cat.csv"), "-g", SMALL, "--out-dir", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and words in err and len(err.strip().splitlines()) == 1, err
    assert set(MANIFEST_COLUMNS) >= {"path", "units", "mass", "grippers"}


def test_bad_arguments_exit_2_before_any_work(tmp_path, capsys):
    _plate(tmp_path / "parts" / "p.stl")
    out = tmp_path / "o"
    assert main(["batch", str(tmp_path / "nothing"), "-g", SMALL, "--out-dir", str(out)]) == 2
    assert "no such catalogue" in capsys.readouterr().err
    (tmp_path / "bad.toml").write_text('name = "x"\nkind = "vacuum"\n')
    assert (
        main(
            [
                "batch",
                str(tmp_path / "parts"),
                "-g",
                str(tmp_path / "bad.toml"),
                "--out-dir",
                str(out),
            ]
        )
        == 2
    )
    assert "bad.toml" in capsys.readouterr().err
    assert main(["batch", str(tmp_path / "parts"), "--out-dir", str(out)]) == 2
    assert "no gripper" in capsys.readouterr().err
    assert not (out / "catalogue.json").exists()


# ---------------------------------------------------------------- the command's own cluster


def test_outputs_are_the_bytes_grasp_writes(first_run, tmp_path):
    _, cat, out, code = first_run
    assert code == 1  # the corrupt part failed
    for name, part, extra in [
        ("plate-stl", cat / "plate.stl", []),
        ("plate-sub-stl", cat / "sub" / "plate.stl", []),
        ("strip", cat / "strip.stl", []),
        ("pair.1", cat / "pair.stl", ["--body", "1"]),
        ("pair.2", cat / "pair.stl", ["--body", "2"]),
    ]:
        expected = _grasp_json(tmp_path, str(part), "-g", SMALL, "-g", LARGE, *FAST, *extra)
        assert (out / f"{name}.json").read_bytes() == expected, name


def test_the_summary_has_a_row_per_part_and_the_bad_one_failed(first_run):
    _, cat, out, _ = first_run
    rows = _rows(out)
    assert set(rows) == {"corrupt", "pair.1", "pair.2", "plate-stl", "plate-sub-stl", "strip"}
    bad = rows.pop("corrupt")
    assert bad["status"] == "failed" and bad["file"] == str(cat / "corrupt.stl")
    assert (
        bad["error"].startswith(str(cat / "corrupt.stl")) and "o3dgrasp-part-" not in bad["error"]
    )
    assert "\n" not in bad["error"] and not (out / "corrupt.json").exists()
    for row in rows.values():
        assert row["status"] == "ok" and row["gripper"] in ("pad_small", "pad_large")
        assert row["grasps"] > 0 and row["best_score"] > 0 and row["holds"] is True
        assert len(row["digest"]) == 64 and row["seconds"] > 0
    assert (rows["pair.1"]["body"], rows["pair.2"]["body"]) == ("1", "2")
    csv_lines = (out / "catalogue.csv").read_text().splitlines()
    assert csv_lines[0].startswith("part,file,body,status,gripper,grasps,best_score,holds")
    assert [line.split(",")[0] for line in csv_lines[1:]] == [
        "corrupt",
        "pair.1",
        "pair.2",
        "plate-stl",
        "strip",
        "plate-sub-stl",
    ]  # catalogue order (by path), whatever order the parts finished in
    doc = json.loads((out / "catalogue.json").read_text())
    assert doc["settings"]["pixel_size"] == 2.0 and doc["counts"] == {
        "ok": 5,
        "failed": 1,
        "skipped": 0,
    }


def test_the_index_lists_every_part_with_its_picture(first_run):
    _, _, out, _ = first_run
    page = (out / "index.html").read_text()
    for name in ("pair.1", "pair.2", "plate-stl", "plate-sub-stl", "strip"):
        assert f'src="pictures/{name}.png"' in page and f'href="{name}.json"' in page
        assert (out / "pictures" / f"{name}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert 'id="corrupt"' in page and "pictures/corrupt.png" not in page
    assert not list(out.rglob(".*"))  # no temporary file left behind


# ---------------------------------------------------------------- resume, on the shared cluster


def _part_files(out: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in out.glob("*.json") if p.name != "catalogue.json"}


def _copy_gripper(tmp_path: Path) -> str:
    g = tmp_path / "pad.toml"
    shutil.copy(SMALL, g)
    return str(g)


def test_resume_skips_current_parts_and_recomputes_what_changed(tmp_path, shared_cluster):
    cat = tmp_path / "parts"
    _plate(cat / "a.stl")
    _plate(cat / "b.stl", size=(150.0, 50.0, 2.0))
    g = _copy_gripper(tmp_path)
    out = tmp_path / "out"
    argv = [
        "-q",
        "batch",
        str(cat),
        "-g",
        g,
        *FAST,
        "--out-dir",
        str(out),
        "--scheduler",
        shared_cluster,
    ]
    assert main(argv) == 0
    first = _part_files(out)
    assert {r["status"] for r in _rows(out).values()} == {"ok"}

    before = (out / "catalogue.json").read_bytes()
    assert main([*argv[:-2], "--scheduler", "tcp://127.0.0.1:9"]) == 2  # asked first: refused
    assert (out / "catalogue.json").read_bytes() == before
    t0 = time.perf_counter()
    assert main(argv[:-2]) == 0  # every part current: no local cluster is started
    assert time.perf_counter() - t0 < 10
    assert {r["status"] for r in _rows(out).values()} == {"skipped"}
    assert _part_files(out) == first

    assert main([*argv, "--force"]) == 0
    assert {r["status"] for r in _rows(out).values()} == {"ok"}

    _plate(cat / "b.stl", size=(150.0, 60.0, 2.0))  # one part changes
    assert main(argv) == 0
    assert {k: r["status"] for k, r in _rows(out).items()} == {"a": "skipped", "b": "ok"}

    Path(g).write_text(Path(g).read_text().replace("diameter = 20.0", "diameter = 24.0"))
    assert main(argv) == 0  # a gripper changes: every part again
    assert {r["status"] for r in _rows(out).values()} == {"ok"}
    assert (out / "a.json").read_bytes() != first["a.json"]

    (out / "b.json").unlink()  # an output gone: that part again
    assert main(argv) == 0
    assert {k: r["status"] for k, r in _rows(out).items()} == {"a": "skipped", "b": "ok"}


def test_a_manifest_gives_each_part_its_own_options(tmp_path, shared_cluster):
    cat = tmp_path / "lab"
    a = _plate(cat / "parts" / "a.stl")
    pair = _pair(cat / "parts" / "pair.stl")
    (cat / "cat.csv").write_text(
        f"path,mass,grippers,body\nparts/a.stl,0.25,{SMALL},\nparts/pair.stl,,,2\n"
    )
    out = tmp_path / "out"
    code = main(
        [
            "-q",
            "batch",
            str(cat / "cat.csv"),
            "-g",
            LARGE,
            *FAST,
            "--out-dir",
            str(out),
            "--scheduler",
            shared_cluster,
        ]
    )
    assert code == 0
    assert (out / "a.json").read_bytes() == _grasp_json(
        tmp_path, a, "-g", SMALL, "--mass", "0.25", *FAST
    )
    assert (out / "pair.json").read_bytes() == _grasp_json(
        tmp_path, pair, "-g", LARGE, "--body", "2", *FAST
    )
    assert _rows(out)["pair"]["body"] == "2"


def test_report_and_recording_per_part(tmp_path, shared_cluster):
    cat = tmp_path / "parts"
    _plate(cat / "a.stl")
    out = tmp_path / "out"
    argv = ["-q", "batch", str(cat), "-g", SMALL, *FAST, "--out-dir", str(out),
            "--scheduler", shared_cluster]  # fmt: skip
    assert main([*argv, "--report"]) == 0
    assert sorted(p.name for p in (out / "reports" / "a").iterdir()) == [
        "grasps_z_neg.png", "grasps_z_pos.png", "heatmaps_z_neg.png", "heatmaps_z_pos.png"
    ]  # fmt: skip
    assert main([*argv, "--report"]) == 0 and _rows(out)["a"]["status"] == "skipped"
    assert main([*argv, "--rrd"]) == 0  # no recording yet: computed again
    assert _rows(out)["a"]["status"] == "ok"
    assert (out / "recordings" / "a.rrd").stat().st_size > 1000
    assert 'href="recordings/a.rrd"' in (out / "index.html").read_text()


def test_ctrl_c_leaves_whole_files_and_a_summary_of_what_is_done(
    tmp_path, shared_cluster, monkeypatch
):
    from o3dgrasp.batch.write import CatalogueWriter

    cat = tmp_path / "parts"
    for k in range(3):
        _plate(cat / f"p{k}.stl", size=(100.0 + 10 * k, 60.0, 2.0))
    calls = []
    real = CatalogueWriter.write_part

    def write_part(self, name, files, **kw):
        calls.append(name)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(self, name, files, **kw)

    monkeypatch.setattr(CatalogueWriter, "write_part", write_part)
    out = tmp_path / "out"
    code = main(
        [
            "-q",
            "batch",
            str(cat),
            "-g",
            SMALL,
            *FAST,
            "--out-dir",
            str(out),
            "--scheduler",
            shared_cluster,
        ]
    )
    assert code == 130
    rows = _rows(out)
    assert list(rows) == [calls[0]] and rows[calls[0]]["status"] == "ok"
    assert sorted(p.name for p in out.glob("*.json")) == ["catalogue.json", f"{calls[0]}.json"]
    assert not list(out.rglob(".*"))


# ---------------------------------------------------------------- faults


def _killing_render(result):
    """Kills its own worker process on the marker part; renders nothing otherwise."""
    if "kill_me" in result.part.path:
        os.kill(os.getpid(), signal.SIGKILL)
    return {"json": b"{}\n"}


def test_a_worker_that_dies_is_retried_then_its_part_fails(tmp_path, shared_cluster):
    cat = tmp_path / "parts"
    for name in ("a", "kill_me", "b"):
        _plate(cat / f"{name}.stl")
    outcomes = list(
        run_catalogue(
            str(cat),
            [SMALL],
            Settings(pixel_size_mm=2.0, max_grasps=10),
            render=_killing_render,
            cluster=ClusterOptions(scheduler=shared_cluster),
        )
    )
    # Both workers restarted before the next test: a nanny restarting its worker sets Dask's
    # pre-spawn variables (MALLOC_TRIM_THRESHOLD_) in this process's environment.
    from distributed import Client

    with Client(shared_cluster, timeout=30) as client:
        client.wait_for_workers(2, timeout=60)
    rows = {o.row.part: o.row for o in outcomes}
    assert rows["kill_me"].status == "failed" and "worker running it died" in rows["kill_me"].error
    assert rows["a"].status == rows["b"].status == "ok"
    assert all(o.files == {"json": b"{}\n"} for o in outcomes if o.row.status == "ok")


def _environ(names):
    import dask

    return {n: os.environ.get(n) for n in names} | {
        "profile": dask.config.get("distributed.worker.profile.enabled")
    }


def test_local_workers_run_lean_and_start_quietly(monkeypatch):
    # Dask's default MALLOC_TRIM_THRESHOLD_ makes every large array a fresh mapping; the
    # engine's own workers drop it (and only it) from the environment they are started with.
    # With Dask's usual HTTP port taken (a second batch, a dashboard), nothing is printed.
    import warnings

    from o3dgrasp.batch.engine import Call, Engine, local_worker_environ

    monkeypatch.delenv("MALLOC_TRIM_THRESHOLD_", raising=False)
    names = ("MALLOC_TRIM_THRESHOLD_", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")
    with contextlib.ExitStack() as stack:
        taken = stack.enter_context(socket.socket())
        with contextlib.suppress(OSError):  # already taken by something else: as good
            taken.bind(("127.0.0.1", 8787))
            taken.listen()
        caught = stack.enter_context(warnings.catch_warnings(record=True))
        warnings.simplefilter("always")
        with Engine(ClusterOptions(workers=1, memory_limit="2GiB")) as engine:
            (done,) = engine.run([Call(0, _environ, (names,))])
    assert [str(w.message) for w in caught] == []
    assert done.error == ""
    environ = dict(done.value)
    assert environ.pop("profile") is False  # no profiler: no dashboard to show it
    assert environ == {
        "MALLOC_TRIM_THRESHOLD_": None, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"
    }
    assert local_worker_environ() == {k: v for k, v in environ.items() if v is not None} | {
        "MKL_NUM_THREADS": "1"
    }


def test_the_api_rejects_a_bad_catalogue_before_any_work():
    with pytest.raises(InvalidInputError, match="no gripper"):
        run_catalogue(str(ROOT / "samples/parts"), [])


# ---------------------------------------------------------------- a real scheduler and worker


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_for_port(port: int, proc: subprocess.Popen, timeout_s: float = 60.0) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if proc.poll() is not None:
            raise RuntimeError(f"dask scheduler exited with {proc.returncode}")
        with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), 0.5):
            return
        time.sleep(0.2)
    raise TimeoutError(f"no scheduler on port {port}")


def test_an_existing_cluster_gives_the_same_outputs(first_run, tmp_path):
    _, cat, out, _ = first_run
    port = _free_port()
    elsewhere = tmp_path / "worker_cwd"  # the worker sees nothing of the parts' folder
    elsewhere.mkdir()
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL, "cwd": elsewhere}
    procs = []
    try:
        procs.append(
            subprocess.Popen(
                [
                    str(BIN / "dask"),
                    "scheduler",
                    "--host",
                    "127.0.0.1",
                    "--port",
                    str(port),
                    "--no-dashboard",
                ],
                **quiet,
            )
        )
        _wait_for_port(port, procs[0])
        procs.append(
            subprocess.Popen(
                [
                    str(BIN / "dask"),
                    "worker",
                    f"tcp://127.0.0.1:{port}",
                    "--nworkers",
                    "1",
                    "--nthreads",
                    "1",
                    "--no-dashboard",
                ],
                **quiet,
            )
        )
        there = tmp_path / "out"
        code = main(
            [
                "-q",
                "batch",
                str(cat),
                "-g",
                SMALL,
                "-g",
                LARGE,
                *FAST,
                "--out-dir",
                str(there),
                "--scheduler",
                f"tcp://127.0.0.1:{port}",
            ]
        )
    finally:
        # The worker first, while its scheduler still answers: a worker whose scheduler goes
        # away as it stops is only killed after its nanny's 8 s grace.
        for p in reversed(procs):
            p.terminate()
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
    assert code == 1
    for f in out.glob("*.json"):
        if f.name != "catalogue.json":
            assert (there / f.name).read_bytes() == f.read_bytes(), f.name

    def strip(rows):
        return {k: {**r, "seconds": 0} for k, r in rows.items()}

    assert strip(_rows(there)) == strip(_rows(out))
