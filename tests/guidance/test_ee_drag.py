"""End-effector drag (DLS IK) checked against the robot's own forward kinematics."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hgcli.guidance.ee_drag import (
    EeDrag,
    EeDragConfig,
    matrix_from_rotvec,
    rotvec_from_matrix,
)
from hgcli.robot import load_robot

KR5 = load_robot("kr5_arc")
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
