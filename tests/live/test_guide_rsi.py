"""``guide --realtime --rsi``: a shipped session replayed, guided on rsi-sim's clock."""

from __future__ import annotations

import shutil
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from hgcli.guidance.config import GuideConfig
from hgcli.guidance.realtime import RealtimeOptions, run_realtime
from hgcli.guidance.speed import max_point_speeds
from hgcli.guidance.zones import build_zones
from hgcli.live.rsi.drive import DriveOptions
from hgcli.live.rsi.endpoint import EndpointOptions
from hgcli.live.rsi.guide_link import RsiClock
from hgcli.robot.model import RobotModel
from hgcli.session.artifacts import load_ground_truth
from hgcli.session.drive_record import load_drive_record
from hgcli.session.store import load_manifest

from .conftest import SHIPPED, SimProcess, free_port


def test_guidance_follows_a_shipped_session_within_limits(
        tmp_path: Path, kr5: RobotModel, sim: Callable[..., SimProcess]) -> None:
    session = tmp_path / "s"
    shutil.copytree(SHIPPED, session)
    gt = load_ground_truth(session)
    assert gt is not None
    seed = np.asarray(load_manifest(session).joints_at_seed)
    # The robot stands 2 degrees off the seed on A1: guidance starts where it is.
    start = np.degrees(seed) + np.array([2.0, 0, 0, 0, 0, 0])
    port = free_port()
    # A loaded test machine answers late now and then; the check here is the limits, so
    # the simulated robot tolerates that and ends 2 s after the guidance does.
    robot = sim(port, "--start", ",".join(f"{v:.6f}" for v in start), "--connect-timeout",
                "300", "--timeout", "100000", "--duration", "14")
    link = DriveOptions(endpoint=EndpointOptions(host="127.0.0.1", port=port), priority=10)

    def make_clock(model: Any, zones: Any) -> RsiClock:
        return RsiClock(model, zones, link, record_dir=session)

    live = run_realtime(session, GuideConfig(), RealtimeOptions(duration_s=12.0, priority=10),
                        base2world=gt.robot_base2world, make_clock=make_clock)
    out = robot.result()
    rsi = live.report["rsi"]
    assert rsi["fault"] is None and rsi["at_rest"], rsi
    traj = live.trajectory.position
    assert float(np.max(np.abs(traj[0] - np.radians(start)))) < 1e-3   # from the robot's pose
    moved = np.degrees(np.ptp(traj, axis=0)).max()
    assert moved > 2.0                                   # the hands did push the robot
    # the AK in force at every cycle: a late answer leaves the one before, never a double step
    commanded = np.radians(start + out["ak_deg"])
    step = np.diff(commanded, axis=0)
    assert np.all(commanded >= kr5.lower) and np.all(commanded <= kr5.upper)
    assert np.all(np.abs(step) <= kr5.max_velocity * 0.004 * (1 + 1e-6))
    zones = build_zones(kr5, 0.04)
    speeds = max_point_speeds(np.ascontiguousarray(commanded[1:]), step / 0.004,
                              kr5.segment_origins.copy(), kr5.axes.copy(),
                              kr5.is_prismatic.copy(), zones.check_points, zones.check_segment)
    assert float(speeds.max()) <= 0.25 * (1 + 1e-6)
    # the run is recorded in the session as drive's is: what the robot reported, by IPOC
    # (its packets carry 4 decimals of a degree), and what was sent
    record = load_drive_record(session)
    assert record is not None and record.source == "guide"
    assert rsi["record"] == str(session / "drive.toml")
    sent = {int(i): q for i, q, s in zip(out["ipoc"], out["axes_rad"], out["sent"],
                                         strict=True) if s}
    got = np.array([sent[int(i)] for i in record.ipoc])
    assert np.max(np.abs(got - record.measured)) <= np.radians(0.5e-4) + 1e-12
    assert np.array_equal(record.command[record.trajectory_cycle], traj[0])
    assert len(record) == rsi["cycles"]


