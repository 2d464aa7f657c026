"""The decomposition against known answers: a hand riding a link gives back the joints."""

from __future__ import annotations

import numpy as np
import pytest

from hgcli.guidance.config import GuideConfig
from hgcli.guidance.decomposition import decompose
from hgcli.guidance.solver import GuidanceSolver
from hgcli.robot.model import RobotModel
from tests.guidance.streams import frame_times, hands_from_points, riding_point


def _buffers(robot: RobotModel) -> tuple[np.ndarray, ...]:
    n = robot.dof
    return (np.ascontiguousarray(robot.segment_origins), np.ascontiguousarray(robot.axes),
            np.ascontiguousarray(robot.is_prismatic), robot.lower.copy(), robot.upper.copy(),
            np.empty((n + 1, 4, 4)), np.empty((n, 4, 4)), np.empty((4, 4)))


def _point_on(robot: RobotModel, q: np.ndarray, link: str, local: np.ndarray) -> np.ndarray:
    pose = robot.link_pose(q, link)
    return pose[:3, :3] @ local + pose[:3, 3]


def test_single_joint_rotation_is_recovered_exactly(kr5: RobotModel) -> None:
    # A point on link_1 turned by A1 alone: one joint, the angle between the projected levers.
    q0 = np.radians([10.0, -80.0, 80.0, 0.0, 0.0, 0.0])
    q1 = q0.copy()
    q1[0] += np.radians(3.0)
    local = np.array([0.2, 0.1, -0.05])
    p0, p1 = _point_on(kr5, q0, "link_1", local), _point_on(kr5, q1, "link_1", local)
    q = q0.copy()
    clamped = decompose(q, p0.copy(), p1, 0, 1, 1, *_buffers(kr5))
    assert clamped == 0
    np.testing.assert_allclose(q, q1, atol=1e-12)


@pytest.mark.parametrize("link", ["link_2", "link_3"])
def test_riding_point_gives_back_the_true_motion(kr5: RobotModel, link: str) -> None:
    # Small per-frame motions of A1..A3: the carried point must end where the hand is,
    # and the joints where the true joints are (the chain is not redundant for the point).
    rng = np.random.default_rng(3)
    q_true = np.radians([10.0, -80.0, 80.0, 0.0, 30.0, 0.0])
    q = q_true.copy()
    local = np.array([0.1, 0.05, 0.03])
    seg = kr5.link_segment[link]
    for _ in range(100):
        step = np.zeros(6)
        step[:seg] = rng.normal(0.0, np.radians(0.3), seg)
        p0 = _point_on(kr5, q, link, local)
        q_true = q_true + step
        p1 = _point_on(kr5, q_true, link, local)
        decompose(q, p0.copy(), p1, 0, seg, 8, *_buffers(kr5))
        assert np.linalg.norm(_point_on(kr5, q, link, local) - p1) < 1e-5
    if link == "link_2":  # two joints, a point off both axes: the motion is unique
        np.testing.assert_allclose(q, q_true, atol=1e-4)


def test_seven_axis_arm_follows_the_hand(seven_axis: RobotModel) -> None:
    rng = np.random.default_rng(5)
    q_true = np.full(7, 0.3)
    q = q_true.copy()
    local = np.array([0.05, 0.04, 0.2])
    for _ in range(60):
        p0 = _point_on(seven_axis, q, "link_7", local)
        q_true = q_true + rng.normal(0.0, 0.004, 7)
        p1 = _point_on(seven_axis, q_true, "link_7", local)
        decompose(q, p0.copy(), p1, 0, 7, 50, *_buffers(seven_axis))
        # Cyclic sweeps converge slowly on a nearly straight redundant chain: each frame
        # realises at least 97 % of the displacement, and the point stays within 1 mm.
        residual = np.linalg.norm(_point_on(seven_axis, q, "link_7", local) - p1)
        assert residual < 0.03 * np.linalg.norm(p1 - p0) + 1e-9
        assert residual < 1e-3


def test_prismatic_joint_takes_the_motion_along_its_axis(prismatic_arm: RobotModel) -> None:
    q0 = np.array([0.0, 0.0, 0.0])
    local = np.array([0.0, 0.0, 0.1])
    p0 = _point_on(prismatic_arm, q0, "link_2", local)
    q = q0.copy()
    # link_2 rides on j2 (prismatic along x) after j1 (about z): a pure x push is j2 alone
    decompose(q, p0.copy(), p0 + np.array([0.05, 0.0, 0.0]), 0, 2, 1, *_buffers(prismatic_arm))
    np.testing.assert_allclose(q, [0.0, 0.05, 0.0], atol=1e-12)


