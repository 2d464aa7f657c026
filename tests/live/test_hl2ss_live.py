"""--stream hl2ss://HOST:PORT against a replay server in another process serving a
recording written in hl2ss's layout."""

from __future__ import annotations

import json
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from hgcli.cli import app
from hgcli.errors import GuidanceError
from hgcli.frames import axes_to_rep103
from hgcli.live.hl2ss import parse_spec
from hgcli.session.artifacts import load_trajectory
from hgcli.session.formats import hl2ss as recorded
from hgcli.session.formats.base import ReadOptions

from .captures import KR5, WORLD2XR, start_session

REPLAY = Path(__file__).with_name("hl2ss_replay.py")


def write_recording(path: Path, t_ns: np.ndarray, right_world: np.ndarray) -> Path:
    """A spatial-input recording: head valid, the right hand's 26 joints around the palm
    path (the palm itself on it), in the app's frame (+y up)."""
    rng = np.random.default_rng(5)
    packets = np.zeros(len(t_ns), recorded.PACKET_DTYPE)
    packets["timestamp"] = t_ns // 100
    packets["size"] = recorded.PAYLOAD_SIZE
    p = packets["payload"]
    p["valid"] = recorded.HEAD_VALID | recorded.RIGHT_VALID
    p["head_position"] = [0.0, 1.6, 0.3]
    p["head_forward"] = [0.0, 0.0, -1.0]
    p["head_up"] = [0.0, 1.0, 0.0]
    offsets = rng.normal(scale=0.03, size=(26, 3))
    offsets[0] = 0.0
    joints = p["hands"][:, 1]
    joints["position"] = (right_world[:, None, :] + offsets) @ WORLD2XR.T
    joints["orientation"] = [0.0, 0.0, 0.0, 1.0]
    joints["radius"] = 0.01
    header = struct.pack("<8sHI", b"HL2SSV23", recorded.SPATIAL_INPUT_PORT, 0)
    path.write_bytes(header + packets.tobytes())
    return path


def test_hl2ss_stream_drives_the_robot_with_every_packet(tmp_path) -> None:  # type: ignore[no-untyped-def]
    session, t, right = start_session(tmp_path / "s")
    rec = write_recording(tmp_path / "si.bin", t, right)
    server = subprocess.Popen([sys.executable, str(REPLAY), str(rec)],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert server.stdout is not None
        port = int(server.stdout.readline())
        cfg = tmp_path / "c.toml"
        cfg.write_text("[guide]\nwatchdog_s = 2.0\n")
        res = CliRunner().invoke(app, ["guide", str(session), "--stream",
                                       f"hl2ss://127.0.0.1:{port}", "--idle-timeout", "1",
                                       "--config", str(cfg), "--json"])
    finally:
        server.wait(30)
    assert res.exit_code == 0, res.output
    report = json.loads(res.output[res.output.index("{"):])
    assert report["stream"]["packets"] == len(t) == report["frames"]
    assert report["stream"]["malformed"] == 0
    traj = load_trajectory(session)
    # What the guidance saw is what the importer reads from the same file.
    got = recorded.read(rec, ReadOptions()).hands.position[:, 1, 0] @ axes_to_rep103("yup_rh").T
    assert np.abs(got - right).max() < 1e-5
    moved = KR5.fk(traj.position[-1])[:3, 3] - KR5.fk(traj.position[0])[:3, 3]
    assert moved[1] == pytest.approx(right[-1, 1] - right[0, 1], abs=0.01)


def test_hl2ss_spec_errors() -> None:
    assert parse_spec("hl2ss://10.0.0.2") == ("10.0.0.2", 3812)
    assert parse_spec("hl2ss://h:4000") == ("h", 4000)
    with pytest.raises(GuidanceError):
        parse_spec("hl2ss://h:notaport")