def test_guidance_stays_inside_a_narrow_correction_window(
        tmp_path: Path, kr5: RobotModel, sim: Callable[..., SimProcess]) -> None:
    """The hands push A1 further than the robot's declared AXISCORR window (±1 deg here)
    allows: the guidance plans inside the window and stops at its edge, without tripping
    the boundary; the simulated robot's AK in force stays within it."""
    session = tmp_path / "s"
    shutil.copytree(SHIPPED, session)
    gt = load_ground_truth(session)
    assert gt is not None
    start = np.degrees(np.asarray(load_manifest(session).joints_at_seed))
    port = free_port()
    robot = sim(port, "--start", ",".join(f"{v:.6f}" for v in start), "--connect-timeout",
                "300", "--timeout", "100000", "--duration", "14", "--corr-limits", "1.5")
    link = DriveOptions(endpoint=EndpointOptions(host="127.0.0.1", port=port), priority=10,
                        corr_limits_deg=(1.0,))

    def make_clock(model: Any, zones: Any) -> RsiClock:
        return RsiClock(model, zones, link)

    live = run_realtime(session, GuideConfig(), RealtimeOptions(duration_s=12.0, priority=10),
                        base2world=gt.robot_base2world, make_clock=make_clock)
    out = robot.result()
    rsi = live.report["rsi"]
    assert rsi["fault"] is None and rsi["at_rest"], rsi
    assert not any(e["kind"] == "position" for e in rsi["events"]), rsi["events"]
    ak = out["ak_deg"]
    assert float(np.abs(ak).max()) <= 1.0 + 1e-3                 # AK has 4 decimals
    assert float(np.abs(ak[:, 0]).max()) >= 0.9                  # pushed to the edge


def _children(pid: int) -> set[int]:
    found: set[int] = set()
    for task in Path(f"/proc/{pid}/task").iterdir():
        text = (task / "children").read_text().split()
        found.update(int(t) for t in text)
    return found


