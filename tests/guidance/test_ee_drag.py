"""End-effector drag (DLS IK) checked against the robot's own forward kinematics."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hgcli.guidance.config import GuideConfig
from hgcli.guidance.ee_drag import (
    EeDrag,
    EeDragConfig,
    matrix_from_rotvec,
    rotvec_from_matrix,
)
from hgcli.guidance.hooks import attach_hooks
from hgcli.guidance.offline import run_offline
from hgcli.guidance.pipeline import guide_session
from hgcli.guidance.safety import check_commands
from hgcli.guidance.solver import GuidanceSolver
from hgcli.guidance.zones import build_zones
from hgcli.robot import load_robot
from hgcli.robot.model import RobotModel
from hgcli.session.artifacts import load_ground_truth
from hgcli.sim import SimulateConfig, simulate
from tests.guidance.streams import frame_times, hands_from_points

KR5 = load_robot("kr5_arc")
ZONES = build_zones(KR5, 0.04)
HOME = np.radians([0.0, -90.0, 90.0, 0.0, 45.0, 0.0])


def test_fast_kinematics_match_the_model() -> None:
    drag = EeDrag(KR5, point_in_link=[0.01, 0.02, 0.05])
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = rng.uniform(KR5.lower, KR5.upper)
        p, r, jac = drag.pose_jacobian(q)
        pose = KR5.fk(q)
        assert np.allclose(r, pose[:3, :3], atol=1e-12)
        assert np.allclose(p, pose[:3, :3] @ [0.01, 0.02, 0.05] + pose[:3, 3], atol=1e-12)
        assert np.allclose(jac, KR5.jacobian(q, [0.01, 0.02, 0.05]), atol=1e-12)


def test_rotation_vector_round_trip() -> None:
    rng = np.random.default_rng(2)
    for _ in range(50):
        v = rng.normal(size=3)
        v *= rng.uniform(0.0, np.pi - 1e-3) / np.linalg.norm(v)
        assert np.allclose(rotvec_from_matrix(matrix_from_rotvec(v)), v, atol=1e-9)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_tool_point_converges_to_a_reachable_target(seed: int) -> None:
    rng = np.random.default_rng(seed)
    q_goal = HOME + rng.uniform(-0.3, 0.3, KR5.dof)
    goal = KR5.fk(q_goal)
    start = KR5.fk(HOME)
    drag = EeDrag(KR5, EeDragConfig(max_error_m=1.0, max_error_rad=3.0))
    q = HOME.copy()
    for _ in range(200):
        step = drag.solve(q, goal[:3, 3], goal[:3, :3])
        q = step.q
    reached = KR5.fk(q)
    assert np.linalg.norm(start[:3, 3] - goal[:3, 3]) > 0.05  # a real move
    assert np.linalg.norm(reached[:3, 3] - goal[:3, 3]) < 1e-6
    assert np.linalg.norm(rotvec_from_matrix(reached[:3, :3] @ goal[:3, :3].T)) < 1e-6
    assert KR5.within_limits(q)


def test_drag_follows_the_hand_and_holds_orientation() -> None:
    drag = EeDrag(KR5)
    q = HOME.copy()
    hand0 = np.array([2.0, 0.5, 1.0])  # where the hand is does not matter, only its motion
    drag.engage(q, hand0)
    p0 = KR5.fk(q)
    path = [hand0 + np.array([0.0, 0.002 * k, -0.001 * k]) for k in range(1, 101)]
    for h in path:
        q = drag.step(q, h).q
    for _ in range(10):  # settle on the last target
        q = drag.step(q, path[-1]).q
    p1 = KR5.fk(q)
    assert np.allclose(p1[:3, 3] - p0[:3, 3], path[-1] - hand0, atol=1e-5)
    assert np.allclose(p1[:3, :3], p0[:3, :3], atol=1e-5)


def test_follow_orientation_turns_with_the_hand() -> None:
    drag = EeDrag(KR5, EeDragConfig(orientation="follow"))
    q = HOME.copy()
    hand_p = np.zeros(3)
    drag.engage(q, hand_p, np.eye(3))
    r0 = KR5.fk(q)[:3, :3]
    turn = np.array([0.0, 0.0, 0.2])
    for k in range(1, 41):
        q = drag.step(q, hand_p, matrix_from_rotvec(turn * k / 40)).q
    for _ in range(10):
        q = drag.step(q, hand_p, matrix_from_rotvec(turn)).q
    r1 = KR5.fk(q)[:3, :3]
    assert np.allclose(rotvec_from_matrix(r1 @ r0.T), turn, atol=1e-5)


def test_gain_scales_the_motion() -> None:
    drag = EeDrag(KR5)
    q = HOME.copy()
    drag.engage(q, np.zeros(3))
    p0 = KR5.fk(q)[:3, 3]
    for k in range(1, 51):
        q = drag.step(q, np.array([0.002 * k, 0.0, 0.0]), gain=0.2).q
    for _ in range(10):
        q = drag.step(q, np.array([0.1, 0.0, 0.0]), gain=0.2).q
    assert np.allclose(KR5.fk(q)[:3, 3] - p0, [0.02, 0.0, 0.0], atol=1e-5)


def test_damping_bounds_joint_steps_near_the_elbow_singularity() -> None:
    # Forearm nearly in line with the upper arm, wrist straight: the position Jacobian's
    # smallest singular value is 0.017 (found by a sweep of A3). Undamped pseudo-inverse
    # steps would be |e| / 0.017; damped ones stay within the DLS bound |e| / (2 λ).
    cfg = EeDragConfig(cond_slowdown=1e5, cond_stop=1e6, nullspace_gain=0.0)  # damping alone
    drag = EeDrag(KR5, cfg)
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = np.radians([10.0, -30.0, 8.85, 20.0, 0.0, -30.0]) + rng.normal(0, 1e-4, 6)
        p = drag.point_at(q)
        target_p = p + rng.normal(0, 0.01, 3)
        step = drag.solve(q, target_p, None)
        assert step.damping > 0.9 * cfg.damping_max
        assert np.linalg.norm(step.q - q) <= np.linalg.norm(target_p - p) / (
            2 * step.damping) + 1e-9


def test_the_drag_goes_on_through_the_wrist_singularity() -> None:
    # A5 = 0 lines up A4 and A6 (the shipped sessions start so): orientation loses a
    # direction, the position task does not; the grasped point still follows, the
    # joint steps stay bounded and the held orientation gives only a little.
    drag = EeDrag(KR5)
    q = np.radians([0.0, -90.0, 90.0, 0.0, 0.0, 0.0])
    drag.engage(q)
    start = KR5.fk(q)
    for k in range(1, 76):  # 15 cm forward at 2 mm per frame, then settle
        before = q.copy()
        q = drag.drag(q, np.array([0.002, 0.0, 0.0]) if k <= 75 else None).q
        assert np.linalg.norm(q - before) < 0.3
    for _ in range(20):
        q = drag.drag(q, None).q
    end = KR5.fk(q)
    assert np.allclose(end[:3, 3] - start[:3, 3], [0.15, 0.0, 0.0], atol=1e-3)
    assert np.linalg.norm(rotvec_from_matrix(end[:3, :3] @ start[:3, :3].T)) < 0.05


def test_condition_number_slows_and_stops_toward_the_singularity_only() -> None:
    cfg = EeDragConfig()
    drag = EeDrag(KR5, cfg)
    # Stretching the arm toward full reach (A3 -> the elbow straightens) is a singularity.
    q = np.radians([0.0, -30.0, -5.0, 0.0, 45.0, 0.0])
    scales, conds = [], []
    for _ in range(400):
        p = drag.point_at(q)
        outward = p / np.linalg.norm(p)
        step = drag.solve(q, p + 0.005 * outward, None)
        scales.append(step.scale)
        conds.append(step.cond)
        q = step.q
        if step.scale == 0.0:
            break
    assert scales[0] == 1.0
    assert min(scales) == 0.0  # stopped
    assert conds[-1] >= cfg.cond_stop * 0.95
    assert any(0.0 < s < 1.0 for s in scales)  # slowed before stopping
    # Backing away from the singularity is not slowed.
    p = drag.point_at(q)
    back = drag.solve(q, p - 0.005 * p / np.linalg.norm(p), None)
    assert back.scale == 1.0
    assert np.linalg.norm(back.q - q) > 0


SEVEN_AXIS = """<?xml version="1.0"?>
<robot name="seven">
  <link name="base_link"/>
  {links}
  {joints}
