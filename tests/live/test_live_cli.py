"""`hgcli live` from the command line: the URL line, HTTPS with a kept certificate, the
session written, bad usage."""

from __future__ import annotations

import asyncio
import json
import os
import re
import ssl
import subprocess
import sys
import time

import aiohttp
import numpy as np
from typer.testing import CliRunner

from hgcli.cli import app
from hgcli.live.web.protocol import encode_frame
from hgcli.live.web.tls import certificate
from hgcli.session.store import load_session

from .captures import hand_joints_xr, start_session
from .test_web_server import HEAD, HELLO

URL = re.compile(r"open (\S+) on the headset")


def _serve(args: list[str], env: dict[str, str]) -> tuple[subprocess.Popen[str], str]:
    proc = subprocess.Popen([sys.executable, "-m", "hgcli", "live", *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stderr is not None
    deadline = time.time() + 180
    while time.time() < deadline:
        line = proc.stderr.readline()
        if not line:
            break
        match = URL.search(line)
        if match:
            return proc, match.group(1)
    proc.kill()
    raise AssertionError(f"no URL line: {proc.communicate()}")


async def _push(url: str, t: np.ndarray, right: np.ndarray, ctx: ssl.SSLContext | None
                ) -> str:
    rng = np.random.default_rng(0)
    async with aiohttp.ClientSession() as cs:
        async with cs.get(url, ssl=ctx) as page:
            html = await page.text()
        async with cs.ws_connect(url + "ws", ssl=ctx) as ws:
            await ws.receive_json()
            await ws.send_str(HELLO)
            for k, (tt, p) in enumerate(zip(t, right, strict=True)):
                await ws.send_bytes(encode_frame(k, tt * 1e-6, HEAD, {1: hand_joints_xr(p, rng)}))
                await asyncio.sleep(1 / 60)
    return html


def test_live_over_https_prints_the_url_and_writes_the_session(tmp_path) -> None:  # type: ignore[no-untyped-def]
    start, t, right = start_session(tmp_path / "start", seconds=1.0)
    env = dict(os.environ, XDG_CONFIG_HOME=str(tmp_path / "config"))
    proc, url = _serve([str(tmp_path / "out"), "--from", str(start), "--host", "127.0.0.1",
                        "--port", "0", "--duration", "6", "--json"], env)
    cert = tmp_path / "config" / "hgcli" / "live-cert.pem"
    assert url.startswith("https://127.0.0.1:") and cert.is_file()
    ctx = ssl.create_default_context(cafile=str(cert))     # the page's certificate verifies
    html = asyncio.run(_push(url, t, right, ctx))
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert "hgcli live" in html
    report = json.loads(out)
    assert report["stream"]["frames"] == len(t) == report["frames"]
    assert len(load_session(tmp_path / "out").hands) == len(t)
    # Kept: asked again for the same address, the same certificate comes back.
    before = cert.read_bytes()
    certificate("127.0.0.1", tmp_path / "config" / "hgcli")
    assert cert.read_bytes() == before


def test_live_refuses_a_non_empty_out_and_bad_usage(tmp_path) -> None:  # type: ignore[no-untyped-def]
    start, _, _ = start_session(tmp_path / "start", seconds=0.5)
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "x").write_text("x")
    res = CliRunner().invoke(app, ["live", str(tmp_path / "busy"), "--from", str(start),
                                   "--http", "--port", "0"])
    assert res.exit_code == 1 and "not empty" in res.output
    assert (tmp_path / "busy" / "x").read_text() == "x"
    res = CliRunner().invoke(app, ["live", str(tmp_path / "o"), "--from", str(start),
                                   "--base-pose", "1,2"])
    assert res.exit_code == 2
