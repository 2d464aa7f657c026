"""``drive`` end to end against ``rsi-sim`` in another process, over loopback.

The simulated controller is the oracle: it records the axes it moved from the AK it took,
at full precision, independently of what hgcli recorded. The machine running these tests may
be loaded: a late answer (one the robot did not take in its cycle) is legitimate there, so
the comparisons are made on the cycles the simulator took, and the share of those is
asserted too.
"""

from __future__ import annotations

import _thread
import math
import signal
import socket
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hgcli.errors import LiveError
from hgcli.live.rsi.drive import DriveOptions, DriveResult, run_drive
from hgcli.live.rsi.endpoint import EndpointOptions
from hgcli.live.rsi.loop import RUN
from hgcli.live.rsi.protocol import build_rob
from hgcli.session.artifacts import load_trajectory

from .conftest import KRL_START, SimProcess, free_port


def drive(session: Path, port: int, **kw: Any) -> DriveResult:
    opts = DriveOptions(endpoint=EndpointOptions(host="127.0.0.1", port=port,
                                                 connect_timeout_s=60.0),
                        priority=10, **kw)
    return run_drive(session, opts, lambda _plan: True)


def record(session: Path) -> dict[str, np.ndarray]:
    with np.load(session / "drive.npz") as npz:
        return {k: npz[k] for k in npz.files}


def taken(sim: dict[str, np.ndarray]) -> dict[int, np.ndarray]:
    """IPOC -> the axes (rad) the simulator moved to with the answer to that packet."""
    answered = np.flatnonzero(sim["answered"][:-1])
    return {int(sim["ipoc"][k]): sim["axes_rad"][k + 1] for k in answered}


def test_drive_reproduces_the_trajectory_on_a_lag_free_robot(
        moving_session: Path, sim: Callable[..., SimProcess]) -> None:
    port = free_port()
    robot = sim(port, "--lag", "0")
    result = drive(moving_session, port)
    out = robot.result()
    assert result.fault is None and result.report["at_rest"], result.report
    assert result.reason == "the trajectory ended"
    traj = load_trajectory(moving_session).position
    rec = record(moving_session)
    # the feed reached the boundary untouched (a command the robot missed is sent again)
    run = np.flatnonzero((rec["phase"] == RUN) & ~rec["resent"])
    played = rec["command"][run[-len(traj):]]
    assert np.array_equal(played, traj)
    reached = taken(out)
    hits = [(reached[int(ipoc)], q) for ipoc, q in zip(rec["ipoc"][run[-len(traj):]], traj,
                                                         strict=True) if int(ipoc) in reached]
    assert len(hits) >= 0.9 * len(traj)               # loaded machine: a few may be late
    err = max(float(np.max(np.abs(a - q))) for a, q in hits)
    assert err <= 1e-6
    # The robot rests where the trajectory ends, and every AK stayed in the ±90 deg window.
    assert float(np.max(np.abs(out["axes_rad"][-1] - traj[-1]))) <= 1e-6
    assert float(np.max(np.abs(out["ak_deg"]))) < 90.0


def test_late_answers_hold_the_robot_and_are_sent_again(
        moving_session: Path, sim: Callable[..., SimProcess]) -> None:
    """One answer in ten arrives after its cycle: the robot holds the AK before it, then
    gets the command it missed. The AK in force, cycle by cycle in the simulator's own record,
    never steps further than the trajectory does, and the whole trajectory is played."""
    port = free_port()
    robot = sim(port, "--late", "0.1", "--timeout", "300", "--seed", "5")
    result = drive(moving_session, port)
    out = robot.result()
    assert result.fault is None and result.report["at_rest"], result.report
    answered = np.flatnonzero(out["answered"])
    late = int(np.count_nonzero(~out["answered"][answered[0]:answered[-1]]))
    assert late > 20 and abs(result.report["resent"] - late) <= 1
    traj = load_trajectory(moving_session).position
    in_force = KRL_START + np.radians(out["ak_deg"])
    biggest = np.abs(np.diff(traj, axis=0)).max(axis=0)
    assert np.all(np.abs(np.diff(in_force, axis=0)) <= biggest + 1e-6)   # AK has 4 decimals
    rec = record(moving_session)
    run = np.flatnonzero((rec["phase"] == RUN) & ~rec["resent"])
    assert np.array_equal(rec["command"][run[-len(traj):]], traj)
    assert float(np.max(np.abs(out["axes_rad"][-1] - traj[-1]))) <= 1e-6