</robot>
"""


def _seven_axis_urdf(tmp_path: Path) -> Path:
    # An iiwa-like arm: alternating z / y axes, 7 revolute joints.
    offsets = [(0, 0, 0.34), (0, 0, 0.0), (0, 0, 0.40), (0, 0, 0.0), (0, 0, 0.40),
               (0, 0, 0.0), (0, 0, 0.126)]
    axes = ["0 0 1", "0 1 0", "0 0 1", "0 -1 0", "0 0 1", "0 1 0", "0 0 1"]
    lim = [2.96, 2.09, 2.96, 2.09, 2.96, 2.09, 3.05]
    links = "".join(f'<link name="link_{i + 1}"/>' for i in range(7)) + '<link name="tool0"/>'
    joints = []
    parent = "base_link"
    for i in range(7):
        x, y, z = offsets[i]
        joints.append(
            f'<joint name="j{i + 1}" type="revolute"><parent link="{parent}"/>'
            f'<child link="link_{i + 1}"/><origin xyz="{x} {y} {z}" rpy="0 0 0"/>'
            f'<axis xyz="{axes[i]}"/><limit lower="{-lim[i]}" upper="{lim[i]}" '
            f'velocity="1.7" effort="100"/></joint>')
        parent = f"link_{i + 1}"
    joints.append('<joint name="tool" type="fixed"><parent link="link_7"/><child link="tool0"/>'
                  '<origin xyz="0 0 0.05" rpy="0 0 0"/></joint>')
    path = tmp_path / "seven.urdf"
    path.write_text(SEVEN_AXIS.format(links=links, joints="".join(joints)))
    return path


def test_nullspace_motion_keeps_the_tool_still_and_leaves_the_limits(tmp_path: Path) -> None:
    robot = load_robot(_seven_axis_urdf(tmp_path))
    assert robot.dof == 7
    drag = EeDrag(robot, EeDragConfig(nullspace_gain=1.0))
    # Base (j1) turned close to its limit; the elbow's self-motion lets it come back.
    q = np.array([2.8, 0.6, 0.3, -1.2, 0.2, 0.8, 0.1])
    start = robot.fk(q)
    margin0 = np.min(np.minimum(q - robot.lower, robot.upper - q))
    drag.engage(q, np.zeros(3))
    for _ in range(300):
        q = drag.step(q, np.zeros(3)).q
    end = robot.fk(q)
    margin1 = np.min(np.minimum(q - robot.lower, robot.upper - q))
    assert np.linalg.norm(end[:3, 3] - start[:3, 3]) < 1e-4
    assert np.linalg.norm(rotvec_from_matrix(end[:3, :3] @ start[:3, :3].T)) < 1e-4
    assert margin1 > margin0 + 0.3
    assert robot.within_limits(q)


def test_joint_at_its_limit_is_held_and_the_rest_of_the_chain_moves() -> None:
    drag = EeDrag(KR5, EeDragConfig(max_error_m=1.0))
    q = HOME.copy()
    q[0] = KR5.upper[0] - 0.011  # A1 just inside its limit margin
    p = drag.point_at(q)
    for _ in range(100):
        step = drag.solve(q, p + np.array([0.0, -0.1, 0.0]), None)
        q = step.q
        assert KR5.within_limits(q)
    assert q[0] <= KR5.upper[0] - drag.cfg.limit_margin_rad + 1e-12


def _speed_oracle(q: np.ndarray, dq: np.ndarray, robot: RobotModel = KR5,
                  points: tuple[np.ndarray, np.ndarray] | None = None) -> float:
    """The fastest point of any link for joint motion ``dq`` (n,) at ``q`` (n,): the
    command generator's own check (speed.max_point_speeds, by default over the zones'
    box corners)."""
    from hgcli.guidance.speed import max_point_speeds

    pts, seg = (ZONES.check_points, ZONES.check_segment) if points is None else points
    return float(max_point_speeds(q[None], dq[None], robot.segment_origins, robot.axes,
                                  robot.is_prismatic, pts, seg)[0])


RAIL_ARM = """<robot name="rail_arm"><link name="base"/><link name="carriage"/>
<link name="upper"/><link name="fore"/><link name="tool0"/>
<joint name="rail" type="prismatic"><parent link="base"/><child link="carriage"/>
<origin xyz="0 0 0.3" rpy="0 0 0.7"/><axis xyz="1 0 0"/>
<limit lower="-1" upper="1" effort="1" velocity="0.5"/></joint>
<joint name="shoulder" type="revolute"><parent link="carriage"/><child link="upper"/>
<origin xyz="0 0 0.2"/><axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="1" velocity="1"/>
</joint>
<joint name="elbow" type="revolute"><parent link="upper"/><child link="fore"/>
<origin xyz="0 0 0.5"/><axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="1" velocity="1"/>
</joint>
<joint name="flange" type="fixed"><parent link="fore"/><child link="tool0"/>
<origin xyz="0.4 0 0"/></joint></robot>"""


@pytest.mark.parametrize("arm", ["kr5", "rail"])
def test_orientation_share_is_the_largest_step_within_the_budget(arm: str,
                                                                 tmp_path: Path) -> None:
    if arm == "kr5":
        robot, pts, seg = KR5, ZONES.check_points, ZONES.check_segment
    else:  # a prismatic joint too, and points anywhere on the moving segments
        (tmp_path / "rail.urdf").write_text(RAIL_ARM)
        robot = load_robot(tmp_path / "rail.urdf")
        gen = np.random.default_rng(5)
        pts = gen.uniform(-0.3, 0.3, (12, 3))
        seg = gen.integers(1, robot.dof + 1, 12)
    drag = EeDrag(robot, speed_points=(pts, seg), speed_budget_m_s=1.0)
    rng = np.random.default_rng(4)
    seen = {"partial": 0, "full": 0, "none": 0}
    lo, hi = np.maximum(robot.lower, -3.0), np.minimum(robot.upper, 3.0)
    for _ in range(200):
        q = rng.uniform(lo, hi)
        dq_p = rng.normal(0.0, 0.003, robot.dof)
        d_o = rng.normal(0.0, 0.02, robot.dof)
        budget = float(rng.uniform(0.002, 0.02))
        drag.pose_jacobian(q)
        alpha = drag._speed_share(drag.frames, dq_p, d_o, budget)

        def fastest(dq: np.ndarray, q: np.ndarray = q) -> float:
            return _speed_oracle(q, dq, robot, (pts, seg))

        if fastest(dq_p) >= budget:
            assert alpha == 0.0
            seen["none"] += 1
            continue
        assert 0.0 <= alpha <= 1.0
        assert fastest(dq_p + alpha * d_o) <= budget * (1 + 1e-9)
        if alpha < 1.0:  # the largest such step: the fastest point sits at the budget
            assert fastest(dq_p + alpha * d_o) == pytest.approx(budget, rel=1e-9)
            seen["partial"] += 1
        else:
            seen["full"] += 1
    assert min(seen.values()) > 5, seen


def _sideways_drag(budget: float | None) -> tuple[float, float, np.ndarray]:
    """The drag-tool scenario's second leg, 15 cm to the side at 150 mm/s (30 Hz), from the
    KR 5's home (A5 = 0: holding the tool's orientation while A1 turns needs a wrist flip).
    Returns the fastest link point (m/s) and the largest tool error (m) over the frames,
    and the final joint values."""
    drag = EeDrag(KR5, speed_points=(ZONES.check_points, ZONES.check_segment),
                  speed_budget_m_s=budget)
    q = np.radians([0.0, -90.0, 90.0, 0.0, 0.0, 0.0])
    drag.engage(q)
    p0 = drag.point_at(q)
    dt = 1.0 / 30.0
    fastest, worst = 0.0, 0.0
    for k in range(60):
        before = q.copy()
        q = drag.drag(q, np.array([0.0, 0.005, 0.0]) if k < 30 else None, dt_s=dt).q
        fastest = max(fastest, _speed_oracle(before, (q - before) / dt))
        if k < 30:
            worst = max(worst, float(np.linalg.norm(drag.point_at(q) - drag.target_p)))
    assert np.allclose(drag.point_at(q) - p0, [0.0, 0.15, 0.0], atol=1e-3)
    return fastest, worst, q


def test_orientation_never_asks_for_more_link_speed_than_its_budget() -> None:
    # Without a budget the wrist flip moves link corners far faster than the 250 mm/s
    # limit, and the command generator then slows the whole motion: measured on the
    # drag-tool sessions, the tool 5 cm behind the hand (bench/realtime_ee_drag.py).
    unbudgeted, _, _ = _sideways_drag(None)
    assert unbudgeted > 0.25
    planned = 0.9 * 0.25
    fastest, worst, q = _sideways_drag(planned)
    share = EeDragConfig().orientation_speed_share
    assert fastest <= share * planned * 1.02   # first order: the exact motion differs a hair
    assert worst < 1e-3                          # the grasped point keeps up all the while
    # and the held orientation catches up once the hand stops
    start = KR5.fk(np.radians([0.0, -90.0, 90.0, 0.0, 0.0, 0.0]))
    drag = EeDrag(KR5)
    drag.engage(q)
    drag.target_r = start[:3, :3]
    for _ in range(200):
        q = drag.solve(q, drag.target_p, drag.target_r).q  # type: ignore[arg-type]
    assert np.linalg.norm(rotvec_from_matrix(KR5.fk(q)[:3, :3] @ start[:3, :3].T)) < 1e-3


def test_drag_tool_session_without_tracking_error_meets_the_fidelity_targets(
        tmp_path: Path) -> None:
    # The simulator's ground truth: no tracking noise or faults (the 40 ms latency stays),
    # so what is left is the drag's own error; the targets are median <= 5 mm and
    # p95 <= 15 mm. Before the orientation's speed budget: 2.1 / 37.7 mm.
    out = simulate(SimulateConfig(scenario="drag-tool", seed_rng=1, hand_noise_m=0.0,
                                  hand_jitter_m=0.0, invalid_joint_fraction=0.0,
                                  dropout_rate_per_min=0.0, long_dropout_rate_per_min=0.0,
                                  glitch_rate_per_min=0.0), tmp_path / "drag")
    gt = load_ground_truth(out)
    assert gt is not None
    traj = guide_session(out, GuideConfig(mode="ee"), base2world=gt.robot_base2world)
    fid = traj.summary["fidelity"]
    assert fid["engaged_frames"] > 200
    assert fid["median_m"] <= 0.005, fid
    assert fid["p95_m"] <= 0.015, fid
    assert 0.9 <= fid["motion_realised"] <= 1.1, fid
    assert all(v == 0 for k, v in traj.summary["safety"].items() if k.endswith("violations"))


SAFETY_STARTS = (np.radians([10.0, -80.0, 80.0, 0.0, 30.0, 0.0]),
                 np.radians([0.0, -90.0, 90.0, 0.0, 0.0, 0.0]))   # A5 = 0: the wrist flip


@st.composite
def tool_streams(draw: st.DrawFn) -> tuple[int, np.ndarray]:
    """A start configuration and a hand that starts on the wrist and then pushes, darts,
    sways across, or walks, with teleports and dropouts."""
    start = draw(st.integers(0, len(SAFETY_STARTS) - 1))
    n = draw(st.integers(30, 120))
    rng = np.random.default_rng(draw(st.integers(0, 2**31 - 1)))
    t = np.arange(n) / 60.0
    p0 = KR5.link_pose(SAFETY_STARTS[start], "link_6")[:3, 3]
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    kind = draw(st.sampled_from(["push", "fast", "brisk", "sway", "walk"]))
    if kind == "push":
        pts = p0 + np.outer(t, direction * draw(st.floats(0.05, 0.3)))
    elif kind == "fast":      # far faster than the robot may go
        pts = p0 + np.outer(t, direction * 2.5)
    elif kind == "brisk":     # just below the release speed
        pts = p0 + np.outer(t, direction * 0.29)
    elif kind == "sway":      # sideways and back: A1 turns, the held wrist has to flip
        pts = p0 + np.outer(np.sin(2 * np.pi * 0.7 * t), [0.0, 0.12, 0.0])
    else:
        pts = p0 + np.cumsum(rng.normal(0, 0.008, (n, 3)), axis=0)
    for _ in range(draw(st.integers(0, 2))):   # teleports
        pts[int(rng.integers(1, n)):] += rng.normal(0, 0.3, 3)
    for _ in range(draw(st.integers(0, 2))):   # dropouts
        i = int(rng.integers(1, n))
        pts[i:i + int(rng.integers(1, 20))] = np.nan
    return start, pts


@settings(max_examples=int(os.environ.get("HG_EE_SAFETY_EXAMPLES", "150")), deadline=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(tool_streams())
def test_drag_commands_never_break_a_limit(case: tuple[int, np.ndarray]) -> None:
    start, pts = case
    q0 = SAFETY_STARTS[start]
    cfg = GuideConfig(mode="ee")
    solver = GuidanceSolver(KR5, np.eye(4), cfg, q0)
    attach_hooks(solver, cfg)
    res = run_offline(KR5, np.eye(4), cfg, hands_from_points(frame_times(len(pts)), pts), q0,
                      solver=solver)
    report = check_commands(KR5, solver.zones, cfg, res.position.copy(), res.velocity,
                            res.acceleration)
    assert report.ok, report.to_dict()


@pytest.mark.parametrize("share", [-0.1, 1.5, float("nan")])
def test_an_orientation_speed_share_outside_0_to_1_is_refused(share: float) -> None:
    from hgcli.errors import ConfigError

    with pytest.raises(ConfigError, match="orientation_speed_share"):
        GuideConfig(mode="ee", ee=EeDragConfig(orientation_speed_share=share)).validate()
