"""Screenshots of a page (e.g. a ``tools.view --html`` replay) in headless Chromium.

Drives Debian's ``chromium`` through the DevTools protocol on a loopback port (with the
``websockets`` client viser already depends on): navigate, wait ``wait_s`` seconds of real time
for the WebGL scene to draw (SwiftShader on a machine without a GPU), capture a PNG. Chromium's
``--screenshot`` flag cannot be used: viser's client renders continuously, so its virtual-time
budget never runs out.
"""

from __future__ import annotations

import asyncio
import base64
import contextlib
import json
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path

from icwm_mj.io import atomic_write_bytes

FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader", "--use-angle=swiftshader",
         "--disable-quic", "--no-first-run", "--disable-background-networking", "--disable-component-update",
         "--disable-sync", "--hide-scrollbars", "--mute-audio")


HIDE_NOTICES = ("(() => { const s = document.createElement('style');"
                " s.textContent = '[class*=\"Notification\"] { display: none !important; }';"
                " document.head.appendChild(s); })()")
PAUSE = "window.dispatchEvent(new KeyboardEvent('keydown', {code: 'Space', key: ' '}))"
"""Viser's client shows a "software WebGL" notice under SwiftShader; a screenshot hides it."""


def chromium() -> str | None:
    """Path of a Chromium binary, or None."""
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _pixels(png: bytes):
    import io

    import numpy as np
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("L"), dtype=np.float32)


async def _capture(ws_url: str, url: str, wait_s: float, width: int, height: int, pause: bool,
                   settle_s: float, max_shots: int = 30) -> bytes:
    import websockets

    async with websockets.connect(ws_url, max_size=64 * 1024 * 1024) as ws:
        counter = 0

        async def call(method: str, **params):
            nonlocal counter
            counter += 1
            ident = counter
            await ws.send(json.dumps({"id": ident, "method": method, "params": params}))
            while True:
                msg = json.loads(await ws.recv())
                if msg.get("id") == ident:
                    if "error" in msg:
                        raise RuntimeError(f"{method}: {msg['error']}")
                    return msg.get("result", {})

        await call("Emulation.setDeviceMetricsOverride", width=width, height=height, deviceScaleFactor=1, mobile=False)
        await call("Page.enable")
        await call("Page.navigate", url=url)
        await asyncio.sleep(wait_s)
        if pause:       # viser's player toggles on Space; then let the slow renderer catch up
            await call("Runtime.evaluate", expression=PAUSE)
            await asyncio.sleep(settle_s)
        await call("Runtime.evaluate", expression=HIDE_NOTICES)
        await asyncio.sleep(0.5)
        # the software renderer may still be fading the scene in: shoot until two shots agree
        prev, png = None, b""
        for _ in range(max_shots):
            png = base64.b64decode((await call("Page.captureScreenshot", format="png"))["data"])
            now = _pixels(png)
            if prev is not None and now.shape == prev.shape and float(abs(now - prev).mean()) < 0.2:
                break
            prev = now
            await asyncio.sleep(2.0)
        return png


def _stop(proc: subprocess.Popen) -> None:
    """End the browser and its helper processes (its own process group, started above)."""
    try:
        os.killpg(proc.pid, signal.SIGTERM)
    except ProcessLookupError:
        return
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        pass
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:           # helpers still writing the profile folder?
        try:
            os.killpg(proc.pid, 0)
        except ProcessLookupError:
            proc.wait()
            return
        time.sleep(0.2)
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()


def screenshot(url: str, out: str | Path, *, width: int = 1280, height: int = 720, wait_s: float = 12.0,
               pause: bool = True, settle_s: float = 3.0, timeout_s: float = 180.0) -> Path:
    """Open ``url`` (``file://`` or loopback ``http://``) in headless Chromium and write a PNG to ``out``.

    After ``wait_s`` s a recording's playback is paused (``pause``) and the page gets ``settle_s``
    s more: under SwiftShader the scene's React-drawn nodes (lines, labels) lag the pose updates
    of a playing recording by several frames, so a shot of a playing replay would show agents
    ahead of their trails. Then it shoots every 2 s until two consecutive shots agree (the
    software renderer fades a scene in over many frames) or 30 shots were taken."""
    binary = chromium()
    if binary is None:
        raise RuntimeError("no chromium binary (Debian: apt-get install chromium)")
    port = _free_port()
    with tempfile.TemporaryDirectory(prefix="icwm-chromium-", ignore_cleanup_errors=True) as profile:
        proc = subprocess.Popen([binary, *FLAGS, f"--remote-debugging-port={port}",
                                 "--remote-debugging-address=127.0.0.1", f"--user-data-dir={profile}",
                                 f"--window-size={width},{height}", "about:blank"],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        try:
            deadline = time.monotonic() + 30
            ws_url = None
            while time.monotonic() < deadline and ws_url is None:
                try:
                    with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=2) as r:
                        pages = [p for p in json.load(r) if p.get("type") == "page"]
                    ws_url = pages[0]["webSocketDebuggerUrl"] if pages else None
                except OSError:
                    time.sleep(0.3)
            if ws_url is None:
                raise RuntimeError("chromium did not open its DevTools port")
            png = asyncio.run(asyncio.wait_for(_capture(ws_url, url, wait_s, width, height, pause, settle_s),
                                               timeout_s))
        finally:
            _stop(proc)
    return atomic_write_bytes(out, png)


__all__ = ["chromium", "screenshot"]
