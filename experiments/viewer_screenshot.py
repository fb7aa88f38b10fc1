"""A screenshot of ``arm-nbv view`` in a real headless browser (Chromium, software WebGL).

Starts the viewer on a free localhost port for a run directory (or an ``eval planners``
output), puts its timeline at a step, opens the page in ``chromium --headless`` through the DevTools protocol, waits for
the scene to arrive and draw, and saves the page as a PNG::

    python experiments/viewer_screenshot.py runs/demo --out docs/viewer.png --step 3 --motion 60

Needs Debian's ``chromium`` (``apt-get install -y chromium``) and viser (``pip install
"arm-nbv[viewer]"``). Prints one JSON line: the file, its size, and how long each stage took.
"""

from __future__ import annotations

import argparse
import asyncio
import base64
import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _devtools_page(port: int, timeout_s: float = 30.0) -> str:
    """The DevTools websocket of the browser's first page."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=2) as r:
                pages = [t for t in json.load(r) if t.get("type") == "page"]
            if pages:
                return pages[0]["webSocketDebuggerUrl"]
        except OSError:
            pass
        if time.monotonic() > deadline:
            raise RuntimeError(f"chromium's DevTools did not answer on port {port} within {timeout_s:.0f} s")
        time.sleep(0.5)


async def _capture(ws_url: str, url: str, width: int, height: int, wait_s: float) -> bytes:
    import websockets

    async with websockets.connect(ws_url, max_size=64 * 1024 * 1024) as ws:
        ids = iter(range(1, 1_000_000))

        async def call(method: str, **params):
            i = next(ids)
            await ws.send(json.dumps({"id": i, "method": method, "params": params}))
            while True:
                msg = json.loads(await ws.recv())
                if msg.get("id") == i:
                    if "error" in msg:
                        raise RuntimeError(f"{method}: {msg['error']}")
                    return msg.get("result", {})

        await call("Emulation.setDeviceMetricsOverride", width=width, height=height, deviceScaleFactor=1, mobile=False)
        await call("Page.enable")
        await call("Page.navigate", url=url)
        await asyncio.sleep(wait_s)  # the scene streams in over the websocket, then draws
        # software WebGL is what a headless browser has; its notice is not part of the picture
        await call("Runtime.evaluate", expression=(
            "document.querySelectorAll('.mantine-Notification-root').forEach(n => n.remove())"))
        await asyncio.sleep(1.0)
        shot = await call("Page.captureScreenshot", format="png")
        return base64.b64decode(shot["data"])


def small_png(png: bytes, colors: int) -> bytes:
    """``png`` with a palette of ``colors`` (octree, no dither): a quarter of the bytes,
    the same picture to the eye. ``colors`` 0 keeps it as it is."""
    if colors <= 0:
        return png
    import io

    from PIL import Image

    im = Image.open(io.BytesIO(png)).convert("RGB")
    buf = io.BytesIO()
    im.quantize(colors=colors, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE).save(buf, "PNG",
                                                                                                 optimize=True)
    return buf.getvalue()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", help="a run directory of arm-nbv run, or an eval planners output (--keep-runs)")
    parser.add_argument("--out", default="docs/viewer.png", help="PNG to write (default: docs/viewer.png)")
    parser.add_argument("--step", type=int, default=-1, help="step the timeline shows (default: the last)")
    parser.add_argument("--motion", type=int, default=100, help="percent of that step's motion (default: 100)")
    parser.add_argument("--size", type=int, nargs=2, default=(1280, 760), metavar=("W", "H"), help="page size [px]")
    parser.add_argument("--wait", type=float, default=25.0, help="seconds to let the page load and draw")
    parser.add_argument("--colors", type=int, default=256, help="palette size of the PNG; 0: full colour")
    parser.add_argument("--browser", default=shutil.which("chromium") or "chromium", help="the Chromium binary")
    args = parser.parse_args(argv)

    from arm_nbv.viewer.run_data import RunData, open_folder
    from arm_nbv.viewer.eval_viewer import EvalViewer
    from arm_nbv.viewer.mission_viewer import MissionViewer
    from arm_nbv.viewer.server import start_server

    t0 = time.perf_counter()
    data = open_folder(args.folder)
    server = start_server("127.0.0.1", 0)
    if isinstance(data, RunData):
        viewer = MissionViewer(server, data)
        n = len(data.steps)
    else:
        viewer = EvalViewer(server, data)
        n = max(len(r.steps) for r in viewer.runs)
    viewer.timeline.step.value = args.step % n if n else 0
    viewer.timeline.motion.value = args.motion
    t_viewer = time.perf_counter() - t0

    devtools = _free_port()
    profile = tempfile.mkdtemp(prefix="arm-nbv-chromium-")
    browser = subprocess.Popen(
        [args.browser, "--headless=new", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader",
         "--enable-unsafe-swiftshader", "--hide-scrollbars", "--no-first-run", f"--user-data-dir={profile}",
         f"--remote-debugging-port={devtools}", f"--window-size={args.size[0]},{args.size[1]}", "about:blank"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        t1 = time.perf_counter()
        png = asyncio.run(_capture(_devtools_page(devtools), f"http://127.0.0.1:{server.get_port()}/",
                                   args.size[0], args.size[1], args.wait))
        t_shot = time.perf_counter() - t1
    finally:
        browser.terminate()
        try:
            browser.wait(timeout=10)
        except subprocess.TimeoutExpired:
            browser.kill()
        shutil.rmtree(profile, ignore_errors=True)
        viewer.close()
        server.stop()
    png = small_png(png, args.colors)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    tmp.write_bytes(png)
    os.replace(tmp, out)
    print(json.dumps({"png": str(out), "bytes": len(png), "viewer_s": round(t_viewer, 1),
                      "screenshot_s": round(t_shot, 1)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
