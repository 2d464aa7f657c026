"""guide --realtime: paced replay, live streams (file, stdin, UDP), stalls, floods, MCAP."""

from __future__ import annotations

import json
import socket
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from hgcli.cli import app
from hgcli.errors import GuidanceError
from hgcli.guidance.config import GuideConfig
from hgcli.guidance.realtime import RealtimeOptions, check_stream, run_realtime
from hgcli.io.live_mcap import JOINT_STATES, TRAJECTORY, read_live_mcap
from hgcli.robot import load_robot
from hgcli.session.artifacts import load_trajectory

from .beyond_sessions import HOME, times, tool_push, track, write

KR5 = load_robot("kr5_arc")
HEADER = json.dumps({"format": "hgcli-hands", "version": 1, "units": "m", "frame": "rep103"})


def _lines(t_ns: np.ndarray, right: np.ndarray) -> list[str]:
    return [json.dumps({"t_ns": int(t), "right": {"position": [list(map(float, p))] * 26}})
            for t, p in zip(t_ns, right, strict=True)]


@pytest.fixture(scope="module")
def drag_session(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, np.ndarray]:
    t, right = tool_push(KR5, 1.5, [0.0, 0.08, 0.0], still_s=0.3)
    return write(tmp_path_factory.mktemp("rt") / "s", KR5, track(t, right), HOME), right


def test_paced_replay_writes_trajectory_and_a_readable_mcap(drag_session, tmp_path) -> None:  # type: ignore[no-untyped-def]
    session, right = drag_session
    mcap = tmp_path / "live.mcap"
    # A generous watchdog: a loaded CI machine must not make this test about stalls.
    cfg = tmp_path / "c.toml"
    cfg.write_text("[guide]\nwatchdog_s = 0.5\n")
    res = CliRunner().invoke(app, ["guide", str(session), "--realtime", "--mode", "ee",
                                   "--speed", "2", "--mcap", str(mcap), "--json",
                                   "--config", str(cfg)])
    assert res.exit_code == 0, res.output
    report = json.loads(res.output)
    traj = load_trajectory(session)
    assert report["pace"] == 2.0 and report["frames"] == len(right)
    assert len(traj.t_ns) == report["commands"] and np.all(np.diff(traj.t_ns) == 4_000_000)
    msgs = read_live_mcap(mcap)
    assert len(msgs[JOINT_STATES]) == len(msgs[TRAJECTORY]) == len(traj.t_ns)
    last = msgs[JOINT_STATES][-1][1]
    assert np.allclose(last.position, traj.position[-1])  # type: ignore[attr-defined]
    # The tool went where the hand went (8 cm/s for 1.2 s), within the drag's lag.
    moved = KR5.fk(traj.position[-1])[:3, 3] - KR5.fk(HOME)[:3, 3]
    assert moved[1] == pytest.approx(right[-1, 1] - right[0, 1], abs=0.01)
    assert report["frame_latency"]["count"] == len(right)
    assert all(v == 0 for k, v in report["safety"].items() if k.endswith("violations"))


def test_file_stream_with_bad_lines_is_guided_and_counted(drag_session, tmp_path) -> None:  # type: ignore[no-untyped-def]
    session, _ = drag_session
    t, right = tool_push(KR5, 1.0, [0.0, 0.05, 0.0], still_s=0.2)
    lines = _lines(t, right)
    bad = [HEADER, *lines[:20], "{broken", lines[19], lines[5], *lines[20:40], "12,13",
           *lines[40:]]
    path = tmp_path / "hands.jsonl"
    path.write_text("\n".join(bad) + "\n")
    cfg = tmp_path / "c.toml"
    cfg.write_text("[guide]\nwatchdog_s = 0.5\n")
    res = CliRunner().invoke(app, ["guide", str(session), "--stream", str(path), "--json",
                                   "--mode", "ee", "--config", str(cfg), "--speed", "2"])
    assert res.exit_code == 0, res.output
    st = json.loads(res.output)["stream"]
    assert st["malformed"] == 2 and st["duplicate"] == 1 and st["out_of_order"] == 1
    assert st["frames"] == len(lines)
    assert any("not JSON" in w for w in st["warnings"])


