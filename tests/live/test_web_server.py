"""`hgcli live`'s server against a WebSocket client of our own making (aiohttp's): bad
input, a flooding page, a second page, a dropped and resumed link."""

from __future__ import annotations

import asyncio
import json
import struct
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import aiohttp
import numpy as np
import pytest

from hgcli.guidance.config import GuideConfig
from hgcli.live.web.protocol import HEADER, MAX_FRAME_BYTES, WEBXR_JOINTS, encode_frame
from hgcli.session.artifacts import load_trajectory

from .captures import hand_joints_xr, start_session
from .harness import LiveRun

HEAD = [0.0, 1.6, 0.0, 0.0, 0.0, 0.0, 1.0]
HELLO = json.dumps({"type": "hello", "joints": list(WEBXR_JOINTS)})


async def _send(url: str, messages: list[Any], *, pace_s: float = 0.0,
                hello: str = HELLO) -> list[dict[str, Any]]:
    """Connect, say hello, send the messages (bytes or text), return what came back."""
    got: list[dict[str, Any]] = []
    async with aiohttp.ClientSession() as cs, cs.ws_connect(url + "ws") as ws:
        got.append(await ws.receive_json())
        await ws.send_str(hello)
        for m in messages:
            await (ws.send_bytes(m) if isinstance(m, bytes) else ws.send_str(m))
            if pace_s:
                await asyncio.sleep(pace_s)
        end = time.perf_counter() + 0.3
        while time.perf_counter() < end:
            try:
                msg = await asyncio.wait_for(ws.receive(), 0.1)
            except TimeoutError:
                continue
            if msg.type == aiohttp.WSMsgType.TEXT:
                got.append(json.loads(msg.data))
    return got


def _frames(t_ns: np.ndarray, right: np.ndarray, seed: int = 3, first_seq: int = 0
            ) -> list[bytes]:
    rng = np.random.default_rng(seed)
    return [encode_frame(first_seq + k, t * 1e-6, HEAD, {1: hand_joints_xr(p, rng)})
            for k, (t, p) in enumerate(zip(t_ns, right, strict=True))]


@pytest.fixture(scope="module")
def start(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, np.ndarray, np.ndarray]:
    return start_session(tmp_path_factory.mktemp("srv") / "start")


def test_bad_frames_are_counted_and_dropped_and_move_nothing(start, tmp_path) -> None:  # type: ignore[no-untyped-def]
    session, t, right = start
    good = _frames(t[:3], right[:3])            # the hand rests on the tool: no motion
    moving = _frames(t[40:], right[40:], first_seq=40)   # would push it, if accepted
    nan = bytearray(moving[0])
    struct.pack_into("<f", nan, HEADER.size + 4 * 10, float("nan"))
    wrong_count = bytearray(moving[1])
    struct.pack_into("<H", wrong_count, 2, 26)
    not_unit = bytearray(moving[2])
    struct.pack_into("<f", not_unit, HEADER.size + 4 * (7 + 6), 3.0)
    bad = [b"\x01\x02", bytes(MAX_FRAME_BYTES + 1), bytes(nan), bytes(wrong_count),
           bytes(not_unit), "{not json", json.dumps({"type": "nonsense"})]
    stale = [good[0], good[2]]                  # a repeat and an earlier time
    run = LiveRun(tmp_path / "out", session, replace(GuideConfig(), watchdog_s=2.0))
    asyncio.run(_send(run.url, [*good, *bad, *stale]))
    # A page whose joint list is not the WebXR set: every frame of it is dropped.
    asyncio.run(_send(run.url, moving[3:10], hello=json.dumps(
        {"type": "hello", "joints": [*WEBXR_JOINTS[:-1], "wrist"]})))
    result = run.finish()
    st = result.report["stream"]
    assert st["frames"] == 3 and result.report["frames"] == 3
    assert (st["malformed"], st["oversized"], st["not_finite"]) == (3, 1, 1)
    assert (st["duplicate"], st["out_of_order"], st["bad_joint_order"]) == (1, 1, 7)
    assert st["bad_text_messages"] == 2
    traj = load_trajectory(result.session)
    assert np.abs(traj.position - traj.position[0]).max() < 1e-9


def test_a_flooding_page_is_rate_limited(start, tmp_path) -> None:  # type: ignore[no-untyped-def]
    session, t, right = start
    n = 1500
    times = t[0] + np.arange(n, dtype=np.int64) * 1_000_000      # 1 kHz of frame times
    frames = _frames(times, np.repeat(right[:1], n, axis=0))
    run = LiveRun(tmp_path / "out", session)
    began = time.perf_counter()
    asyncio.run(_send(run.url, frames))
    elapsed = time.perf_counter() - began
    result = run.finish()
    st = result.report["stream"]
    assert st["rate_limited"] > 0
    assert st["frames"] + st["rate_limited"] == st["messages"] <= n
    # What got through is what the buckets allow: on the frames' own clock, 8 frames of
    # burst plus 240 Hz over the 1.5 s the frame times span; on arrival, 240 plus 240 Hz
    # over the sending time.
    span_s = (times[-1] - times[0]) * 1e-9
    assert st["frames"] <= min(8 + 240 * span_s, 240 + 240 * elapsed) + 1
    assert st["frames"] >= 8 + 240 * span_s * 0.5