def test_a_killed_guidance_process_still_ends_in_a_braked_stop(
        tmp_path: Path, kr5: RobotModel, sim: Callable[..., SimProcess]) -> None:
    """SIGKILL of ``hgcli guide --realtime --rsi`` while the hands push the robot: the
    answering process sees the guidance gone, brakes to rest answering every packet, and
    ends; nothing of hgcli outlives it."""
    session = tmp_path / "s"
    shutil.copytree(SHIPPED, session)
    start = np.degrees(np.asarray(load_manifest(session).joints_at_seed))
    port = free_port()
    robot = sim(port, "--start", ",".join(f"{v:.6f}" for v in start), "--connect-timeout",
                "300", "--timeout", "250")
    guide = subprocess.Popen(
        [sys.executable, "-m", "hgcli", "guide", str(session), "--realtime", "--rsi",
         f"127.0.0.1:{port}", "--base-pose", "0,0,0,0", "--priority", "10"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        assert guide.stderr is not None
        line = guide.stderr.readline()       # once the robot is connected and the replay runs
        assert line.startswith("ready:"), line + guide.stderr.read()
        answering = {c for c in _children(guide.pid)
                     if b"multiprocessing" in Path(f"/proc/{c}/cmdline").read_bytes()}
        assert answering, "no answering process"
        time.sleep(10.5)                     # the hands push A1 from 10.1 to 11.3 s
        guide.kill()
        guide.wait()
        out = robot.result(timeout=120)
    finally:
        if guide.poll() is None:
            guide.kill()
    for pid in answering:                    # the answering process ended by itself
        end = time.monotonic() + 10
        while Path(f"/proc/{pid}").exists() and time.monotonic() < end:
            status = Path(f"/proc/{pid}/status").read_text() if Path(f"/proc/{pid}").exists() \
                else ""
            if "zombie" in status:
                break
            time.sleep(0.05)
        assert not Path(f"/proc/{pid}").exists() or "zombie" in Path(
            f"/proc/{pid}/status").read_text()
    answered = np.flatnonzero(out["answered"])
    in_force = np.radians(start + out["ak_deg"][:answered[-1] + 1])
    step = np.diff(in_force, axis=0)
    moving = np.abs(step).max(axis=1) > 1e-6
    assert moving.sum() > 100                # it moved under the hands, then...
    assert np.all(np.abs(step) <= kr5.max_velocity * 0.004 * (1 + 1e-6) + 1e-6)
    assert not moving[-20:].any()            # ... came to rest before the answers ended
    # A brake, not a silence: the steps shrink to nothing (a robot left at speed would
    # hold its last AK at once, its last step as large as the ones before).
    last = int(np.flatnonzero(moving)[-1])
    speeds = np.abs(step[last - 30:last + 1]).max(axis=1)
    assert speeds.max() > 1e-4 and speeds[-1] < 0.25 * speeds.max()


BOUNDS = {"position", "velocity", "acceleration", "cartesian_speed"}


def _held_up_run(tmp_path: Path, sim: Callable[..., SimProcess],
                 stall_s: float) -> tuple[dict[str, Any], dict[str, Any]]:
    """The shipped session guided on rsi-sim's clock, the guidance's command loop held up
    for ``stall_s`` once while the hands push the robot (as when a virtual machine's host
    takes its core away); the link's report and the simulated robot's record."""
    session = tmp_path / "s"
    shutil.copytree(SHIPPED, session)
    gt = load_ground_truth(session)
    assert gt is not None
    start = np.degrees(np.asarray(load_manifest(session).joints_at_seed))
    port = free_port()
    robot = sim(port, "--start", ",".join(f"{v:.6f}" for v in start), "--connect-timeout",
                "300", "--timeout", "100000", "--duration", "14")
    link = DriveOptions(endpoint=EndpointOptions(host="127.0.0.1", port=port), priority=10)
    state: dict[str, Any] = {"last": None, "held": False}

    def hook(line: int, engaged: int, p: Any, gain: float, stop: str) -> None:
        last, state["last"] = state["last"], np.array(p)
        if (not state["held"] and last is not None
                and float(np.abs(p - last).max()) > 2e-5):     # moving at > 5 mrad/s
            state["held"] = True
            time.sleep(stall_s)

    live = run_realtime(session, GuideConfig(), RealtimeOptions(duration_s=12.0, priority=10),
                        base2world=gt.robot_base2world, on_command=hook,
                        make_clock=lambda model, zones: RsiClock(model, zones, link))
    assert state["held"], "the hands never moved the robot"
    return live.report["rsi"], robot.result()


def _in_force(out: dict[str, Any], start: Any) -> Any:
    answered = np.flatnonzero(out["answered"])
    return np.radians(start + out["ak_deg"][:answered[-1] + 1])


def test_a_held_up_guidance_is_carried_over_along_its_plan(
        tmp_path: Path, kr5: RobotModel, sim: Callable[..., SimProcess]) -> None:
    """Held up for 30 ms (7 cycles, more than the two commands it keeps ahead), the
    guidance does not stop the robot: the robot goes on along the plan it was sent, the
    guidance takes over again a little ahead of it, and the motion stays continuous,
    within the step and acceleration limits at every cycle."""
    rsi, out = _held_up_run(tmp_path, sim, 0.03)
    assert rsi["fault"] is None and rsi["at_rest"], rsi
    assert rsi["held_up"]["times"] >= 1 and rsi["held_up"]["cycles"] >= 5, rsi["held_up"]
    assert rsi["guidance_took_over"] >= 1
    assert not any("no command was ready" in e["message"] for e in rsi["events"]), rsi
    start = np.degrees(np.asarray(load_manifest(SHIPPED).joints_at_seed))
    q = _in_force(out, start)
    step = np.diff(q, axis=0)
    assert np.all(np.abs(step) <= kr5.max_velocity * 0.004 * (1 + 1e-6))
    assert np.count_nonzero(np.abs(step).max(axis=1) > 1e-6) > 100     # it went on moving
    # continuous: no command sent broke the acceleration bound (the boundary checks each
    # against the last one the robot took; a late answer makes the in-force AK hold)
    assert not [e for e in rsi["events"] if e["kind"] in BOUNDS], rsi["events"]


def test_a_guidance_held_up_past_its_plan_ends_in_a_braked_stop(
        tmp_path: Path, kr5: RobotModel, sim: Callable[..., SimProcess]) -> None:
    """Held up for 0.3 s, longer than the plan ahead lasts (50 ms): the robot follows the
    plan to its end, then brakes to rest, within the limits; the link says why."""
    rsi, out = _held_up_run(tmp_path, sim, 0.3)
    assert rsi["held_up"]["times"] == 1, rsi["held_up"]
    assert any(e["kind"] == "brake" and "no command was ready while moving" in e["message"]
               for e in rsi["events"]), rsi["events"]
    assert rsi["at_rest"]
    start = np.degrees(np.asarray(load_manifest(SHIPPED).joints_at_seed))
    q = _in_force(out, start)
    step = np.diff(q, axis=0)
    assert np.all(np.abs(step) <= kr5.max_velocity * 0.004 * (1 + 1e-6))
    assert not [e for e in rsi["events"] if e["kind"] in BOUNDS], rsi["events"]
    # a brake, not a silence: the steps shrink to nothing after the last one it took
    moving = np.flatnonzero(np.abs(step).max(axis=1) > 1e-6)
    tail = np.abs(step[moving[-1] - 20:moving[-1] + 1]).max(axis=1)
    assert tail.max() > 1e-4 and tail[-1] < 0.25 * tail.max()