def test_stdin_stream_in_the_documented_csv_layout(drag_session) -> None:  # type: ignore[no-untyped-def]
    session, _ = drag_session
    t, right = tool_push(KR5, 0.6, [0.0, 0.05, 0.0], still_s=0.1)
    from hgcli.session.model import HAND_JOINTS

    head = ["# units: m", "# frame: rep103",
            ",".join(["t_ns"] + [f"right_{j}_{f}" for j in HAND_JOINTS for f in "xyz"])]
    rows = [",".join([str(int(tt))] + [f"{v:.6f}" for v in np.tile(p, 26)])
            for tt, p in zip(t, right, strict=True)]
    res = CliRunner().invoke(app, ["guide", str(session), "--stream", "stdin", "--json"],
                             input="\n".join(head + rows) + "\n")
    assert res.stderr.startswith("ready: reading stdin")   # for a bridge to wait on
    st = json.loads(res.stdout)["stream"]
    # Piped in all at once, the lines come faster than any headset: the flood limit
    # passes a burst and then the rate; every line is either a frame or rate limited.
    assert st["malformed"] == 0 and st["frames"] >= 8
    assert (st["frames"] + st["rate_limited"] + st["queue_dropped"] + st["stale"]
            == len(rows))
    # and a run that lost most of its hand says so and fails (the trajectory is kept)
    if st["dropped_share"] > 0.5:
        assert res.exit_code == 1
        assert "the stream dropped" in res.stderr and "rate limited" in res.stderr
    else:
        assert res.exit_code == 0, res.output


def test_stdin_redirected_from_a_file_is_paced_by_its_time_stamps(drag_session,  # type: ignore[no-untyped-def]
                                                                   tmp_path) -> None:
    """``--stream stdin < hands.jsonl``: a regular file, so paced like --stream FILE (a
    pipe would be rate limited to a fraction of its lines)."""
    session, _ = drag_session
    t, right = tool_push(KR5, 0.8, [0.0, 0.05, 0.0], still_s=0.1)
    path = tmp_path / "hands.jsonl"
    path.write_text("\n".join([HEADER, *_lines(t, right)]) + "\n")
    with path.open() as stdin:
        res = run_realtime(session, GuideConfig(watchdog_s=0.5),
                           RealtimeOptions(source="stdin"), stdin=stdin)
    st = res.report["stream"]
    assert st["paced"] and st["rate_limited"] == 0 and st["frames"] == len(t)
    check_stream(res.report)          # nothing dropped: no error


def test_a_stream_that_dropped_most_frames_fails_loudly() -> None:
    report = {"stream": {"frames": 10, "dropped": 90, "dropped_share": 0.9,
                         "rate_limited": 90, "malformed": 0, "out_of_order": 0,
                         "duplicate": 0}}
    with pytest.raises(GuidanceError, match=r"dropped 90 of 100 frames \(90 %, mostly rate "
                                            r"limited\)"):
        check_stream(report)


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_udp_sender_that_stalls_mid_drag_is_stopped_by_the_watchdog(drag_session, tmp_path) -> None:  # type: ignore[no-untyped-def]
    session, _ = drag_session
    port = _free_port()
    mcap = tmp_path / "stall.mcap"
    cfg = GuideConfig(mode="ee", watchdog_s=0.3)
    opts = RealtimeOptions(source=f"udp://127.0.0.1:{port}", mcap=mcap, duration_s=3.0)
    out: dict[str, object] = {}
    ready = threading.Event()

    def run() -> None:
        out["res"] = run_realtime(session, cfg, opts, on_ready=lambda _: ready.set())

    runner = threading.Thread(target=run)
    runner.start()
    assert ready.wait(timeout=60), "the real-time loop did not come up"
    t, right = tool_push(KR5, 0.8, [0.0, 0.15, 0.0], still_s=0.2)  # 15 cm/s, then silence
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        start = time.perf_counter()
        tx.sendto((HEADER + "\n").encode(), ("127.0.0.1", port))
        for k, line in enumerate(_lines(t, right)):
            while time.perf_counter() < start + t[k] * 1e-9:
                time.sleep(0.001)
            tx.sendto(line.encode(), ("127.0.0.1", port))
    time.sleep(0.6)
    growing = read_live_mcap(mcap)  # read while the run still writes it
    runner.join(timeout=30)
    assert growing.get(JOINT_STATES), "the live MCAP is readable while it grows"
    res = out["res"]
    report = res.report  # type: ignore[attr-defined]
    stops = report["watchdog_stops"]
    assert len(stops) == 1
    assert stops[0]["from_last_valid_frame_s"] <= stops[0]["bound_s"]
    traj = res.trajectory  # type: ignore[attr-defined]
    assert "watchdog_stop" in [e.kind for e in traj.events]
    # At rest at the end, and it was moving before the stall.
    assert np.abs(traj.velocity[-1]).max() == 0.0
    assert np.abs(traj.velocity).max() > 0.01
    final = read_live_mcap(mcap)
    assert len(final[JOINT_STATES]) == len(traj.t_ns)


