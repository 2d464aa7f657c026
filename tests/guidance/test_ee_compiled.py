"""The compiled end-effector drag against its numpy oracle (EeDrag(compiled=False)).

Both take the same inputs; the kernel must give the same joint step, statistics, held
joints and moved target to float noise, on configurations chosen to reach every branch:
random, near the KR 5's A5 = 0 wrist, near the stretched elbow (the slow-down and stop),
at joint limits (held joints and the re-solve), with and without the orientation's speed
budget, follow and hold, position only (null-space motion on the KR 5), two iterations,
a redundant 7-axis arm, an arm with a prismatic joint and a two-joint arm.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from hgcli.guidance.ee_drag import EeDrag, EeDragConfig, EeStep, matrix_from_rotvec
from hgcli.guidance.zones import build_zones
from hgcli.robot import load_robot
from hgcli.robot.model import RobotModel
from tests.guidance.conftest import chain_urdf

TOL = 1e-9
SPEED_BUDGET_M_S = 0.225


@pytest.fixture(scope="module")
def two_axis(tmp_path_factory: pytest.TempPathFactory) -> RobotModel:
    """Fewer joints than position rows: the SVDs have two singular values, not three."""
    joints = [("revolute", "0 0 0.1", "0 0 0", "0 0 1"),
              ("revolute", "0 0 0.3", "0 0 0", "0 1 0")]
    return load_robot(chain_urdf(tmp_path_factory.mktemp("arm2") / "arm2.urdf", joints))


def _pair(robot: RobotModel, cfg: EeDragConfig, budget: bool,
          point: np.ndarray | None = None) -> tuple[EeDrag, EeDrag]:
    zones = build_zones(robot, 0.04)
    kw = {"speed_points": (zones.check_points, zones.check_segment),
          "speed_budget_m_s": SPEED_BUDGET_M_S} if budget else {}
    return (EeDrag(robot, cfg, point_in_link=point, compiled=True, **kw),  # type: ignore[arg-type]
            EeDrag(robot, cfg, point_in_link=point, compiled=False, **kw))  # type: ignore[arg-type]


def _same(a: EeStep, b: EeStep) -> None:
    np.testing.assert_allclose(a.q, b.q, rtol=0, atol=TOL)
    assert np.array_equal(a.limited, b.limited)
    assert a.scale == pytest.approx(b.scale, abs=TOL)
    assert a.damping == pytest.approx(b.damping, abs=TOL)
    assert a.error_m == pytest.approx(b.error_m, abs=TOL)
    assert a.sigma_min == pytest.approx(b.sigma_min, abs=TOL)
    if np.isfinite(b.cond):
        assert a.cond == pytest.approx(b.cond, rel=1e-6)
    else:
        assert a.cond > 1e9


def _configuration(robot: RobotModel, kind: str, rng: np.random.Generator) -> np.ndarray:
    lo, hi = np.maximum(robot.lower, -3.0), np.minimum(robot.upper, 3.0)
    q = rng.uniform(lo + 0.05, hi - 0.05)
    if kind == "wrist" and robot.dof == 6:        # the KR 5's A5 = 0: A4 and A6 in line
        q[4] = rng.normal(0.0, 1e-3)
    elif kind == "stretched" and robot.dof == 6:  # elbow nearly straight: κ in 20 .. 60+
        q[1] = np.radians(rng.uniform(-60.0, -10.0))
        q[2] = np.radians(rng.uniform(2.0, 12.0))     # κ peaks near 85 at A3 = 9°
        q[4] = rng.normal(0.0, 0.05)                   # with the wrist straight
    elif kind == "limit":                          # a joint inside its margin or just out
        k = int(rng.integers(robot.dof))
        side = rng.integers(2)
        q[k] = (robot.lower[k] + rng.uniform(0.0, 0.02) if side == 0
                else robot.upper[k] - rng.uniform(0.0, 0.02))
    return q


def _target(drag: EeDrag, q: np.ndarray, rng: np.random.Generator
            ) -> tuple[np.ndarray, np.ndarray]:
    p, r, _ = drag.pose_jacobian(q)
    tp = p + rng.normal(0.0, rng.choice([0.002, 0.01, 0.04]), 3)
    tr = matrix_from_rotvec(rng.normal(0.0, rng.choice([0.01, 0.1, 0.3]), 3)) @ r
    return tp, tr


@pytest.mark.parametrize("robot_name", ["kr5", "seven_axis", "prismatic_arm", "two_axis"])
def test_solve_matches_the_numpy_oracle(robot_name: str, request: pytest.FixtureRequest
                                        ) -> None:
    robot: RobotModel = request.getfixturevalue(robot_name)
    rng = np.random.default_rng(11)
    seen = {"slowed": 0, "stopped": 0, "held": 0}
    cases = 0
    for cfg in (EeDragConfig(), EeDragConfig(iterations=2, nullspace_gain=1.0)):
        for budget in (False, True):
            compiled, oracle = _pair(robot, cfg, budget, rng.normal(0, 0.05, 3))
            for kind in ("random", "wrist", "stretched", "limit"):
                for _ in range(12):
                    q = _configuration(robot, kind, rng)
                    tp, tr = _target(oracle, q, rng)
                    for rot in (tr, None):   # position only: null-space motion on the KR 5
                        dt = float(rng.choice([1 / 60, 1 / 250]))
                        a = compiled.solve(q, tp, rot, dt_s=dt)
                        b = oracle.solve(q, tp, rot, dt_s=dt)
                        _same(a, b)
                        cases += 1
                        seen["slowed"] += 0.0 < b.scale < 1.0
                        seen["stopped"] += b.scale == 0.0
                        seen["held"] += bool(np.any(b.limited))
    assert cases == 2 * 2 * 4 * 12 * 2
    assert seen["held"] > 10, seen
    if robot_name == "kr5":
        assert seen["slowed"] > 3 and seen["stopped"] > 3, seen


@pytest.mark.parametrize("orientation", ["hold", "follow"])
def test_drag_sequences_match_the_numpy_oracle(orientation: str, kr5: RobotModel) -> None:
    # Frame by frame through the wrist singularity and toward the limits, with the hand
    # turning (follow), gain, slipping targets and the speed budget; both are given the
    # oracle's joints each frame, so a difference cannot hide in diverging paths.
    cfg = EeDragConfig(orientation=orientation)  # type: ignore[arg-type]
    compiled, oracle = _pair(kr5, cfg, budget=True)
    _, unbudgeted = _pair(kr5, cfg, budget=False)
    rng = np.random.default_rng(12)
    cut, slipped = 0, 0
    for start in (np.radians([0.0, -90.0, 90.0, 0.0, 0.0, 0.0]),
                  np.radians([160.0, -60.0, 60.0, 170.0, 20.0, -80.0]),
                  rng.uniform(kr5.lower + 0.1, kr5.upper - 0.1)):
        q = start.copy()
        hand_r = matrix_from_rotvec(rng.normal(0, 0.5, 3))
        for drag in (compiled, oracle, unbudgeted):
            drag.engage(q, hand_r=hand_r)
        velocity = rng.normal(0, 0.004, 3)
        turn = rng.normal(0, 0.03, 3)
        for k in range(150):
            if k % 30 == 0:
                velocity = rng.normal(0, 0.004, 3) * (8.0 if k == 60 else 1.0)  # a dart
                turn = rng.normal(0, 0.03, 3)
            hand_r = matrix_from_rotvec(turn) @ hand_r
            delta = None if k % 17 == 16 else velocity
            gain = 0.5 if k >= 120 else 1.0
            dt = float(rng.choice([1 / 60, 1 / 30]))
            a = compiled.drag(q, delta, hand_r, gain=gain, dt_s=dt)
            unbudgeted.target_p, unbudgeted.target_r = oracle.target_p, oracle.target_r
            unbudgeted._hand_r = oracle._hand_r
            free = unbudgeted.drag(q, delta, hand_r, gain=gain, dt_s=dt)
            b = oracle.drag(q, delta, hand_r, gain=gain, dt_s=dt)
            _same(a, b)
            assert compiled.target_p is not None and oracle.target_p is not None
            assert compiled.target_r is not None and oracle.target_r is not None
            np.testing.assert_allclose(compiled.target_p, oracle.target_p, atol=TOL)
            np.testing.assert_allclose(compiled.target_r, oracle.target_r, atol=TOL)
            cut += bool(np.max(np.abs(free.q - b.q)) > 1e-6)
            slipped += b.error_m > cfg.max_error_m * 0.99
            q = b.q
    assert cut > 20, cut          # the speed budget took part
    assert slipped > 0            # and so did the slip of the target


def test_one_compiled_signature_serves_every_call(kr5: RobotModel,
                                                 seven_axis: RobotModel) -> None:
    # The hook compiles (or loads) the kernel when it is built; a live frame must then never
    # compile again, which it would if any call passed other argument types.
    from hgcli.guidance import ee_kernels
    from hgcli.guidance.ee_drag import EeDragHook

    kernels: Any = ee_kernels   # numba dispatchers: typed as the plain functions

    def compiled_signatures() -> tuple[int, int]:
        return len(kernels.drag_step.signatures), len(kernels.grasp_pose.signatures)

    zones = build_zones(kr5, 0.04)
    EeDragHook(kr5, EeDragConfig(), zones.link_names, np.eye(4))
    assert compiled_signatures() == (1, 1)
    q = np.radians([0.0, -90.0, 90.0, 0.0, 30.0, 0.0])
    for robot, q0 in ((kr5, q), (seven_axis, np.full(7, 0.3))):
        for orientation in ("hold", "follow"):
            for budget in (False, True):
                drag, _ = _pair(robot, EeDragConfig(orientation=orientation), budget)
                drag.engage(list(q0), hand_p=[0, 0, 0], hand_r=np.eye(3).T)
                drag.step(q0, np.full(3, 0.002), np.eye(3)[::-1], gain=1)
                drag.drag(q0, None, None, dt_s=1 / 60)
                drag.solve(q0, drag.point_at(q0), None)
    assert compiled_signatures() == (1, 1)
