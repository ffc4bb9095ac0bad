"""A screenshot of an episode's Rerun recording in Rerun's web viewer, for the docs.

    python scripts/rerun_screenshot.py [SCENE] [--seconds S] [-o docs/figures/rerun.png]

Runs SCENE for S seconds with ``--rerun``, serves the recording with the installed package's
own web viewer (``rerun --serve-web``), opens it in headless Chromium (Debian's ``chromium``,
software WebGL through SwiftShader) over the DevTools protocol, waits for the viewer to load
the data, and saves the page as a PNG. Needs the ``viewer`` extra and ``chromium``.
"""

from __future__ import annotations

import argparse
import asyncio
import base64
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
VIEWER_PORT, GRPC_PORT, DEVTOOLS_PORT = 9090, 9876, 9333


def _wait_http(url: str, timeout_s: float) -> bytes:
    end = time.monotonic() + timeout_s
    while True:
        try:
            return urllib.request.urlopen(url, timeout=2).read()
        except OSError:
            if time.monotonic() > end:
                raise SystemExit(f"rerun_screenshot: nothing answered at {url} within {timeout_s:.0f} s")
            time.sleep(0.3)


async def _capture(ws_url: str, url: str, out: Path, wait_s: float, size: tuple[int, int]) -> None:
    from tornado.websocket import websocket_connect  # jupyter's tornado: a websocket client at hand

    ws = await websocket_connect(ws_url, max_message_size=1 << 28)
    ids = iter(range(1, 1 << 30))

    async def call(method: str, **params):
        n = next(ids)
        await ws.write_message(json.dumps({"id": n, "method": method, "params": params}))
        while True:
            msg = json.loads(await ws.read_message())
            if msg.get("id") == n:
                if "error" in msg:
                    raise SystemExit(f"rerun_screenshot: {method}: {msg['error']}")
                return msg.get("result", {})

    await call("Emulation.setDeviceMetricsOverride", width=size[0], height=size[1], deviceScaleFactor=1, mobile=False)
    await call("Page.navigate", url=url)
    await asyncio.sleep(wait_s)  # the viewer's wasm compiles and streams the recording in real time
    shot = await call("Page.captureScreenshot", format="png")
    out.write_bytes(base64.b64decode(shot["data"]))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scene", nargs="?", default="circle")
    ap.add_argument("--seconds", type=float, default=8.0, help="episode length [s] (default 8)")
    ap.add_argument("--wait", type=float, default=60.0, help="seconds the viewer gets to load (default 60)")
    ap.add_argument("-o", "--output", type=Path, default=ROOT / "docs" / "figures" / "rerun.png")
    args = ap.parse_args(argv)
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    rerun = Path(sys.executable).with_name("rerun")
    if chromium is None or not rerun.exists():
        print("rerun_screenshot: needs Debian's chromium and the viewer extra's rerun", file=sys.stderr)
        return 2
    import socket

    for port in (VIEWER_PORT, GRPC_PORT, DEVTOOLS_PORT):
        with socket.socket() as sock:
            if sock.connect_ex(("127.0.0.1", port)) == 0:
                print(f"rerun_screenshot: port {port} is in use (a viewer left running?); stop it first", file=sys.stderr)
                return 2
    with tempfile.TemporaryDirectory() as tmp:
        rrd = Path(tmp) / "episode.rrd"
        subprocess.run([sys.executable, "-m", "stereo_servo.cli", "-q", "run", args.scene, "-o", str(Path(tmp) / "run"),
                        "--no-video", "--set", f"episode.duration_s={args.seconds}", "--rerun", str(rrd)],
                       check=False, env={**os.environ, "STEREO_SERVO_NO_VIDEO": "1"})
        server = subprocess.Popen([str(rerun), "--serve-web", str(rrd), "--web-viewer-port", str(VIEWER_PORT),
                                   "--port", str(GRPC_PORT)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                  env={**os.environ, "RERUN_ANALYTICS": "0"}, start_new_session=True)
        browser = subprocess.Popen([chromium, "--headless=new", "--no-sandbox", "--use-angle=swiftshader",
                                    "--enable-unsafe-swiftshader", "--window-size=1600,1000",
                                    f"--remote-debugging-port={DEVTOOLS_PORT}", f"--user-data-dir={tmp}/chromium",
                                    "about:blank"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                   start_new_session=True)
        try:
            _wait_http(f"http://127.0.0.1:{VIEWER_PORT}/", 30)
            tabs = json.loads(_wait_http(f"http://127.0.0.1:{DEVTOOLS_PORT}/json", 30))
            ws_url = next(t["webSocketDebuggerUrl"] for t in tabs if t["type"] == "page")
            url = f"http://127.0.0.1:{VIEWER_PORT}?url=rerun%2Bhttp%3A%2F%2Flocalhost%3A{GRPC_PORT}%2Frelay"
            args.output.parent.mkdir(parents=True, exist_ok=True)
            asyncio.run(_capture(ws_url, url, args.output, args.wait, (1600, 1000)))
        finally:  # each in a session of its own: the group goes, children included (the viewer's server
            # outlived a plain terminate() once, and the next screenshot showed its stale recording)
            import signal

            for proc in (browser, server):
                try:
                    os.killpg(proc.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    os.killpg(proc.pid, signal.SIGKILL)
                    proc.wait(timeout=10)
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