def test_limits_clamp_and_pass_the_rest_on(kr5: RobotModel) -> None:
    # A3 starts 1 degree below its upper limit; a push that needs 5 degrees of A3 reaches the
    # limit exactly, flags it, and the remaining motion goes to A2 (the paper would stop).
    q0 = np.radians([0.0, -90.0, 0.0, 0.0, 0.0, 0.0])
    q0[2] = kr5.upper[2] - np.radians(1.0)
    q1 = q0.copy()
    q1[2] += np.radians(5.0)
    local = np.array([0.3, 0.0, 0.0])
    p0 = _point_on(kr5, q0, "link_3", local)
    p1 = _point_on(kr5, q1, "link_3", local)
    q = q0.copy()
    clamped = decompose(q, p0.copy(), p1, 0, 3, 4, *_buffers(kr5))
    assert clamped & (1 << 2)
    assert q[2] == kr5.upper[2]
    assert abs(q[1] - q0[1]) > np.radians(0.5)
    assert np.all(q >= kr5.lower) and np.all(q <= kr5.upper)


def test_paper_single_pass_loses_motion_that_passes_recover(kr5: RobotModel) -> None:
    q0 = np.radians([0.0, -80.0, 80.0, 0.0, 0.0, 0.0])
    q1 = q0 + np.radians([0.0, 1.0, 1.0, 0.0, 0.0, 0.0])
    local = np.array([0.2, 0.05, 0.0])
    p0, p1 = _point_on(kr5, q0, "link_3", local), _point_on(kr5, q1, "link_3", local)
    errs = []
    for passes in (1, 8):
        q = q0.copy()
        decompose(q, p0.copy(), p1, 0, 3, passes, *_buffers(kr5))
        errs.append(np.linalg.norm(_point_on(kr5, q, "link_3", local) - p1))
    assert errs[1] < 1e-6 < errs[0]


def test_solver_first_frame_makes_no_motion_then_follows(kr5: RobotModel) -> None:
    q0 = np.radians([10.0, -80.0, 80.0, 0.0, 30.0, 0.0])
    n = 120
    q_path = q0 + np.linspace(0, 1, n)[:, None] * np.radians([10, -5, 8, 0, 0, 0])
    pts = riding_point(kr5, q_path, "link_3", np.array([0.05, 0.02, 0.0]), np.eye(4))
    cfg = GuideConfig(filter_min_cutoff_hz=1000.0, filter_beta=0.0, dead_band_m=0.0, passes=8)
    solver = GuidanceSolver(kr5, np.eye(4), cfg, q0)
    hands = hands_from_points(frame_times(n), pts)
    # frame 0: the hand's speed is not known yet, so it has not settled: no engagement
    zero = solver.step(int(hands.t_ns[0]), hands.position[0], hands.flags[0])
    assert zero.engaged_link[1] == -1
    first = solver.step(int(hands.t_ns[1]), hands.position[1], hands.flags[1])
    assert first.engaged_link[1] == solver.zones.link_names.index("link_3")
    np.testing.assert_array_equal(first.target_q, q0)   # the paper: no motion yet
    assert [e.kind for e in first.events] == ["engage"]
    rest = solver.run(hands.t_ns[2:], hands.position[2:], hands.flags[2:])
    seg = kr5.link_segment["link_3"]
    np.testing.assert_allclose(rest.target[-1, :seg], q_path[-1, :seg], atol=2e-3)


def test_step_and_run_agree_bit_for_bit(kr5: RobotModel) -> None:
    q0 = np.radians([10.0, -80.0, 80.0, 0.0, 30.0, 0.0])
    n = 90
    q_path = q0 + np.sin(np.linspace(0, 3, n))[:, None] * np.radians([10, -5, 8, 0, 0, 0])
    pts = riding_point(kr5, q_path, "link_2", np.array([0.3, 0.0, 0.05]), np.eye(4))
    pts[40:45] = np.nan
    hands = hands_from_points(frame_times(n), pts)
    cfg = GuideConfig()
    batch = GuidanceSolver(kr5, np.eye(4), cfg, q0).run(hands.t_ns, hands.position,
                                                        hands.flags)
    one = GuidanceSolver(kr5, np.eye(4), cfg, q0)
    stepped = np.array([one.step(int(hands.t_ns[i]), hands.position[i], hands.flags[i]).target_q
                        for i in range(n)])
    np.testing.assert_array_equal(stepped, batch.target)
    assert "tracking_lost" in {e.kind for e in batch.events}
