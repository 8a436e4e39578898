"""python -m tools.view: serves on loopback only, answers a websocket client, stops on Ctrl-C,
writes recordings of any layout, refuses bad input with one line."""

from __future__ import annotations

import asyncio
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from icwm_mj.scenes.defaults import default_layout
from icwm_mj.scenes.shifts import apply_shifts
from icwm_mj.viz.replay import decode_recording, embedded_recording, read_recording
from tools.layouts import build
from tools.view import main

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def dataset(scripted_episodes):
    return scripted_episodes("navigation", episodes=2, max_steps=15, batch=2)


def _listeners(port: int) -> list[str]:
    """Local addresses of the TCP sockets listening on ``port`` (from /proc/net/tcp and tcp6)."""
    out = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        if not os.path.exists(table):
            continue
        for line in Path(table).read_text().splitlines()[1:]:
            fields = line.split()
            addr, p = fields[1].split(":")
            if fields[3] == "0A" and int(p, 16) == port:
                out.append(addr)
    return out


async def _first_message(url: str) -> bytes:
    import viser
    import websockets

    async with websockets.connect(url, subprotocols=[f"viser-v{viser.__version__}"]) as ws:
        return await asyncio.wait_for(ws.recv(), timeout=10)


def test_serves_on_loopback_only_answers_and_stops_on_ctrl_c(dataset):
    proc = subprocess.Popen([sys.executable, "-m", "tools.view", str(dataset), "--port", "0"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line, deadline = "", time.monotonic() + 60
        while "serving" not in line and time.monotonic() < deadline:
            line = proc.stdout.readline()
            assert line or proc.poll() is None, proc.stderr.read()
        m = re.search(r"at http://127\.0\.0\.1:(\d+)", line)
        assert m, line
        port = int(m.group(1))
        assert _listeners(port) == ["0100007F"]                # 127.0.0.1, nothing on 0.0.0.0 or ::
        assert len(asyncio.run(_first_message(f"ws://127.0.0.1:{port}"))) > 0
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    assert "stopped" in out and "Traceback" not in err
    assert _listeners(port) == []


def test_a_port_in_use_is_a_clear_error(dataset, capsys):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        assert main([str(dataset), "--port", str(port)]) == 2
    err = capsys.readouterr().err
    assert f"cannot listen on 127.0.0.1:{port}" in err and "Traceback" not in err


@pytest.mark.parametrize("args,message", [
    (["missing.arrow"], "no such file"),
    (["README.md"], "unknown file kind '.md'"),
    (["tests"], "is a directory"),
    ([], "give a PATH"),
    (["{data}", "--html", "out.htm"], "must end in .html"),
    (["{data}", "--record", "no/such/dir/x.viser"], "does not exist"),
    (["{data}", "--screenshot", "x.png"], "give --html too"),
    (["{data}", "--episode", "9", "--record", "{tmp}/x.viser"], "has 2 episode(s)"),
    (["{data}", "--model", "{tmp}"], "not a world-model checkpoint"),
    (["--density", "{data}", "--model", "{tmp}"], "not a grid probe"),
    (["{data}", "--port", "70000"], "--port must be in 0..65535"),
    (["{data}", "--port", "-1"], "--port must be in 0..65535"),
    (["{tmp}/huge.viser"], "over the 536,870,912-byte limit"),
    (["{tmp}/liar.viser"], "the header declares"),
])
def test_bad_input_is_one_line_not_a_traceback(args, message, dataset, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(ROOT)
    import zstandard

    body = zstandard.ZstdCompressor().compress(b"\0" * 64)         # 64 real bytes
    (tmp_path / "huge.viser").write_bytes((2 << 30).to_bytes(8, "little") + body)   # declares 2 GiB
    (tmp_path / "liar.viser").write_bytes((1000).to_bytes(8, "little") + body)      # declares 1,000
    args = [a.format(data=dataset, tmp=tmp_path) for a in args]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err and err.count("\n") == 1


def test_records_any_layout_from_its_spec_and_its_mjcf(tmp_path, capsys):
    layout = apply_shifts(default_layout("two_door"), ["stretched"])
    files = build(layout, tmp_path / "layout")
    for src in (files["spec"], files["mjcf"]):
        out = tmp_path / f"{src.suffix[1:]}.html"
        assert main([str(src), "--html", str(out), "--record", str(out.with_suffix(".viser"))]) == 0
        for rec in (read_recording(out.with_suffix(".viser")), decode_recording(embedded_recording(out.read_text()))):
            boxes = [m for _, m in rec["messages"] if m["type"] == "BoxMessage"]
            walls = sorted(tuple(round(v, 6) for v in m["props"]["dimensions"][:2]) for m in boxes
                           if m["name"].startswith("/truth/walls/"))
            assert walls == sorted((round(2 * w.half[0], 6), round(2 * w.half[1], 6)) for w in layout.walls)
            assert {"/truth/doors/red", "/truth/doors/blue"} <= {m["name"] for m in boxes}
    assert "html" in capsys.readouterr().out


@pytest.mark.slow
@pytest.mark.skipif(not any(os.path.exists(p) for p in ("/usr/bin/chromium", "/usr/bin/chromium-browser")),
                    reason="Debian's chromium is not installed")
def test_screenshot_of_the_html_replay_shows_the_scene(dataset, tmp_path):
    import numpy as np
    from PIL import Image

    png = tmp_path / "shot.png"
    assert main([str(dataset), "--html", str(tmp_path / "r.html"), "--screenshot", str(png)]) == 0
    img = np.asarray(Image.open(png).convert("RGB")).astype(int)
    wall = np.abs(img - np.array([89, 89, 97])).sum(-1) < 60          # the walls' grey, lit
    assert img.shape[:2] == (720, 1280) and wall.mean() > 0.005
