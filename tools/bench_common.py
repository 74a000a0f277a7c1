"""What the sections of tools/bench.py share: the repository's paths, the cache folder in
/tmp, the machine line of every table, and running a child process timed.

tools/ is no package: tools/bench.py puts its own folder on ``sys.path`` and imports this.
"""

from __future__ import annotations

import os
import platform
import subprocess
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PARTS = ROOT / "samples/parts"
GRIPPERS = ROOT / "samples/grippers"
#: What the sections generate once and keep between runs (parts, scans, scenes).
CACHE = Path(tempfile.gettempdir()) / "o3dgrasp-bench"
#: The command line whose hidden flags run a section's timed work in a fresh process.
BENCH = Path(__file__).resolve().with_name("bench.py")


class Machine:
    """The machine line of a table: architecture, cores and how busy they were while the
    section ran (the load average, and the share of CPU time the hypervisor gave to other
    machines, "steal", which slows every figure down and is out of our hands)."""

    def __init__(self) -> None:
        self._start = self._cpu_times()
        self.load_start = os.getloadavg()[0]

    @staticmethod
    def _cpu_times() -> list[int]:
        try:
            with open("/proc/stat") as f:
                fields = f.readline().split()[1:9]  # user nice system idle iowait irq softirq steal
        except OSError:
            return []
        return [int(v) for v in fields]

    def steal(self) -> float | None:
        """Fraction of the CPU time since construction taken by the hypervisor (Linux only)."""
        end = self._cpu_times()
        if not end or not self._start:
            return None
        delta = [b - a for a, b in zip(self._start, end, strict=True)]
        return delta[7] / sum(delta) if sum(delta) else None

    def line(self, detail: str = "") -> str:
        steal = self.steal()
        busy = f"load average {self.load_start:.1f} at the start, {os.getloadavg()[0]:.1f} at the end"
        if steal is not None:
            busy += f", CPU steal {100 * steal:.0f} %"
        return f"Machine: {platform.machine()}, {os.cpu_count()} cores{detail} ({busy})"


def run_child(args: list[str], *, env: dict | None = None) -> tuple[float, str]:
    """Run a command (with *env* added to the environment); return (wall seconds, stdout)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(
        args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT,
        env=None if env is None else {**os.environ, **env},
    )
    out, err = proc.communicate()
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"benchmark command failed: {' '.join(args)}\n{err.decode()}")
    return wall, out.decode()


def timed(args: list[str]) -> tuple[float, float, float]:
    """Run a command, its output discarded; return (wall seconds, CPU seconds of it and its
    waited-for children, peak RSS in MB)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, cwd=ROOT)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    if os.waitstatus_to_exitcode(status) != 0:
        err = proc.stderr.read().decode()
        raise SystemExit(f"benchmark command failed: {' '.join(args)}\n{err}")
    return wall, usage.ru_utime + usage.ru_stime, usage.ru_maxrss / 1024
