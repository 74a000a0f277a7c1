"""Screenshot a recording as a user sees it: the Rerun web viewer in headless Chromium.

    python tools/recording_screenshot.py out/plate_holes.rrd docs/images/recording_viewer.png

Serves the recording with ``rerun --web-viewer`` (the viewer that comes with rerun-sdk),
opens it in Debian's ``chromium`` with software rendering, gives it a minute of real time to
draw (``--wait-s``) and saves the page as a PNG over the DevTools protocol; both processes
are stopped at the end.  Needs ``chromium`` on PATH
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


def screenshot(rrd: Path, png: Path, *, size=(1600, 1000), wait_s: float = 60.0) -> None:
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        raise SystemExit("chromium is not installed: apt-get install chromium")
    rerun = Path(sys.executable).with_name("rerun")
    web, grpc, devtools = _free_port(), _free_port(), _free_port()
    viewer = subprocess.Popen(
        [str(rerun if rerun.is_file() else "rerun"), "--web-viewer", "--bind", "127.0.0.1",
         "--web-viewer-port", str(web), "--port", str(grpc), str(rrd)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        start_new_session=True,  # .venv/bin/rerun starts the real viewer as its child
    )
    browser = None
    try:
        _wait_for(web, 30.0)
        _wait_for(grpc, 30.0)
        with tempfile.TemporaryDirectory() as profile:
            browser = subprocess.Popen(
                [chromium, "--headless=new", "--no-sandbox", "--use-angle=swiftshader",
                 "--enable-unsafe-swiftshader", f"--user-data-dir={profile}",
                 f"--window-size={size[0]},{size[1]}", f"--remote-debugging-port={devtools}",
                 "about:blank"],
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
            )
            data = _capture(devtools, VIEWER_URL.format(web=web, grpc=grpc), size, wait_s)
            from o3dgrasp._files import write_atomic

            write_atomic(png, data, inputs=[rrd])
    finally:
        # The whole groups: terminating the wrappers alone left the viewer running.
        for process in (browser, viewer):
            if process is not None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(process.pid, signal.SIGTERM)
                process.wait(timeout=10)
    print(f"wrote {png}")


def _capture(devtools: int, url: str, size: tuple[int, int], wait_s: float) -> bytes:
    """Open *url* in the browser behind DevTools port *devtools*, let it draw for *wait_s*
    seconds of real time and return the page as PNG bytes.

    The viewer compiles its WebAssembly and shaders on the CPU (SwiftShader): Chromium's
    ``--screenshot`` with a virtual time budget captured the page before its first frame,
    so the page is given real time instead, over the DevTools protocol.
    """
    import asyncio
    import base64
    import json
    import urllib.request

    from tornado.websocket import websocket_connect  # installed with Dask distributed

    deadline = time.monotonic() + 30.0
    while True:
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{devtools}/json") as r:
                page = next(t for t in json.load(r) if t["type"] == "page")
            break
        except (OSError, StopIteration):
            if time.monotonic() > deadline:
                raise SystemExit("chromium did not open its DevTools port") from None
            time.sleep(0.3)

    async def session() -> bytes:
        ws = await websocket_connect(page["webSocketDebuggerUrl"], max_message_size=1 << 28)
        calls = iter(range(1, 1 << 30))

        async def call(method: str, **params) -> dict:
            n = next(calls)
            ws.write_message(json.dumps({"id": n, "method": method, "params": params}))
            while True:
                message = json.loads(await ws.read_message())
                if message.get("id") == n:
                    return message.get("result", {})

        await call("Emulation.setDeviceMetricsOverride", width=size[0], height=size[1],
                   deviceScaleFactor=1, mobile=False)
        await call("Page.navigate", url=url)
        await asyncio.sleep(wait_s)
        shot = await call("Page.captureScreenshot", format="png")
        ws.close()
        return base64.b64decode(shot["data"])

    return asyncio.run(session())


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("rrd", type=Path)
    parser.add_argument("png", type=Path)
    parser.add_argument("--width", type=int, default=1600)
    parser.add_argument("--height", type=int, default=1000)
    parser.add_argument(
        "--wait-s", type=float, default=60.0,
        help="seconds the page gets to load and draw (raise it on a busy machine)",
    )
    args = parser.parse_args()
    screenshot(args.rrd, args.png, size=(args.width, args.height), wait_s=args.wait_s)
    return 0


if __name__ == "__main__":
    sys.exit(main())
