"""simulate end to end: determinism, the command line, scripts and bad input."""

from __future__ import annotations

import dataclasses
import hashlib
import re
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from hgcli.cli import app
from hgcli.session.artifacts import load_ground_truth
from hgcli.session.store import load_session
from hgcli.session.verify import SIDECAR
from hgcli.sim import SimulateConfig, simulate

runner = CliRunner()


def _digest(folder: Path) -> dict[str, str]:
    """SHA-256 of every file but verified.toml (stamps a stage writes when it reads)."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file() and p.name != SIDECAR}


def test_two_runs_with_the_same_seed_are_byte_identical(tmp_path: Path) -> None:
    cfg = SimulateConfig(scenario="two-hands", seed_rng=11, duration_s=21.0)
    a = simulate(cfg, tmp_path / "a" / "s", created_by="test")
    b = simulate(cfg, tmp_path / "b" / "s", created_by="test")
    da, db = _digest(a), _digest(b)
    assert len(da) >= 15
    assert da == db
    c = simulate(dataclasses.replace(cfg, seed_rng=12), tmp_path / "c" / "s",
                 created_by="test")
    dc = _digest(c)
    assert dc["spatial_mesh.ply"] != da["spatial_mesh.ply"]
    assert dc["hands/position.npy"] != da["hands/position.npy"]


def test_long_recordings_are_chunked_the_same_way(tmp_path: Path) -> None:
    # 9000 frames cross two chunk borders; the session loads and verifies.
    cfg = SimulateConfig(scenario="stress", duration_s=150.0, hand_rate_hz=60.0, seed_rng=2,
                         density="custom", voxel_m=0.08)
    out = simulate(cfg, tmp_path / "long")
    s = load_session(out)
    gt = load_ground_truth(out)
    assert gt is not None
    assert len(s.hands) == 9001
    assert len(gt.contacts) > 10
    assert s.hands.tracked[:, 0].mean() > 0.8 and s.hands.tracked[:, 1].mean() > 0.8
    assert not list(tmp_path.glob(".long.sim-*"))


def _help_text() -> str:
    result = runner.invoke(app, ["simulate", "--help"], terminal_width=200,
                           env={"COLUMNS": "200"})
    assert result.exit_code == 0
    return re.sub(r"\s+", " ", re.sub(r"\x1b\[[0-9;]*m", "", result.output))


def test_help_documents_every_parameter_with_units() -> None:
    text = _help_text()
    units = re.compile(r"\b(m|s|deg|Hz|ms|count|ratio|fraction|m³|per minute)\b|"
                       r"triangles|on\]|off\]|palm|kr5_arc|push-a1|TOML|seed|small")
    for f in dataclasses.fields(SimulateConfig):
        opt = "--" + f.name.replace("_", "-")
        assert opt in text, f"{opt} missing from --help"
        start = text.index(opt)
        chunk = text[start:start + 260]
        assert units.search(chunk), f"{opt}: no unit in {chunk!r}"
        if f.name != "script":
            assert "(default:" in chunk, f"{opt}: no default shown"
    assert text.count("(default:") >= len(dataclasses.fields(SimulateConfig)) - 1


def test_cli_writes_a_session_with_its_command(tmp_path: Path) -> None:
    out = tmp_path / "cli"
    result = runner.invoke(app, ["simulate", str(out), "--scenario", "push-a3-forearm",
                                 "--seed-error", "0.1,20", "--json", "--no-walls"])
    assert result.exit_code == 0, result.output
    s = load_session(out)
    assert "simulate" in s.manifest.created_by
    gt = load_ground_truth(out)
    assert gt is not None
    assert gt.target_link == "link_3"
    q = np.degrees(gt.joint_positions)  # type: ignore[arg-type]
    assert q[:, 2].min() == pytest.approx(65.0, abs=0.01)
    assert np.allclose(q[:, [0, 1, 3, 4, 5]], q[0, [0, 1, 3, 4, 5]])


@pytest.mark.parametrize(("args", "code", "message"), [
    (["--scenario", "nope"], 1, "scenario 'nope'"),
    (["--base-pose", "1,2,3"], 2, "--base-pose takes 4"),
    (["--density", "huge"], 1, "density"),
    (["--joints-deg", "0,0,0"], 1, "6 joints"),
    (["--joints-deg", "0,-90,200,0,0,0"], 1, "outside the limits"),
    (["--hand-rate-hz", "0"], 1, "hand_rate_hz"),
    (["--robot", "/nonexistent.urdf"], 1, "not found"),
])
def test_bad_input_is_one_line_and_writes_nothing(tmp_path: Path, args: list[str], code: int,
                                                  message: str) -> None:
    out = tmp_path / "bad"
    result = runner.invoke(app, ["simulate", str(out), *args])
    assert result.exit_code == code, result.output
    assert message in result.output
    assert "Traceback" not in result.output
    assert not out.exists()
    assert not list(tmp_path.iterdir())


def test_existing_output_needs_force(tmp_path: Path) -> None:
    out = tmp_path / "exists"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    result = runner.invoke(app, ["simulate", str(out)])
    assert result.exit_code == 1
    assert "already exists" in result.output
    assert (out / "keep.txt").read_text() == "mine"


def test_script_file_drives_the_session(tmp_path: Path) -> None:
    script = tmp_path / "gestures.toml"
    script.write_text("""
