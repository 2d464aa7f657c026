"""Forward kinematics and Jacobians against published figures and independent oracles."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hgcli.robot import load_robot
from tests.robot.urdfs import seven_axis_fk_oracle, write_seven_axis

# ../shared/reference/kr5_arc.md: tool0 in base_link for joint values in degrees.
PUBLISHED_TOOL0 = [
    ((0, 0, 0, 0, 0, 0), (1.515, 0.0, 0.520)),
    ((0, -90, 0, 0, 0, 0), (0.060, 0.0, 1.735)),
    ((0, -90, 90, 0, 0, 0), (0.915, 0.0, 1.120)),
    ((30, -60, 45, 20, -30, 60), (0.9885, -0.548, 1.274)),
]
# Link frames at zero pose, in base_link (same reference).
PUBLISHED_ZERO_FRAMES = {
    "link_1": (0, 0, 0.4), "link_2": (0.18, 0, 0.4), "link_3": (0.78, 0, 0.4),
    "link_4": (0.78, 0, 0.52), "link_5": (1.4, 0, 0.52), "link_6": (1.4, 0, 0.52),
    "flange": (1.515, 0, 0.52), "tool0": (1.515, 0, 0.52),
}


@pytest.fixture(scope="module")
def kr5():  # type: ignore[no-untyped-def]
    return load_robot("kr5_arc")


@pytest.mark.parametrize(("deg", "xyz"), PUBLISHED_TOOL0)
def test_kr5_tool0_matches_published_poses(kr5, deg, xyz) -> None:  # type: ignore[no-untyped-def]
    pose = kr5.fk(np.radians(deg))
    np.testing.assert_allclose(pose[:3, 3], xyz, atol=1e-3)


def test_kr5_link_frames_at_zero(kr5) -> None:  # type: ignore[no-untyped-def]
    poses = kr5.link_poses(np.zeros(6))
    for link, xyz in PUBLISHED_ZERO_FRAMES.items():
        np.testing.assert_allclose(poses[link][:3, 3], xyz, atol=1e-6, err_msg=link)


def test_kr5_chain_names_limits_and_speeds(kr5) -> None:  # type: ignore[no-untyped-def]
    assert kr5.joint_names == tuple(f"joint_a{i}" for i in range(1, 7))
    assert (kr5.base_link, kr5.tip_link) == ("base_link", "tool0")
    np.testing.assert_allclose(np.degrees(kr5.upper), [155, 65, 158, 350, 130, 350], atol=0.01)
    np.testing.assert_allclose(np.degrees(kr5.lower), [-155, -180, -15, -350, -130, -350],
                               atol=0.01)
    np.testing.assert_allclose(np.degrees(kr5.max_velocity), [154, 154, 228, 343, 384, 721],
                               atol=0.01)
    # Documented in kr5_arc.limits.toml: top speed within 0.5 s, jerk 10 x acceleration.
    np.testing.assert_allclose(kr5.max_acceleration, 2 * kr5.max_velocity, rtol=1e-4)
    np.testing.assert_allclose(kr5.max_jerk, 10 * kr5.max_acceleration, rtol=1e-4)


def test_positive_a1_turns_clockwise_from_above(kr5) -> None:  # type: ignore[no-untyped-def]
    tip = kr5.fk(np.radians([30, -90, 90, 0, 0, 0]))[:3, 3]
    assert tip[1] < -0.1  # clockwise seen from +z: the tool swings to -y


def test_batched_fk_equals_one_by_one(kr5) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(1)
    q = rng.uniform(kr5.lower, kr5.upper, size=(50, 6))
    batch = kr5.fk(q)
    assert batch.shape == (50, 4, 4)
    for i in range(0, 50, 7):
        np.testing.assert_allclose(batch[i], kr5.fk(q[i]), atol=1e-12)
    grid = kr5.fk(q.reshape(5, 10, 6))
    np.testing.assert_allclose(grid.reshape(50, 4, 4), batch, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-2.0, 2.0), min_size=6, max_size=6),
       st.sampled_from(["link_2", "link_3", "link_5", "tool0"]))
def test_jacobian_matches_finite_differences(q, link) -> None:  # type: ignore[no-untyped-def]
    robot = load_robot("kr5_arc")
    qa = np.asarray(q)
    point = np.array([0.05, -0.02, 0.1])
    jac = robot.jacobian(qa, point, link)

    def world_point(qq: np.ndarray) -> np.ndarray:
        pose = robot.link_pose(qq, link)
        out: np.ndarray = pose[:3, :3] @ point + pose[:3, 3]
        return out

    eps = 1e-6
    numeric = np.stack([(world_point(qa + eps * e) - world_point(qa - eps * e)) / (2 * eps)
                        for e in np.eye(6)], axis=1)
    np.testing.assert_allclose(jac[:3], numeric, atol=1e-6)
    # Angular part: joints beyond the link do not move it.
    moving = robot.link_segment[link]
    assert np.all(jac[:, moving:] == 0)


def test_seven_axis_arm_fk_against_independent_oracle(tmp_path: Path) -> None:
    robot = load_robot(write_seven_axis(tmp_path))
    assert robot.dof == 7 and robot.tip_link == "tool0"
    rng = np.random.default_rng(7)
    for q in rng.uniform(robot.lower, robot.upper, size=(20, 7)):
        np.testing.assert_allclose(robot.fk(q)[:3, 3], seven_axis_fk_oracle(q), atol=1e-9)


def test_seven_axis_jacobian_and_primitive_meshes(tmp_path: Path) -> None:
    from hgcli.robot.meshes import link_meshes, sample_surface

    robot = load_robot(write_seven_axis(tmp_path))
    q = np.full(7, 0.3)
    jac = robot.jacobian(q)
    assert jac.shape == (6, 7)
    assert np.linalg.matrix_rank(jac) == 6
    meshes = link_meshes(robot, "collision")
    assert set(meshes) == {"base", "l1", "l2", "l3", "l4", "l5", "l6", "l7"}
    # A cylinder r=0.05 h=0.1 has volume pi r^2 h.
    assert meshes["l3"].volume == pytest.approx(np.pi * 0.05**2 * 0.1, rel=0.02)
    pts, normals, owner = sample_surface(robot, q, 2000, kind="visual", seed=3)
    assert pts.shape == (2000, 3) and owner.max() < len(robot.link_names)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-9)


def test_prismatic_joint_moves_along_its_axis(tmp_path: Path) -> None:
    urdf = tmp_path / "slide.urdf"
    urdf.write_text(
        '<robot name="slide"><link name="base"/><link name="carriage"/><link name="tool0"/>'
        '<joint name="rail" type="prismatic"><parent link="base"/><child link="carriage"/>'
        '<origin xyz="0 0 0.5" rpy="0 0 1.5707963267948966"/><axis xyz="1 0 0"/>'
        '<limit lower="0" upper="2" effort="1" velocity="0.5"/></joint>'
        '<joint name="spin" type="continuous"><parent link="carriage"/><child link="tool0"/>'
        '<origin xyz="0.1 0 0"/><axis xyz="0 0 1"/><limit effort="1" velocity="1"/></joint>'
        "</robot>"
    )
    robot = load_robot(urdf)
    assert robot.is_prismatic.tolist() == [True, False]
    assert np.isinf(robot.upper[1])
    # The rail's x axis is base y (rotated 90 deg about z): 1.2 m along it, then 0.1 m more.
    np.testing.assert_allclose(robot.fk([1.2, 0.0])[:3, 3], [0.0, 1.3, 0.5], atol=1e-12)
    np.testing.assert_allclose(robot.jacobian([1.2, 0.0])[:3, 0], [0.0, 1.0, 0.0], atol=1e-12)
