"""The record of a run on a robot, end to end: ``drive`` against ``rsi-sim`` in another
process (with a lag, so the measured joints differ from the commanded ones), then
``replay`` read back with rerun's own reader and ``export --measured`` read back with the
mcap reader and with Debian's real ROS 1 ``rosbag``.

The oracles: the simulator's own record of the axes it reported (full precision, its
packets carry them to 4 decimals of a degree), the record's npz, and forward kinematics.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from hgcli.cli import app
from hgcli.io.export import decimate
from hgcli.io.messages import MEASURED_JOINT_STATES
from hgcli.live.rsi.drive import DriveOptions, run_drive
from hgcli.live.rsi.endpoint import EndpointOptions
from hgcli.live.rsi.loop import RUN
from hgcli.robot.model import RobotModel
from hgcli.session.artifacts import load_trajectory
from hgcli.session.drive_record import (
    DRIVE_DATA,
    DRIVE_META,
    RUN_PHASE,
    DriveRecord,
    load_drive_record,
)
from tests.io.readback import read_mcap
from tests.io.ros1_env import require_ros1, ros_env, run_system_python
from tests.io.test_replay import read_rrd

from .conftest import SimProcess, free_port

START = 1_797_240_600_000_000_000      # --start-time, ns
ROBOT_HZ = 1000.0                     # the measured robot at every cycle in the replay


@pytest.fixture(scope="module")
def driven(tmp_path_factory: pytest.TempPathFactory, moving_session: Path) -> dict[str, Any]:
    """A copy of the moving session driven on rsi-sim with a 3-cycle lag."""
    root = tmp_path_factory.mktemp("record")
    session = root / "s"
    shutil.copytree(moving_session, session)
    for name in (DRIVE_DATA, DRIVE_META):
        (session / name).unlink(missing_ok=True)
    port = free_port()
    sim = SimProcess(port, root / "sim.npz", "--lag", "3")
    try:
        opts = DriveOptions(endpoint=EndpointOptions(host="127.0.0.1", port=port,
                                                     connect_timeout_s=60.0),
                            priority=10, following_deg=5.0)
        result = run_drive(session, opts, lambda _plan: True)
        out = sim.result()
    finally:
        sim.kill()
    assert result.fault is None, result.report
    record = load_drive_record(session)
    assert record is not None
    return {"dir": session, "root": root, "record": record, "sim": out,
            "traj": load_trajectory(session), "report": result.report}


def test_the_record_holds_what_the_robot_reported(driven: dict[str, Any]) -> None:
    rec: DriveRecord = driven["record"]
    sim = driven["sim"]
    assert rec.source == "drive" and RUN_PHASE == RUN
    # every AIPos the simulator sent, by IPOC, as its packet carried it (4 decimals of a deg)
    sent = {int(i): q for i, q, s in zip(sim["ipoc"], sim["axes_rad"], sim["sent"],
                                         strict=True) if s}
    got = np.array([sent[int(i)] for i in rec.ipoc])
    assert np.max(np.abs(got - rec.measured)) <= np.radians(0.5e-4) + 1e-12
    # the anchor is the cycle that sent the trajectory's first sample
    traj = driven["traj"].position
    run = np.flatnonzero((rec.phase == RUN) & ~rec.resent)
    assert rec.trajectory_cycle == run[-len(traj)]
    assert np.array_equal(rec.command[rec.trajectory_cycle], traj[0])
    # with a lag the robot trails its commands: the measured joints are not the commands
    assert np.degrees(np.nanmax(np.abs(rec.following_error()))) > 0.05


def test_replay_shows_commanded_against_measured(driven: dict[str, Any],
                                                 kr5: RobotModel) -> None:
    from hgcli.io.config import ReplayConfig
    from hgcli.io.rerun_replay import replay_session

    d, rec = driven["dir"], driven["record"]
    path = driven["root"] / "replay.rrd"
    result = replay_session(d, save=path, cfg=ReplayConfig(robot_rate_hz=ROBOT_HZ))
    rrd = read_rrd(path)
    traj = driven["traj"]
    t0 = min(int(traj.t_ns[0]), int(rec.t_ns[0] - rec.t_ns[rec.trajectory_cycle]
                                    + traj.t_ns[0]))
    # the robot's cycles on the recording's time line: the trajectory's first sample at
    # the trajectory's first instant, every other cycle where the robot's clock puts it
    t_rel = rec.t_ns - rec.t_ns[rec.trajectory_cycle] + int(traj.t_ns[0]) - t0
    ok = np.all(np.isfinite(rec.measured), axis=1)
    err = np.full_like(rec.measured, np.nan)
    err[1:] = rec.command[:-1] - rec.measured[1:]
    for j, name in enumerate(kr5.joint_names):
        cmd = rrd[f"/plots/drive/commanded/{name}"]
        meas = rrd[f"/plots/drive/measured/{name}"]
        fol = rrd[f"/plots/following_error/{name}"]
        np.testing.assert_array_equal(cmd["time"], t_rel)
        np.testing.assert_array_equal(np.ravel(cmd["Scalars:scalars"]), rec.command[:, j])
        np.testing.assert_array_equal(meas["time"], t_rel[ok])
        np.testing.assert_array_equal(np.ravel(meas["Scalars:scalars"]),
                                      rec.measured[ok, j])
        np.testing.assert_array_equal(fol["time"], t_rel[1:])
        np.testing.assert_allclose(np.ravel(fol["Scalars:scalars"]), err[1:, j], atol=1e-15)
    # the measured robot: each link where forward kinematics puts it at the measured joints
    link = rrd["/world/measured/link_4"]
    cycles = np.flatnonzero(ok)
    cycles = cycles[decimate(t_rel[cycles], ROBOT_HZ)]
    np.testing.assert_array_equal(link["time"], t_rel[cycles])
    base = traj.robot_base2world
    want = (base @ kr5.link_poses(rec.measured[cycles])["link_4"])[:, :3, 3]
    got = np.array([row[0] for row in link["Transform3D:translation"]])
    np.testing.assert_allclose(got, want, atol=2e-6)                 # float32 in the file
    assert "static:Mesh3D:vertex_positions" in link
    # the commanded robot is still there, next to it
    assert "Transform3D:translation" in rrd["/world/robot/link_4"]
    assert result.rows[f"plots/drive/measured/{kr5.joint_names[0]}"] == int(ok.sum())


def test_export_writes_the_measured_joint_states(driven: dict[str, Any]) -> None:
    d, rec = driven["dir"], driven["record"]
    traj = driven["traj"]
    out = driven["root"] / "measured.mcap"
    res = CliRunner().invoke(app, ["export", str(d), "--format", "mcap", "--measured",
                                   "--out", str(out), "--start-time", str(START), "--json"])
    assert res.exit_code == 0, res.output
    report = json.loads(res.output)
    msgs, channels = read_mcap(out)
    ok = np.all(np.isfinite(rec.measured), axis=1)
    want_t = rec.t_ns[ok] - rec.t_ns[rec.trajectory_cycle] + int(traj.t_ns[0]) + START
    got = msgs[MEASURED_JOINT_STATES]
    assert channels[MEASURED_JOINT_STATES][0] == "sensor_msgs/msg/JointState"
    assert report["outputs"][0]["topics"][MEASURED_JOINT_STATES]["count"] == len(want_t)
    np.testing.assert_array_equal([t for t, _ in got], want_t)
    np.testing.assert_array_equal(
        [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in got], want_t)
    np.testing.assert_array_equal(np.array([m.position for _, m in got]), rec.measured[ok])
    assert all(len(m.velocity) == 0 and list(m.name) == list(rec.joint_names)
               for _, m in got)
    # the commanded joint states are still there, unchanged
    np.testing.assert_array_equal(np.array([m.position for _, m in msgs["/joint_states"]]),
                                  traj.position)


def test_rosbag2_and_ros1_carry_the_measured_joint_states(driven: dict[str, Any]) -> None:
    d, rec = driven["dir"], driven["record"]
    traj = driven["traj"]
    ok = np.all(np.isfinite(rec.measured), axis=1)
    want_t = rec.t_ns[ok] - rec.t_ns[rec.trajectory_cycle] + int(traj.t_ns[0]) + START
    bag2 = driven["root"] / "bag2"
    res = CliRunner().invoke(app, ["export", str(d), "--format", "rosbag2", "--measured",
                                   "--target", "ros2-kuka-drivers", "--out", str(bag2),
                                   "--start-time", str(START)])
    assert res.exit_code == 0, res.output
    msgs, _ = read_mcap(next(bag2.glob("*.mcap")))
    got = msgs[MEASURED_JOINT_STATES]
    np.testing.assert_array_equal([t for t, _ in got], want_t)
    np.testing.assert_array_equal(np.array([m.position for _, m in got]), rec.measured[ok])
    assert list(got[0][1].name) == [f"joint_{i}" for i in range(1, 7)]   # the driver's names

    require_ros1()
    bag = driven["root"] / "measured.bag"
    res = CliRunner().invoke(app, ["export", str(d), "--format", "rosbag1", "--measured",
                                   "--out", str(bag), "--start-time", str(START)])
    assert res.exit_code == 0, res.output
    read = run_system_python("read_bag.py", str(bag), env=ros_env(driven["root"]))
    assert read.returncode == 0, read.stderr[-2000:]
    js = json.loads(read.stdout)[MEASURED_JOINT_STATES]
    assert js["type"] == "sensor_msgs/JointState" and js["count"] == len(want_t)
    np.testing.assert_array_equal(js["log_ns"], want_t)
    np.testing.assert_array_equal(js["stamp_ns"], want_t)
    np.testing.assert_array_equal(np.array(js["positions"]), rec.measured[ok])
    assert js["names"] == list(rec.joint_names)


def _rewrite(session: Path, **arrays: np.ndarray) -> None:
    """Change arrays of the session's drive record (and its hash, so it loads)."""
    with np.load(session / DRIVE_DATA) as npz:
        data = {k: npz[k] for k in npz.files}
    data.update(arrays)
    np.savez_compressed(session / DRIVE_DATA, **data)
    meta = (session / DRIVE_META).read_text()
    old = tomllib.loads(meta)["data"]["sha256"]
    new = hashlib.sha256((session / DRIVE_DATA).read_bytes()).hexdigest()
    (session / DRIVE_META).write_text(meta.replace(old, new))


