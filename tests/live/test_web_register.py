"""The page's register control: the seed it sends is registered against the session's
spatial mesh (a simulated cell with the robot in it) and the reply snaps the hologram."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path

import aiohttp
import numpy as np
import pytest

from hgcli.live.web.hologram import xr2world
from hgcli.live.web.protocol import encode_frame
from hgcli.session.artifacts import Registration, load_ground_truth, save_registration
from hgcli.session.store import load_session
from hgcli.sim import simulate
from hgcli.sim.config import SimulateConfig

from .harness import LiveRun
from .test_web_server import HEAD, HELLO

pytestmark = pytest.mark.slow


async def _register(url: str, base2xr: np.ndarray) -> dict[str, object]:
    async with aiohttp.ClientSession() as cs, cs.ws_connect(url + "ws") as ws:
        await ws.receive_json()
        await ws.send_str(HELLO)
        for k in range(5):                      # frames with no hand tracked
            await ws.send_bytes(encode_frame(k, 1000.0 + 11 * k, HEAD, {}))
        await ws.send_str(json.dumps({"type": "seed",
                                      "base2xr": base2xr.reshape(-1).tolist()}))
        await ws.send_str(json.dumps({"type": "register"}))
        while True:
            msg = await ws.receive_json(timeout=300)
            if msg["type"] == "registration":
                return msg


def test_register_snaps_the_hologram_to_the_robot_in_the_mesh(tmp_path: Path) -> None:
    start = simulate(SimulateConfig(seed_rng=3), tmp_path / "cell")
    truth = load_ground_truth(start)
    assert truth is not None
    man = load_session(start).manifest
    save_registration(start, Registration(truth.robot_base2world, "truth", True))
    run = LiveRun(tmp_path / "out", start)
    # The user drops the hologram where the simulator's seed is (5 cm, 10 degrees off).
    seed_xr = np.linalg.inv(xr2world()) @ man.seed_base2world
    reply = asyncio.run(_register(run.url, seed_xr))
    run.finish()
    assert reply["verdict"] == "ok", reply
    snapped = xr2world() @ np.array(reply["base2xr"]).reshape(4, 4)
    assert np.linalg.norm(snapped[:3, 3] - truth.robot_base2world[:3, 3]) < 0.02
    assert 0.0 < float(reply["confidence"]) <= 1.0       # type: ignore[arg-type]
    # The seed is the session's, as the page placed it.
    assert np.allclose(load_session(tmp_path / "out").manifest.seed_base2world,
                       man.seed_base2world, atol=1e-6)
