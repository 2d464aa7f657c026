"""The page's register control: the seed it sends is registered against the session's
spatial mesh (a simulated cell with the robot in it) and the reply snaps the hologram; in
the real browser, the seed is placed by IWER's emulated hands (pinch, drag, turn)."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path

import aiohttp
import numpy as np
import pytest

from hgcli.live.web.hologram import xr2world
from hgcli.live.web.protocol import encode_frame
from hgcli.session.artifacts import (
    Registration,
    load_ground_truth,
    load_trajectory,
    save_registration,
)
from hgcli.session.store import load_session
from hgcli.sim import simulate
from hgcli.sim.config import SimulateConfig

from .harness import LiveRun, drive_page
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


def _heading(base2world: np.ndarray) -> float:
    """A level base pose's turn about the world's vertical (+z), which is local-floor's +y:
    the same angle, the same sense."""
    return float(np.arctan2(base2world[1, 0], base2world[0, 0]))


def _angle(v: np.ndarray) -> float:
    """The direction of a horizontal local-floor vector, turning as a yaw does."""
    return float(np.arctan2(-v[2], v[0]))


def _segment(a: np.ndarray, b: np.ndarray, n: int) -> np.ndarray:
    return a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)


def test_seed_gestures_place_the_hologram_and_register_snaps_it(tmp_path: Path) -> None:
    # The user's steps with IWER's own hands in the real browser: the right hand pinches
    # near the hologram's base and drags it onto the robot, the left hand pinches beside it
    # and turns it about the vertical, both let go, Register. The robot was moved since its
    # last registration, so the hologram starts 36 cm and 15 degrees from it.
    start = simulate(SimulateConfig(seed_rng=3), tmp_path / "cell")
    truth = load_ground_truth(start)
    assert truth is not None
    target_world = load_session(start).manifest.seed_base2world   # 5 cm, 10 degrees off
    stale = np.eye(4)
    c, s = np.cos(np.radians(-15.0)), np.sin(np.radians(-15.0))
    stale[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    stale[:3, 3] = [0.3, -0.2, 0.0]
    stale = truth.robot_base2world @ stale
    save_registration(start, Registration(stale, "before the robot was moved", True))
    to_xr = np.linalg.inv(xr2world())
    start_xr, target_xr = to_xr @ stale, to_xr @ target_world

    # The script, as pinch points in local-floor, one row per XR frame.
    grab = start_xr[:3, 3] + np.array([0.0, 0.05, 0.22])   # 23 cm from the base: in reach
    dropped = grab + target_xr[:3, 3] - start_xr[:3, 3]
    turn = _heading(target_world) - _heading(stale)
    arc = [dropped + 0.2 * np.array([np.cos(a), 0.0, -np.sin(a)])
           for a in np.linspace(0.0, turn, 60)]
    away = grab + np.array([1.0, 0.8, 0.0])
    rows: list[list[float]] = []

    def hold(right: np.ndarray, r_pinch: int, left: np.ndarray, l_pinch: int) -> None:
        rows.append([*right, r_pinch, *left, l_pinch])

    for _ in range(15):
        hold(grab, 0, away, 0)
    for _ in range(15):
        hold(grab, 1, away, 0)                         # pinch: grabbed
    for p in _segment(grab, dropped, 60):
        hold(p, 1, away, 0)                            # dragged
    for _ in range(10):
        hold(dropped, 1, arc[0], 0)
    for _ in range(15):
        hold(dropped, 1, arc[0], 1)                    # the other hand pinches
    for p in arc:
        hold(dropped, 1, p, 1)                         # and turns it
    for _ in range(15):
        hold(dropped, 1, arc[-1], 0)
    for _ in range(15):
        hold(dropped, 0, arc[-1], 0)                   # both let go: dropped
    # The known answer, from the script alone: the base moves as the grabbing pinch moved,
    # and turns as the other pinch turned about it.
    want = np.eye(4)
    turned = _angle(arc[-1] - dropped) - _angle(arc[0] - dropped)
    c, s = np.cos(turned), np.sin(turned)
    want[:3, :3] = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]) @ start_xr[:3, :3]
    want[:3, 3] = start_xr[:3, 3] + dropped - grab

    run = LiveRun(tmp_path / "out", start)
    page = drive_page(run.url, {}, tmp_path, gestures=rows, displayHz=90, nodraw=True,
                      timeoutMs=300_000, timeout_s=420)
    result = run.finish()
    st = page["status"]
    # the hands never held a link of the robot (a grab is refused while one does)
    assert all(link < 0 for link in load_trajectory(result.session).frame_link.ravel())
    placed = np.array(page["placed"]).reshape(4, 4)
    assert np.abs(placed - want).max() < 1e-5, placed - want
    # hgcli received that pose as the seed, and saved it in the live session
    seed = load_session(result.session).manifest.seed_base2world
    assert np.abs(seed - xr2world() @ want).max() < 1e-5
    assert np.abs(seed - target_world).max() < 1e-5       # where the user meant to put it
    # the registration's answer: the robot where it truly is, and the hologram on it
    reply = st["registration"]
    assert reply["verdict"] == "ok", reply
    snapped = np.array(reply["base2xr"]).reshape(4, 4)
    assert np.linalg.norm((xr2world() @ snapped)[:3, 3] - truth.robot_base2world[:3, 3]) < 0.02
    assert np.abs(np.array(page["snapped"]).reshape(4, 4) - snapped).max() < 1e-6