def test_stuck_axis_is_caught_within_three_cycles(moving_session: Path,
                                                  sim: Callable[..., SimProcess]) -> None:
    port = free_port()
    robot = sim(port, "--stuck-axis", "3", "--stuck-at", "0")
    result = drive(moving_session, port)
    robot.result()
    assert result.fault is not None and result.fault.check == "stuck_axis"
    assert result.fault.axis == "joint_a3" and result.report["at_rest"]
    rec = record(moving_session)
    step = np.abs(np.diff(rec["command"][:, 2]))
    # The robot's answer to packet k moves the axes it reports in packet k + 1: the first
    # command the robot should have followed is at cycle first + 1.
    first = int(np.argmax(step > 5e-5)) + 1
    event = next(e for e in result.report["events"] if e["kind"] == "stuck_axis")
    assert 0 < event["cycle"] - first <= 3


def test_a_noisy_link_is_counted_and_the_run_completes(moving_session: Path,
                                                       sim: Callable[..., SimProcess]) -> None:
    """Jitter, dropped and duplicated packets, an IPOC jump, an empty first frame and a
    second sender: each counted; the trajectory completes within every limit."""
    port = free_port()
    robot = sim(port, "--jitter-ms", "0.5", "--drop", "0.01", "--duplicate", "0.05",
                "--ipoc-jump-at", "40", "--empty-first", "--seed", "3")
    stop = threading.Event()

    def intruder() -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            packet = build_rob(np.degrees(KRL_START + 0.3).tolist(),
                               np.degrees(KRL_START).tolist(), 0, 5)
            while not stop.wait(0.05):
                s.sendto(packet, ("127.0.0.1", port))
                s.sendto(b"<Rob" + b" " * 65000, ("127.0.0.1", port))

    other = threading.Thread(target=intruder, daemon=True)

    def confirm(_plan: object) -> bool:
        other.start()               # once the robot is connected: a second sender
        return True

    opts = DriveOptions(endpoint=EndpointOptions(host="127.0.0.1", port=port), priority=10)
    try:
        result = run_drive(moving_session, opts, confirm)
    finally:
        stop.set()
        if other.is_alive():
            other.join()
    out = robot.result()
    link = result.report["link"]
    assert result.fault is None and result.report["at_rest"], result.report
    assert link["duplicate"] > 0 and link["ipoc_jumps"] == 1 and link["foreign"] > 0
    assert link["empty"] == 1
    traj = load_trajectory(moving_session).position
    assert float(np.max(np.abs(out["axes_rad"][-1] - traj[-1]))) <= 1e-6
    window = np.abs(out["ak_deg"]).max()
    assert window < 90.0


def test_late_answer_timeout_ends_the_link(moving_session: Path,
                                           sim: Callable[..., SimProcess]) -> None:
    """The robot shuts RSI down after its Timeout (3 here, half the packets dropped): drive
    says the link was lost, naming the phase."""
    port = free_port()
    robot = sim(port, "--timeout", "3", "--drop", "0.5", "--seed", "1")
    result = drive(moving_session, port)
    out = robot.result()
    assert "RSI timeout" in str(out["reason"])
    assert result.fault is not None and result.fault.check == "link_lost"
    assert "RSI stopped on the robot" in result.fault.message


def test_a_trajectory_past_the_correction_window_never_moves(
        moving_session: Path, sim: Callable[..., SimProcess]) -> None:
    port = free_port()
    robot = sim(port, "--duration", "20")
    with pytest.raises(LiveError, match="nothing moved"):
        drive(moving_session, port, corr_limits_deg=(5.0,))
    robot.kill()


def test_ctrl_c_brakes_to_rest(moving_session: Path, sim: Callable[..., SimProcess]) -> None:
    # A test worker may ignore SIGINT; a user's shell does not.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        _ctrl_c_run(moving_session, sim)
    finally:
        signal.signal(signal.SIGINT, previous)


def _ctrl_c_run(moving_session: Path, sim: Callable[..., SimProcess]) -> None:
    port = free_port()
    robot = sim(port)

    def confirm(_plan: object) -> bool:
        threading.Timer(0.6, _thread.interrupt_main).start()
        return True

    opts = DriveOptions(endpoint=EndpointOptions(host="127.0.0.1", port=port), priority=10)
    result = run_drive(moving_session, opts, confirm)
    out = robot.result()
    assert result.reason == "interrupted (Ctrl-C)" and result.report["at_rest"]
    rec = record(moving_session)
    step = np.diff(rec["command"], axis=0)
    assert np.all(np.abs(step[-5:]) < 1e-12)
    assert float(np.max(np.abs(step))) < math.radians(1.0)    # no jump anywhere
    assert float(np.max(np.abs(np.diff(out["axes_rad"][-20:], axis=0)))) < 1e-9
