"""Replay: the .rrd read back with rerun's own reader, against the trajectory and session."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from hgcli.cli import app
from hgcli.frames import quat_xyzw_to_matrix
from hgcli.io.config import ReplayConfig
from hgcli.io.export import decimate
from hgcli.io.rerun_replay import replay_session
from hgcli.robot import load_robot
from hgcli.session.artifacts import GroundTruth, ground_truth_files, load_trajectory
from hgcli.session.store import load_session
from tests.io.scenario import BASE2WORLD, make_session


def read_rrd(path: Path) -> dict[str, dict[str, list[Any]]]:
    """Every entity's columns (temporal rows in time order; static under 'static')."""
    import pyarrow as pa
    from rerun.chunk import RrdReader

    out: dict[str, dict[str, list[Any]]] = defaultdict(lambda: defaultdict(list))
    reader = RrdReader(path)
    assert len(reader.recordings()) == 1 and len(reader.blueprints()) == 1
    for chunk in reader.stream():
        batch = chunk.to_record_batch()
        entity = out[chunk.entity_path]
        for name in batch.schema.names:
            if name == "rerun.controls.RowId":
                continue
            col = batch.column(name)
            if pa.types.is_duration(col.type):
                values = col.cast(pa.int64()).to_pylist()
            else:
                values = col.to_pylist()
            key = f"static:{name}" if chunk.is_static else name
            entity[key] += values
    return out


