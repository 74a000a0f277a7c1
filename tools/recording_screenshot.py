"""Screenshot a recording as a user sees it: the Rerun web viewer in headless Chromium.

    python tools/recording_screenshot.py out/plate_holes.rrd docs/images/recording_viewer.png

Serves the recording with ``rerun --web-viewer`` (the viewer that comes with rerun-sdk),
opens it in Debian's ``chromium`` with software rendering, waits for it to draw and saves
the page as a PNG; both processes are stopped at the end.  Needs ``chromium`` on PATH
(``apt-get install chromium``).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

VIEWER_URL = "http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2Flocalhost%3A{grpc}%2Fproxy"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_for(port: int, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=1.0):
                return
        except OSError:
            time.sleep(0.2)
    raise SystemExit(f"the Rerun web viewer did not start on port {port}")


def screenshot(rrd: Path, png: Path, *, size=(1600, 1000), budget_ms: int = 30000) -> None:
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        raise SystemExit("chromium is not installed: apt-get install chromium")
    rerun = Path(sys.executable).with_name("rerun")
    web, grpc = _free_port(), _free_port()
    viewer = subprocess.Popen(
        [str(rerun if rerun.is_file() else "rerun"), "--web-viewer", "--bind", "127.0.0.1",
         "--web-viewer-port", str(web), "--port", str(grpc), str(rrd)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        start_new_session=True,  # .venv/bin/rerun starts the real viewer as its child
    )
    try:
        _wait_for(web, 30.0)
        _wait_for(grpc, 30.0)
        with tempfile.TemporaryDirectory() as profile:
            tmp = Path(profile) / "shot.png"
            subprocess.run(
                [chromium, "--headless=new", "--no-sandbox", "--use-angle=swiftshader",
                 "--enable-unsafe-swiftshader", f"--user-data-dir={profile}",
                 f"--window-size={size[0]},{size[1]}", f"--virtual-time-budget={budget_ms}",
                 f"--screenshot={tmp}", VIEWER_URL.format(web=web, grpc=grpc)],
                check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=180,
            )
            from o3dgrasp._files import write_atomic

            write_atomic(png, tmp.read_bytes(), inputs=[rrd])
    finally:
        # The whole group: terminating the wrapper alone left the viewer running.
        with contextlib.suppress(ProcessLookupError):
            os.killpg(viewer.pid, signal.SIGTERM)
        viewer.wait(timeout=10)
    print(f"wrote {png}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("rrd", type=Path)
    parser.add_argument("png", type=Path)
    parser.add_argument("--width", type=int, default=1600)
    parser.add_argument("--height", type=int, default=1000)
    parser.add_argument(
        "--budget-ms", type=int, default=30000,
        help="virtual time the page gets to load and draw (raise it on a busy machine)",
    )
    args = parser.parse_args()
    screenshot(args.rrd, args.png, size=(args.width, args.height), budget_ms=args.budget_ms)
    return 0


if __name__ == "__main__":
    sys.exit(main())