duration_s = 12.0
joints_deg = [10, -80, 95, 0, 20, 0]
random_faults = false

[[gesture]]
kind = "push"
hand = "right"
start_s = 1.0
link = "link_2"
joint = "joint_a2"
delta_deg = -15.0
move_s = 2.5

[[dropout]]
hand = "right"
start_s = 6.0
duration_s = 0.7

[[glitch]]
hand = "right"
t_s = 8.0
offset_m = [0.0, 0.2, 0.0]
""")
    out = simulate(SimulateConfig(script=str(script), seed_rng=1), tmp_path / "scripted")
    s = load_session(out)
    gt = load_ground_truth(out)
    assert gt is not None
    assert np.degrees(s.manifest.joints_at_seed) == pytest.approx([10, -80, 95, 0, 20, 0])
    assert [(d.start_ns, d.end_ns) for d in gt.dropouts] == [(6_000_000_000, 6_700_000_000)]
    assert len(gt.parameters["glitches"]) == 1
    assert len(gt.contacts) == 1 and gt.contacts[0].link == "link_2"
    q = np.degrees(gt.joint_positions)  # type: ignore[arg-type]
    assert q[-1, 1] == pytest.approx(-95.0)
    assert s.hands.duration_s == pytest.approx(12.0, abs=0.04)


@pytest.mark.parametrize(("body", "message"), [
    ("[[gesture]]\nkind = 'push'\nstart_s = 1\nlink = 'link_9'\njoint = 'joint_a1'\n",
     "no link 'link_9'"),
    ("[[gesture]]\nkind = 'push'\nstart_s = 1\nlink = 'link_1'\njoint = 'joint_a3'\n",
     "does not move link link_1"),
    ("[[gesture]]\nkind = 'push'\nstart_s = 1\nlink = 'link_1'\njoint = 'joint_a1'\n"
     "delta_deg = 170\n", "past its limits"),
    ("[[gesture]]\nkind = 'drag'\nstart_s = 1\npath_m = [[0, 0, 0], [2.0, 0, 0]]\n",
     "leaves the robot's reach"),
    ("speed = 3\n", "unknown key 'speed'"),
    ("[[gesture]]\nkind = 'wave'\nstart_s = 1\n", "kind must be"),
    ("duration_s = 3\n[[gesture]]\nkind = 'hold'\nstart_s = 1\nlink = 'link_2'\n",
     "after the recording"),
])
def test_bad_scripts_are_refused_clearly(tmp_path: Path, body: str, message: str) -> None:
    script = tmp_path / "bad.toml"
    script.write_text(body)
    result = runner.invoke(app, ["simulate", str(tmp_path / "out"), "--script", str(script)])
    assert result.exit_code == 1, result.output
    assert message in result.output
    assert not (tmp_path / "out").exists()


def test_any_urdf_works_a_seven_axis_arm(tmp_path: Path) -> None:
    from hgcli.robot import load_robot
    from tests.robot.urdfs import write_seven_axis

    urdf = write_seven_axis(tmp_path)
    out = simulate(SimulateConfig(robot=str(urdf), scenario="drag-tool",
                                  joints_deg=(0.0, 30.0, 0.0, -60.0, 0.0, 30.0, 0.0)),
                   tmp_path / "seven")
    gt = load_ground_truth(out)
    assert gt is not None and gt.target_path is not None and gt.target_t_ns is not None
    robot = load_robot(str(urdf))
    assert gt.target_link == "l7"
    first = gt.target_t_ns <= gt.contacts[0].end_ns
    path = gt.target_path[first]
    assert np.allclose(path[-1] - path[0], [0.15, 0.15, -0.1], atol=2e-3)
    assert robot.within_limits(gt.joint_positions).all()  # type: ignore[arg-type]
    assert load_session(out).manifest.joint_names == robot.joint_names


def test_created_by_reproduces_the_session_through_the_cli(tmp_path: Path) -> None:
    import shlex

    cfg = SimulateConfig(scenario="two-hands", seed_rng=5, base_pose=(0.5, -0.3, 0.0, 15.0),
                         seed_error=(0.2, 30.0), walls=False, clutter=1, density="custom",
                         voxel_m=0.06, pinch=True, control_point="index_tip",
                         latency_ms=20.0, dropout_short_s=(0.1, 0.2), hand_rate_hz=60.0)
    first = simulate(cfg, tmp_path / "a" / "s")
    argv = shlex.split(load_session(first).manifest.created_by)
    assert argv[:3] == ["hgcli", "simulate", str(tmp_path / "a" / "s")]
    second = tmp_path / "b" / "s"
    result = runner.invoke(app, ["simulate", str(second), *argv[3:]])
    assert result.exit_code == 0, result.output
    da, db = _digest(first), _digest(second)
    da.pop("session.toml")
    db.pop("session.toml")
    assert da == db


def test_config_file_section_and_options_combine(tmp_path: Path) -> None:
    conf = tmp_path / "hgcli.toml"
    conf.write_text("[simulate]\nscenario = 'push-a3-forearm'\nseed_error = [0.2, 45.0]\n"
                    "duration_s = 17.0\n")
    out = tmp_path / "s"
    result = runner.invoke(app, ["simulate", str(out), "--config", str(conf),
                                 "--duration-s", "18", "--json"])
    assert result.exit_code == 0, result.output
    import json

    info = json.loads(result.output)
    assert info["scenario"] == "push-a3-forearm"
    assert info["duration_s"] == 18.0
    assert info["seed_error_m"] == pytest.approx(0.2)
    assert info["seed_error_deg"] == pytest.approx(45.0)
    bad = tmp_path / "bad.toml"
    bad.write_text("[simulate]\nspeed = 3\n")
    result = runner.invoke(app, ["simulate", str(tmp_path / "t"), "--config", str(bad)])
    assert result.exit_code == 1 and "speed" in result.output


def test_time_stamps_jitter_but_keep_increasing(tmp_path: Path) -> None:
    out = simulate(SimulateConfig(time_jitter_ms=5.0, seed_rng=3), tmp_path / "j")
    t = load_session(out).hands.t_ns
    dt = np.diff(t) / 1e6
    assert (dt > 0).all()
    assert dt.min() < 33.3 - 5.0 and dt.max() > 33.3 + 5.0 and dt.max() < 33.4 + 10.0
    offsets = t[1:] / 1e6 - np.arange(1, len(t)) * 1000.0 / 30.0
    assert np.abs(offsets).max() <= 5.0 + 1e-3