@pytest.fixture(scope="module")
def replayed(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    d = make_session(tmp_path_factory.mktemp("replay"), scene_offset_m=0.005)
    truth = BASE2WORLD.copy()
    truth[:3, 3] += [0.002, -0.001, 0.0]
    for rel, data in ground_truth_files(GroundTruth(robot_base2world=truth)).items():
        (d / rel).parent.mkdir(parents=True, exist_ok=True)
        (d / rel).write_bytes(data)
    result = replay_session(d, cfg=ReplayConfig(robot_rate_hz=60.0))
    return {"dir": d, "result": result, "rrd": read_rrd(d / "replay.rrd"), "truth": truth,
            "traj": load_trajectory(d), "session": load_session(d)}


def test_robot_links_follow_forward_kinematics(replayed: dict[str, Any]) -> None:
    rrd, traj = replayed["rrd"], replayed["traj"]
    robot = load_robot("kr5_arc")
    idx = decimate(traj.t_ns, 60.0)
    link = rrd["/world/robot/link_4"]
    assert link["time"] == list(traj.t_ns[idx] - traj.t_ns[0])
    trans = np.array([row[0] for row in link["Transform3D:translation"]])
    quat = np.array([row[0] for row in link["Transform3D:quaternion"]])
    want = BASE2WORLD @ robot.link_pose(traj.position[idx], "link_4")
    np.testing.assert_allclose(trans, want[:, :3, 3], atol=2e-6)  # float32 in the file
    np.testing.assert_allclose(quat_xyzw_to_matrix(quat), want[:, :3, :3], atol=2e-6)
    assert "static:Mesh3D:vertex_positions" in link  # the mesh, logged once


def test_joint_plots_hold_the_trajectory(replayed: dict[str, Any]) -> None:
    rrd, traj = replayed["rrd"], replayed["traj"]
    robot = load_robot("kr5_arc")
    for j, name in enumerate(traj.joint_names):
        pos = rrd[f"/plots/position/{name}"]
        assert pos["time"] == list(traj.t_ns - traj.t_ns[0])
        np.testing.assert_array_equal([r[0] for r in pos["Scalars:scalars"]],
                                      traj.position[:, j])
        vel = np.array([r[0] for r in rrd[f"/plots/velocity/{name}"]["Scalars:scalars"]])
        np.testing.assert_array_equal(vel, traj.velocity[:, j])
        upper = rrd[f"/plots/position/limits/{name}_upper"]["Scalars:scalars"]
        assert [r[0] for r in upper] == [robot.upper[j]] * 2


def test_hands_skeletons(replayed: dict[str, Any]) -> None:
    rrd, hands = replayed["rrd"], replayed["session"].hands
    right = rrd["/world/hands/right/joints"]
    counts = [len(r) for r in right["Points3D:positions"]]
    assert counts == [26 if ok else 0 for ok in hands.tracked[:, 1]]
    assert counts[5:9] == [0, 0, 0, 0]  # the right hand is lost in frames 5-8
    np.testing.assert_allclose(right["Points3D:positions"][2], hands.position[2, 1],
                               atol=1e-6)
    bones = rrd["/world/hands/left/bones"]["LineStrips3D:strips"]
    assert all(len(r) == 25 for r in bones)
    assert rrd["/world/hands/left/control"]["time"] == list(hands.t_ns - hands.t_ns[0])


def test_zones_highlight_on_engagement(replayed: dict[str, Any]) -> None:
    rrd, traj = replayed["rrd"], replayed["traj"]
    zone = rrd["/world/robot/link_3/zone"]
    # the scenario engages link_3 in frames 0-9, 20-29, ...: a row at every change
    engaged = (traj.frame_link == traj.link_names.index("link_3")).any(axis=1)
    changes = np.flatnonzero(np.diff(engaged.astype(int), prepend=0) != 0)
    assert zone["time"] == list(traj.frame_t_ns[changes] - traj.t_ns[0])
    colours = [r[0] for r in zone["Mesh3D:albedo_factor"]]
    assert len(set(colours[0::2])) == 1 and len(set(colours[1::2])) == 1
    assert colours[0] != colours[1]
    assert "time" not in rrd["/world/robot/link_5/zone"]  # never engaged: logged once


def test_registration_frames_and_residuals(replayed: dict[str, Any]) -> None:
    rrd, truth = replayed["rrd"], replayed["truth"]
    result = rrd["/world/registration/result"]["static:Transform3D:translation"][0]
    np.testing.assert_allclose(result[0], BASE2WORLD[:3, 3], atol=1e-6)
    gt = rrd["/world/registration/ground_truth"]["static:Transform3D:translation"][0]
    np.testing.assert_allclose(gt[0], truth[:3, 3], atol=1e-6)
    assert "/world/registration/seed" in rrd
    # the scene is the robot pushed out 5 mm: residuals about 5 mm, coloured green→yellow
    # (red channel = distance / 1 cm * 255 up to 1 cm), never red
    colours = np.array(rrd["/world/registration/residuals"]["static:Points3D:colors"][0],
                       np.uint32)
    red, green = (colours >> 24) & 0xFF, (colours >> 16) & 0xFF
    assert len(colours) > 1000
    d_mm = np.median(red) / 255 * 10.0
    assert 3.0 < d_mm < 9.0, d_mm
    assert np.percentile(green, 10) > 200


def test_scene_events_and_mesh(replayed: dict[str, Any]) -> None:
    rrd, session = replayed["rrd"], replayed["session"]
    verts = rrd["/world/spatial_mesh"]["static:Mesh3D:vertex_positions"][0]
    assert len(verts) == len(session.mesh.vertices)
    texts = [row[0] for row in rrd["/events"]["TextLog:text"]]
    assert texts == ["engage left hand on link_3", "release left hand on link_3"]


def test_replay_without_trajectory_warns(tmp_path: Path) -> None:
    d = make_session(tmp_path, trajectory=False)
    result = replay_session(d, save=tmp_path / "x.rrd", cfg=ReplayConfig())
    assert any("no trajectory" in w for w in result.warnings)
    rrd = read_rrd(tmp_path / "x.rrd")
    assert "static:Transform3D:translation" in rrd["/world/robot/link_2"]


def test_replay_cli_bad_output_and_stale(tmp_path: Path) -> None:
    d = make_session(tmp_path)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    res = CliRunner().invoke(app, ["replay", str(d), "--save", str(blocker / "a.rrd")])
    assert res.exit_code == 1 and "cannot write" in res.output
    res = CliRunner().invoke(app, ["replay", str(tmp_path / "nope")])
    assert res.exit_code == 1 and "no such session" in res.output
    from hgcli.session.artifacts import Registration, save_registration

    save_registration(d, Registration(robot_base2world=np.eye(4), method="x", success=True))
    res = CliRunner().invoke(app, ["replay", str(d), "--save", str(tmp_path / "b.rrd")])
    assert res.exit_code == 1 and "stale" in res.output
    assert not (tmp_path / "b.rrd").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file", "s"]


def test_replay_bad_viewer_address(tmp_path: Path) -> None:
    d = make_session(tmp_path)
    res = CliRunner().invoke(app, ["replay", str(d), "--connect", "localhost:9876"])
    assert res.exit_code == 1 and "invalid endpoint" in res.output
    assert not (d / "replay.rrd").exists()


def test_replay_full_disk_leaves_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch
                                         ) -> None:
    """rerun's file sink stops writing when the disk fills (and only logs it): the file is
    cut short. The replay notices, says so, and leaves no file."""
    import rerun as rr

    d = make_session(tmp_path)
    original = rr.RecordingStream.disconnect

    def disk_full(self: Any) -> None:
        original(self)
        for tmp in tmp_path.glob(".out.rrd.*.tmp"):
            data = tmp.read_bytes()
            tmp.write_bytes(data[: len(data) // 3])

    monkeypatch.setattr(rr.RecordingStream, "disconnect", disk_full)
    res = CliRunner().invoke(app, ["replay", str(d), "--save", str(tmp_path / "out.rrd")])
    assert res.exit_code == 1, res.output
    assert "stopped writing it before the end" in res.output and "disk may be full" in res.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s"]


def test_the_robot_is_drawn_at_the_trajectorys_base_pose(tmp_path: Path) -> None:
    """guide --base-pose: the trajectory's base pose, not the registration's or the seed's,
    places the robot (the MCAP export uses the same)."""
    import dataclasses

    from hgcli.session.artifacts import save_trajectory

    d = make_session(tmp_path)
    traj = load_trajectory(d)
    other = traj.robot_base2world.copy()
    other[:3, 3] += [0.3, -0.2, 0.05]
    save_trajectory(d, dataclasses.replace(traj, robot_base2world=other))
    replay_session(d, cfg=ReplayConfig(robot_rate_hz=60.0))
    link = read_rrd(d / "replay.rrd")["/world/robot/link_4"]
    trans = np.array([row[0] for row in link["Transform3D:translation"]])
    idx = decimate(traj.t_ns, 60.0)
    want = other @ load_robot("kr5_arc").link_pose(traj.position[idx], "link_4")
    np.testing.assert_allclose(trans, want[:, :3, 3], atol=2e-6)
