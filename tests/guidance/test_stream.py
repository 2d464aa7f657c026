"""The live hand stream: both line formats, and everything a bad sender does."""

from __future__ import annotations

import json
import socket
import time
from pathlib import Path

import numpy as np
import pytest

from hgcli.errors import GuidanceError
from hgcli.frames import convert_positions
from hgcli.guidance.stream import StreamParser, iter_frames
from hgcli.guidance.stream_input import END, LineSource, parse_udp
from hgcli.session.model import HAND_JOINTS

JOINTS = list(HAND_JOINTS)


def csv_header(frame: str = "rep103", units: str = "m") -> list[str]:
    cols = ["t_s"] + [f"right_{j}_{f}" for j in JOINTS for f in ("x", "y", "z")]
    return [f"# units: {units}", f"# frame: {frame}", ",".join(cols)]


def csv_row(t: float, p: np.ndarray | None) -> str:
    if p is None:
        return ",".join([f"{t:.6f}", *[""] * (3 * len(JOINTS))])
    return ",".join([f"{t:.6f}", *[f"{v:.6f}" for v in np.tile(p, len(JOINTS))]])


def json_frame(t_ns: int, p: np.ndarray | None, **extra: object) -> str:
    obj: dict[str, object] = {"t_ns": t_ns, **extra}
    if p is not None:
        obj["right"] = {"position": [list(map(float, p))] * 26}
    return json.dumps(obj)


def test_csv_stream_matches_the_documented_layout_and_converts_frames() -> None:
    lines = [*csv_header("yup_rh", "mm"), csv_row(0.0, np.array([100.0, 200.0, -300.0])),
             csv_row(0.016, None)]
    parser = StreamParser(max_rate_hz=0)
    frames = list(iter_frames(parser, iter(lines)))
    assert len(frames) == 2
    expected = convert_positions([100.0, 200.0, -300.0], "yup_rh", 0.001)
    assert np.allclose(frames[0].position[1, 0], expected, atol=1e-6)
    assert np.allclose(expected, [0.3, -0.1, 0.2])  # headset -z forward is REP-103 +x
    assert frames[0].flags[1, 0] == 0xA and frames[0].flags[0, 0] == 0
    assert np.all(np.isnan(frames[1].position[1]))
    assert frames[1].t_ns == 16_000_000


def test_json_lines_with_header_and_webxr_joint_set() -> None:
    header = json.dumps({"format": "hgcli-hands", "version": 1, "units": "cm",
                         "frame": "rep103"})
    pts = [[float(k), 0.0, 100.0] for k in range(25)]  # 25 WebXR joints, no palm
    frame = json.dumps({"t_s": 0.5, "left": {"position": pts}})
    parser = StreamParser(max_rate_hz=0)
    (f,) = list(iter_frames(parser, iter([header, frame])))
    assert f.t_ns == 500_000_000
    assert np.allclose(f.position[0, 1:, 0], np.arange(25) / 100.0)
    # The palm is derived between the middle metacarpal (joint 11) and proximal (12).
    assert np.allclose(f.position[0, 0], [0.105, 0.0, 1.0])  # WebXR 10 and 11
    assert np.all(np.isnan(f.position[1]))


def test_malformed_lines_are_counted_and_skipped() -> None:
    p = np.array([0.5, 0.0, 1.0])
    lines = [
        *csv_header(),
        csv_row(0.00, p),
        "0.01,1,2",                              # too few values
        csv_row(0.02, p).replace("0.5", "abc", 1),  # not a number
        "",                                      # blank: ignored, not malformed
        csv_row(0.03, p),
    ]
    parser = StreamParser(max_rate_hz=0)
    frames = list(iter_frames(parser, iter(lines)))
    assert [f.t_ns for f in frames] == [0, 30_000_000]
    assert parser.stats.malformed == 2
    assert any("line 5" in w for w in parser.stats.warnings)
    bad_json = ["{not json", json.dumps([1, 2]), json.dumps({"t_ns": 1, "right": {"position":
                                                                                 [[1, 2]]}}),
                json.dumps({"right": None}), json_frame(5, p)]
    parser = StreamParser(max_rate_hz=0)
    frames = list(iter_frames(parser, iter(bad_json)))
    assert [f.t_ns for f in frames] == [5] and parser.stats.malformed == 4


def test_out_of_order_and_duplicate_times_are_dropped_and_counted() -> None:
    p = np.array([0.5, 0.0, 1.0])
    times = [0, 10, 10, 5, 20, 20, 30]
    parser = StreamParser(max_rate_hz=0)
    frames = list(iter_frames(parser, (json_frame(t, p) for t in times)))
    assert [f.t_ns for f in frames] == [0, 10, 20, 30]
    assert parser.stats.duplicate == 2 and parser.stats.out_of_order == 1


def test_a_flood_is_rate_limited_by_arrival_time() -> None:
    p = np.array([0.5, 0.0, 1.0])
    parser = StreamParser(max_rate_hz=100.0, burst=5)
    # 1000 frames arriving within 0.1 s of our clock: at most burst + 100 Hz x 0.1 s pass.
    got = [parser.feed(json_frame(k, p), arrival_ns=k * 100_000) for k in range(1000)]
    passed = sum(g is not None for g in got)
    assert 5 + 9 <= passed <= 5 + 11
    assert parser.stats.rate_limited == 1000 - passed
    # At the nominal rate nothing is dropped.
    parser = StreamParser(max_rate_hz=100.0, burst=5)
    got = [parser.feed(json_frame(k, p), arrival_ns=k * 16_666_667) for k in range(100)]
    assert all(g is not None for g in got)


def test_a_bad_csv_header_is_one_clear_error() -> None:
    with pytest.raises(GuidanceError, match="time"):
        StreamParser().feed("x,y,z")
    with pytest.raises(GuidanceError, match="right_bogus_q"):
        StreamParser().feed("t_s,right_bogus_q")


def test_udp_source_on_loopback_receives_lines() -> None:
    src = LineSource("udp://127.0.0.1:0").start()
    assert src.address is not None
    p = np.array([0.5, 0.0, 1.0])
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        tx.sendto((json_frame(1, p) + "\n" + json_frame(2, p)).encode(), src.address)
        tx.sendto(b"garbage\n", src.address)
        deadline = time.monotonic() + 5.0
        got: list[str] = []
        while len(got) < 3 and time.monotonic() < deadline:
            try:
                got.append(src.lines.get(timeout=0.1)[1])
            except Exception:  # queue.Empty
                continue
    src.stop()
    parser = StreamParser(max_rate_hz=0)
    frames = list(iter_frames(parser, iter(got)))
    assert [f.t_ns for f in frames] == [1, 2] and parser.stats.malformed == 1


def test_file_source_ends_with_the_end_marker(tmp_path: Path) -> None:
    path = tmp_path / "s.jsonl"
    path.write_text(json_frame(1, np.zeros(3)) + "\n")
    src = LineSource(str(path)).start()
    first = src.lines.get(timeout=5)
    assert first[1].startswith("{")
    assert src.lines.get(timeout=5) == END


@pytest.mark.parametrize("spec", ["udp://127.0.0.1", "udp://:x", "udp://h:70000"])
def test_bad_udp_specs(spec: str) -> None:
    with pytest.raises(GuidanceError, match="udp://HOST:PORT"):
        parse_udp(spec)
