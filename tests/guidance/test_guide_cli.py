"""``hgcli guide`` end to end on a pushed session, and its bad-input cases."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from hgcli.cli import app
from hgcli.robot.model import RobotModel
from hgcli.session.artifacts import REGISTRATION, load_trajectory
from hgcli.session.store import load_session
from tests.guidance.streams import push_session, write_session

runner = CliRunner()


def test_guide_follows_a_push_and_writes_the_trajectory(tmp_path: Path,
                                                        kr5: RobotModel) -> None:
    session, _ = push_session(tmp_path / "push", kr5, seconds=3.0)
    out = runner.invoke(app, ["guide", str(session), "--json"])
    assert out.exit_code == 0, out.output
    info = json.loads(out.stdout)
    fid = info["fidelity"]
    assert fid["median_m"] <= 0.005 and fid["p95_m"] <= 0.015
    assert fid["contacts"]["matched"] == 1
    assert info["safety"]["speed_violations"] == 0
    traj = load_trajectory(session)
    assert traj.rate_hz == 250.0
    assert np.all(np.diff(traj.t_ns) == 4_000_000)
    assert traj.config["gain"] == 1.0


def _files(d: Path) -> set[str]:
    """The session's files, without the verification sidecar (a cache of stamps that any
    stage reading the session may write, not an output)."""
    from hgcli.session.verify import SIDECAR

    return {p.name for p in d.iterdir()} - {SIDECAR}


def test_session_without_registration_says_run_register(tmp_path: Path,
                                                        kr5: RobotModel) -> None:
    session, _ = push_session(tmp_path / "s", kr5, seconds=1.0)
    (session / REGISTRATION).unlink()
    before = _files(session)
    out = runner.invoke(app, ["guide", str(session)])
    assert out.exit_code == 1
    assert "register" in out.output and "--base-pose" in out.output
    assert _files(session) == before
    ok = runner.invoke(app, ["guide", str(session), "--base-pose", "0,0,0,0", "--json"])
    assert ok.exit_code == 0, ok.output


def test_joint_count_mismatch_unknown_key_and_nan_gain(tmp_path: Path,
                                                       kr5: RobotModel) -> None:
    session, _ = push_session(tmp_path / "s", kr5, seconds=1.0)
    hands = __import__("hgcli.session.store", fromlist=["load_session"]).load_session(
        session).hands
    bad = write_session(tmp_path / "bad", kr5, hands, np.zeros(5), np.eye(4),
                        joint_names=("a", "b", "c", "d", "e"))
    cases = [
        (["guide", str(bad)], "5 joints"),
        (["guide", str(session), "--gain", "nan"], "finite"),
    ]
    cfg = tmp_path / "cfg.toml"
    cfg.write_text("[guide]\nno_such_key = 1\n")
    cases.append((["guide", str(session), "--config", str(cfg)], "no_such_key"))
    for args, words in cases:
        before = _files(Path(args[1]))
        out = runner.invoke(app, args)
        assert out.exit_code == 1, (args, out.output)
        assert words in out.output, out.output
        assert len(out.output.strip().splitlines()) <= 2
        assert _files(Path(args[1])) == before


def test_failed_registration_is_refused_unless_a_base_pose_is_given(tmp_path: Path,
                                                                    kr5: RobotModel) -> None:
    from hgcli.session.artifacts import load_registration, save_registration

    session, _ = push_session(tmp_path / "s", kr5, seconds=1.0)
    reg = load_registration(session)
    failed = type(reg)(robot_base2world=reg.robot_base2world, method=reg.method, success=False,
                       verdict={"ok": False, "reasons": ["two hypotheses score alike"]})
    save_registration(session, failed)
    before = _files(session)
    out = runner.invoke(app, ["guide", str(session)])
    assert out.exit_code == 1
    assert "registration failed (two hypotheses score alike)" in out.output
    assert _files(session) == before
    ok = runner.invoke(app, ["guide", str(session), "--base-pose", "0,0,0,0", "--json"])
    assert ok.exit_code == 0, ok.output


def test_a_robot_that_starts_inside_the_collision_band_is_warned_about(
        tmp_path: Path, kr5: RobotModel) -> None:
    """A ceiling 14 cm above the arm (kept: beyond the robot's own 12 cm) is deep in the
    slow-down band from the start (the check reads it closer than it is): the summary says
    what is that close and which key to raise if it is the robot's cabling; a ceiling 60 cm
    up raises no warning."""
    from hgcli.guidance.config import GuideConfig
    from hgcli.guidance.pipeline import guide_session
    from hgcli.robot.meshes import sample_surface
    from tests.guidance.streams import floor_mesh

    q0 = np.radians([10.0, -80.0, 80.0, 0.0, 30.0, 0.0])
    top = float(sample_surface(kr5, q0, 20000, kind="collision", seed=0)[0][:, 2].max())
    cfg = GuideConfig(collision=dataclasses.replace(GuideConfig().collision, enabled=True))
    found = []
    for above in (0.14, 0.6):
        session, _ = push_session(tmp_path / f"s{above}", kr5, seconds=1.0)
        hands = load_session(session).hands
        write_session(tmp_path / f"c{above}", kr5, hands, q0, np.eye(4),
                      mesh=floor_mesh(2.0, top + above))
        summary = guide_session(tmp_path / f"c{above}", cfg).summary
        found.append([w for w in summary["warnings"] if w.startswith("collision:")])
    near, far = found
    assert len(near) == 1 and "robot_clearance_m" in near[0] and "environment" in near[0]
    assert far == []
