"""Stage artifacts: registration, trajectory (with staleness) and ground truth round trips."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hgcli.errors import SessionError
from hgcli.frames import xyz_yaw_to_transform
from hgcli.session.artifacts import (
    Contact,
    Dropout,
    Event,
    GroundTruth,
    Registration,
    Trajectory,
    ground_truth_files,
    load_ground_truth,
    load_registration,
    load_trajectory,
    registration_sha256,
    save_registration,
    save_trajectory,
)
from hgcli.session.store import read_toml, save_session
from tests.session.factory import tiny_session


@pytest.fixture
def session_dir(tmp_path: Path) -> Path:
    return save_session(tiny_session(), tmp_path / "s")


def _registration(x: float) -> Registration:
    return Registration(robot_base2world=xyz_yaw_to_transform(x, 0.2, 0.0, 0.1), method="seeded",
                        success=True, metrics={"rms_m": 0.003, "fitness": 0.9},
                        verdict={"ok": True, "confidence": 0.97, "reasons": []},
                        timing_s={"total": 0.5}, config={"density": "small"})


def _trajectory(reg_sha: str) -> Trajectory:
    m = 100
    t = np.arange(m, dtype=np.int64) * 4_000_000
    pos = np.outer(np.linspace(0, 0.1, m), np.ones(6))
    return Trajectory(
        joint_names=tuple(f"joint_a{i}" for i in range(1, 7)), link_names=("base_link", "link_1"),
        rate_hz=250.0, t_ns=t, position=pos, velocity=np.gradient(pos, axis=0) * 250,
        acceleration=np.zeros((m, 6)), gain=np.ones(m), frame_t_ns=t[::8],
        frame_target=pos[::8], frame_link=np.full((len(t[::8]), 2), -1, np.int16),
        events=(Event(8_000_000, "engage", 1, "link_1"), Event(300_000_000, "release", 1)),
        summary={"frames": 13}, config={"gain": 1.0}, registration_sha256=reg_sha,
    )


def test_registration_round_trip(session_dir: Path) -> None:
    with pytest.raises(SessionError, match="run 'hgcli register' first"):
        load_registration(session_dir)
    reg = _registration(1.0)
    save_registration(session_dir, reg)
    back = load_registration(session_dir)
    np.testing.assert_allclose(back.robot_base2world, reg.robot_base2world, atol=1e-15)
    assert back.metrics == reg.metrics and back.verdict == reg.verdict


def test_trajectory_round_trip_and_staleness(session_dir: Path) -> None:
    save_registration(session_dir, _registration(1.0))
    sha = registration_sha256(session_dir)
    assert sha is not None
    traj = _trajectory(sha)
    save_trajectory(session_dir, traj)
    back = load_trajectory(session_dir)
    for key in ("t_ns", "position", "velocity", "frame_link"):
        np.testing.assert_array_equal(getattr(back, key), getattr(traj, key))
    assert back.events == traj.events and back.joint_names == traj.joint_names
    save_registration(session_dir, _registration(1.5))  # a new registration
    with pytest.raises(SessionError, match="stale"):
        load_trajectory(session_dir)
    assert load_trajectory(session_dir, check_fresh=False).rate_hz == 250.0


def test_corrupt_trajectory_data_is_refused(session_dir: Path) -> None:
    save_trajectory(session_dir, _trajectory(""))
    p = session_dir / read_toml(session_dir / "trajectory.toml", "t")["data"]["path"]
    p.write_bytes(p.read_bytes()[:-10])
    with pytest.raises(SessionError, match="corrupt"):
        load_trajectory(session_dir)


def test_ground_truth_round_trip(tmp_path: Path) -> None:
    gt = GroundTruth(
        robot_base2world=xyz_yaw_to_transform(1, 2, 0, 0.5),
        contacts=(Contact(1, "link_1", 10, 20),), dropouts=(Dropout(0, 5, 9),),
        joint_t_ns=np.arange(5, dtype=np.int64), joint_positions=np.zeros((5, 6)),
        target_t_ns=np.arange(3, dtype=np.int64), target_path=np.ones((3, 3)),
        target_hand=1, target_link="link_1", parameters={"scenario": "push-a1"},
    )
    out = save_session(tiny_session(), tmp_path / "s", extra_files=ground_truth_files(gt))
    back = load_ground_truth(out)
    assert back is not None
    assert back.contacts == gt.contacts and back.dropouts == gt.dropouts
    assert back.parameters == {"scenario": "push-a1"}
    np.testing.assert_array_equal(back.target_path, gt.target_path)
    assert load_ground_truth(tmp_path) is None