def test_cycles_without_aipos_are_skipped(driven: dict[str, Any], tmp_path: Path) -> None:
    session = tmp_path / "s"
    shutil.copytree(driven["dir"], session, ignore=shutil.ignore_patterns("exports"))
    rec: DriveRecord = driven["record"]
    measured = rec.measured.copy()
    gone = np.arange(rec.trajectory_cycle + 3, len(rec), 7)
    measured[gone] = np.nan
    _rewrite(session, measured=measured)
    out = tmp_path / "m.mcap"
    res = CliRunner().invoke(app, ["export", str(session), "--measured", "--out", str(out),
                                   "--start-time", str(START)])
    assert res.exit_code == 0, res.output
    got = read_mcap(out)[0][MEASURED_JOINT_STATES]
    keep = np.setdiff1d(np.arange(len(rec)), gone)
    assert len(got) == len(keep)
    positions = np.array([m.position for _, m in got])
    assert np.all(np.isfinite(positions))
    np.testing.assert_array_equal(positions, rec.measured[keep])


def test_measured_without_a_record_is_one_line(driven: dict[str, Any], tmp_path: Path
                                               ) -> None:
    session = tmp_path / "s"
    shutil.copytree(driven["dir"], session, ignore=shutil.ignore_patterns(
        "exports", DRIVE_DATA, DRIVE_META))
    res = CliRunner().invoke(app, ["export", str(session), "--measured"])
    assert res.exit_code == 1
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and "no drive record" in lines[0] and "hgcli drive" in lines[0]
    assert not (session / "exports").exists()