def test_a_flooding_sender_is_rate_limited_and_nothing_breaks(drag_session, tmp_path) -> None:  # type: ignore[no-untyped-def]
    session, _ = drag_session
    port = _free_port()
    cfg = GuideConfig(mode="ee")
    opts = RealtimeOptions(source=f"udp://127.0.0.1:{port}", duration_s=2.0, max_rate_hz=120)
    out: dict[str, object] = {}
    runner = threading.Thread(target=lambda: out.setdefault("res", run_realtime(session, cfg,
                                                                                 opts)))
    runner.start()
    time.sleep(1.0)
    n = 3000
    t = times(n, 3000.0)  # 3 kHz of frames, sent as fast as the socket takes them
    right = np.tile(KR5.fk(HOME)[:3, 3], (n, 1)) + np.linspace(0, 0.02, n)[:, None]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        tx.sendto((HEADER + "\n").encode(), ("127.0.0.1", port))
        for line in _lines(t, right):
            tx.sendto(line.encode(), ("127.0.0.1", port))
    runner.join(timeout=30)
    report = out["res"].report  # type: ignore[attr-defined]
    st = report["stream"]
    assert st["rate_limited"] > 0
    assert st["frames"] <= 8 + 120 * report["wall_s"]
    assert all(v == 0 for k, v in report["safety"].items() if k.endswith("violations"))


@pytest.mark.parametrize(("args", "code", "text"), [
    (["--stream", "udp://nowhere"], 1, "udp://HOST:PORT"),
    (["--mcap", "x.mcap"], 2, "--realtime"),
    (["--realtime", "--mode", "sideways"], 2, "--mode"),
])
def test_bad_realtime_arguments(drag_session, args, code, text) -> None:  # type: ignore[no-untyped-def]
    session, _ = drag_session
    res = CliRunner().invoke(app, ["guide", str(session), *args])
    assert res.exit_code == code, res.output
    assert text in res.output


def test_a_stream_with_a_bad_header_is_one_line(drag_session, tmp_path) -> None:  # type: ignore[no-untyped-def]
    session, _ = drag_session
    path = tmp_path / "bad.csv"
    path.write_text("time,x,y\n1,2,3\n")
    res = CliRunner().invoke(app, ["guide", str(session), "--stream", str(path)])
    assert res.exit_code == 1
    assert "header" in res.output and "Traceback" not in res.output


def test_the_real_time_summary_has_the_offline_keys(drag_session) -> None:  # type: ignore[no-untyped-def]
    from hgcli.guidance.pipeline import guide_session

    session, _ = drag_session
    live = run_realtime(session, GuideConfig(watchdog_s=0.5), RealtimeOptions(speed=2.0))
    off = guide_session(session, GuideConfig(watchdog_s=0.5)).summary
    s = live.trajectory.summary
    for key in ("engaged_share", "duration_s", "timing_s", "events", "watchdog_stops",
                "release_stops", "lead", "frames", "commands", "safety"):
        assert key in s and key in off, key
    assert s["duration_s"] == pytest.approx(off["duration_s"], abs=0.02)
    assert s["engaged_share"] == pytest.approx(off["engaged_share"], abs=0.05)
    assert s["frames_skipped_braking"] == 0
    # speed-limited events are found the same way in both
    assert ("speed_limited" in s["events"]) == ("speed_limited" in off["events"])