def test_a_second_page_is_a_viewer_and_never_a_source(start, tmp_path) -> None:  # type: ignore[no-untyped-def]
    session, t, right = start
    run = LiveRun(tmp_path / "out", session, replace(GuideConfig(), watchdog_s=2.0))

    async def both() -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
        first = _frames(t, right)
        second = _frames(t + 10**9, right[::-1], seed=9)   # a different, later path
        async with aiohttp.ClientSession() as cs, cs.ws_connect(run.url + "ws") as a:
            hello_a = await a.receive_json()
            await a.send_str(HELLO)
            b_task = asyncio.create_task(_send(run.url, second, pace_s=0.005))
            for m in first:
                await a.send_bytes(m)
                await asyncio.sleep(0.01)
            got_b = await b_task
        return [hello_a], got_b

    got_a, got_b = asyncio.run(both())
    result = run.finish()
    assert got_a[0]["role"] == "driver" and got_b[0]["role"] == "viewer"
    assert any(m["type"] == "command" for m in got_b[1:])    # the viewer sees the robot
    st = result.report["stream"]
    assert st["frames"] == len(t) and st["refused_messages"] == len(t) + 1
    assert st["connections"] == 2


def test_a_dropped_link_stops_the_robot_and_a_reconnect_resumes(start, tmp_path) -> None:  # type: ignore[no-untyped-def]
    session, t, right = start
    run = LiveRun(tmp_path / "out", session, replace(GuideConfig(), watchdog_s=0.15))
    half = len(t) // 2
    frames = _frames(t, right)
    asyncio.run(_send(run.url, frames[:half], pace_s=1 / 60))   # drags, then the link drops
    time.sleep(1.0)
    # The page reconnects; the hand is tracked again where it is now and keeps pushing.
    later = t[half:] + 10**9
    asyncio.run(_send(run.url, _frames(later, right[half:], first_seq=half), pace_s=1 / 60))
    result = run.finish()
    traj = load_trajectory(result.session)
    kinds = [(e.kind, e.t_ns) for e in traj.events]
    stop_t = next(tt for k, tt in kinds if k == "watchdog_stop")
    assert t[half - 1] < stop_t < later[0]                # stopped while the link was down
    assert any(k == "engage" and tt >= later[0] for k, tt in kinds)     # resumed
    stop = result.report["watchdog_stops"][0]
    assert stop["from_last_valid_frame_s"] <= stop["bound_s"]
    moved_after = np.abs(traj.frame_target[-1] - traj.frame_target[half]).max()
    assert moved_after > 0.01
    assert result.report["stream"]["connections"] == 2


def test_the_starting_session_is_loaded_once(start, tmp_path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    # `hgcli live` checks the session before it serves the page and guides from what it
    # checked: the guidance does not read it a second time.
    from hgcli.session import store

    session, t, right = start
    loaded: list[Path] = []
    real = store.load_session

    def counting(path: Path | str, *args: Any, **kwargs: Any) -> Any:
        loaded.append(Path(path))
        return real(path, *args, **kwargs)

    monkeypatch.setattr(store, "load_session", counting)
    run = LiveRun(tmp_path / "out", session, replace(GuideConfig(), watchdog_s=2.0))
    asyncio.run(_send(run.url, _frames(t[:5], right[:5])))
    result = run.finish()
    assert result.report["frames"] == 5
    assert [p.resolve() for p in loaded] == [session.resolve()]


def test_a_page_can_take_its_commands_on_a_second_socket(start, tmp_path) -> None:  # type: ignore[no-untyped-def]
    # The page sends frames on one socket (its hello asks for no commands) and takes the
    # commands on another, which asks to be a viewer: every command reaches the second,
    # none the first, and the second is never a source.
    session, t, right = start
    run = LiveRun(tmp_path / "out", session, replace(GuideConfig(), watchdog_s=2.0))
    quiet = json.dumps({"type": "hello", "joints": list(WEBXR_JOINTS), "commands": False})

    async def two_sockets() -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
        got: dict[str, list[dict[str, Any]]] = {"frames": [], "commands": []}

        async def read(ws: Any, into: list[dict[str, Any]]) -> None:
            async for msg in ws:
                if msg.type == aiohttp.WSMsgType.TEXT:
                    into.append(json.loads(msg.data))

        # the commands' socket first (as after both dropped): asking to view, it never
        # takes the driver's role from the frame socket
        async with (aiohttp.ClientSession() as cs,
                    cs.ws_connect(run.url + "ws?role=viewer") as down,
                    cs.ws_connect(run.url + "ws") as up):
            got["frames"].append(await up.receive_json())
            await up.send_str(quiet)
            readers = [asyncio.create_task(read(up, got["frames"])),
                       asyncio.create_task(read(down, got["commands"]))]
            for m in _frames(t, right):
                await up.send_bytes(m)
                await asyncio.sleep(0.01)
            await asyncio.sleep(0.3)
            for r in readers:
                r.cancel()
        return got["frames"], got["commands"]

    up, down = asyncio.run(two_sockets())
    result = run.finish()
    assert up[0]["role"] == "driver" and down[0]["role"] == "viewer"
    assert not [m for m in up if m["type"] == "command"]
    seqs = {m["seq"] for m in down if m["type"] == "command"}
    # the frames the hand engaged on got their own commands (but for one now and then that
    # a newer frame overtook within a cycle of a loaded machine)
    engaged = {line for line, link in zip(range(len(t)), load_trajectory(
        result.session).frame_link.max(axis=1), strict=True) if link >= 0}
    assert len(engaged & seqs) >= 0.8 * len(engaged) > 0
    st = result.report["stream"]
    assert st["frames"] == len(t) and st["refused_messages"] == 0
