"""Run ``hgcli live`` (the library call) in a thread, and the headset page in Debian's
headless chromium with IWER (tests/live/drive_page.cjs)."""

from __future__ import annotations

import base64
import json
import os
import shutil
import subprocess
import threading
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hgcli.guidance.config import GuideConfig
from hgcli.guidance.realtime import RealtimeOptions
from hgcli.live.web.run import LiveResult, run_live
from hgcli.live.web.server import STATIC, PageServer

PAGE_DIR = STATIC.parent / "page"
DRIVER = Path(__file__).with_name("drive_page.cjs")
CHROMIUM = "/usr/bin/chromium"
# A generous watchdog: a loaded machine (software WebGL in the browser, two cores shared)
# stalls the page or the server now and then, and these tests are not about stalls (a
# watchdog stop resets the solver live, which the offline run would not repeat).
CFG = replace(GuideConfig(), watchdog_s=2.0)


def need_browser() -> None:
    """Fail (never skip) when the real browser or the built page is missing: CI installs
    both through dev.sh setup, so a missing one is a broken set-up, not a pass."""
    missing = [what for what, ok in (
        (CHROMIUM, Path(CHROMIUM).is_file()), ("node", shutil.which("node") is not None),
        ("the page bundle", (STATIC / "app.js").is_file()),
        ("playwright-core", (PAGE_DIR / "node_modules" / "playwright-core").is_dir()))
        if not ok]
    if missing:
        pytest.fail(f"missing {', '.join(missing)}: run 'sh dev.sh setup'")


class LiveRun:
    """``run_live`` in a thread; ``url`` once served and warm; :meth:`finish` ends the
    stream and returns the result."""

    def __init__(self, out: Path, start: Path, cfg: GuideConfig = CFG,
                 opts: RealtimeOptions | None = None) -> None:
        self.ready = threading.Event()
        self.url = ""
        self.server: PageServer | None = None
        self.result: LiveResult | None = None
        self.error: BaseException | None = None

        def run() -> None:
            try:
                self.result = run_live(out, start, cfg, opts or RealtimeOptions(),
                                       on_ready=self._on_ready, on_server=self._on_server)
            except BaseException as err:
                self.error = err
                self.ready.set()

        self.thread = threading.Thread(target=run, daemon=True)
        self.thread.start()
        assert self.ready.wait(180), "the live server did not come up"
        if self.error is not None:
            raise self.error

    def _on_ready(self, url: str) -> None:
        self.url = url
        self.ready.set()

    def _on_server(self, server: PageServer) -> None:
        self.server = server

    def finish(self) -> LiveResult:
        assert self.server is not None
        self.server.end()
        self.thread.join(60)
        if self.error is not None:
            raise self.error
        assert self.result is not None
        return self.result


def drive_page(url: str, capture: dict[str, Any], tmp: Path, *, room: Any = None,
               screenshot: Path | None = None, timeout_s: float = 240.0,
               **extra: Any) -> dict[str, Any]:
    """Replay ``capture`` through the page in headless chromium; what the page saw.
    ``extra``: more driver settings (``viewport``, ``extraFlags``, ``timeoutMs``)."""
    need_browser()
    config = tmp / "drive.json"
    config.write_text(json.dumps({"url": url, "capture": capture, "room": room,
                                  "screenshot": str(screenshot) if screenshot else None,
                                  **extra}))
    env = dict(os.environ, HGCLI_PAGE_DIR=str(PAGE_DIR), HGCLI_CHROMIUM=CHROMIUM)
    proc = subprocess.run(["node", str(DRIVER), str(config)], capture_output=True,
                          text=True, env=env, timeout=timeout_s, check=False)
    assert proc.returncode == 0, proc.stderr[-4000:]
    out: dict[str, Any] = json.loads(proc.stdout)
    # an exception thrown in the page (a handler that stopped halfway) fails the run
    thrown = [line for line in out["logs"] if line.startswith("pageerror")]
    assert not thrown, thrown
    return out


def room_scene(vertices: np.ndarray, faces: np.ndarray, position: list[float],
               yaw: float) -> dict[str, Any]:
    """A Meta scene capture (what IWER's synthetic environment module loads) holding one
    global mesh, in its entity frame, at a pose (local-floor, turned ``yaw`` about +y)."""
    return {"spatialEntities": [{
        "uuid": "00000000-0000-4000-8000-000000000001",
        "semanticLabel_META": "GLOBAL_MESH",
        "locatable_META": {"position": dict(zip("xyz", position, strict=True)),
                           "orientation": {"x": 0.0, "y": float(np.sin(yaw / 2)), "z": 0.0,
                                           "w": float(np.cos(yaw / 2))}},
        "triangleMesh_META": {
            "vertices": base64.b64encode(vertices.astype("<f4").tobytes()).decode(),
            "indices": base64.b64encode(faces.astype("<u4").tobytes()).decode()},
    }]}
