"""The compiled solver against the plain numpy version of the same algorithm."""

from __future__ import annotations

import numpy as np
import pytest

from hgcli.guidance.config import GuideConfig
from hgcli.guidance.solver import GuidanceSolver
from hgcli.robot.model import RobotModel
from tests.guidance.reference import reference
from tests.guidance.streams import frame_times, hands_from_points, riding_point


@pytest.mark.parametrize("seed", range(8))
def test_kernel_matches_the_numpy_reference(kr5: RobotModel, seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = 240
    q0 = np.radians([10.0, -80.0, 80.0, 0.0, 30.0, 0.0])
    t = np.arange(n) / 60.0
    amp = np.radians(rng.uniform(-8, 8, 6)) * np.array([1, 1, 1, 0, 1, 0])
    q_path = q0 + np.sin(2 * np.pi * t / rng.uniform(3, 8))[:, None] * amp
    link = ["link_2", "link_3", "link_5"][seed % 3]
    pts = riding_point(kr5, q_path, link, rng.uniform(-0.05, 0.05, 3), np.eye(4))
    pts += rng.normal(0, 0.001, pts.shape)
    for _ in range(2):   # teleports: the hand lets go and comes back
        i = int(rng.integers(20, n - 40))
        pts[i:i + 30] += np.array([0.0, 0.0, 0.8])
    for longest in (6, 40):   # dropouts: short ones resume the link, long ones do not
        i = int(rng.integers(20, n - 40))
        pts[i:i + int(rng.integers(1, longest))] = np.nan
    hands = hands_from_points(frame_times(n), pts)
    cfg = GuideConfig()
    solver = GuidanceSolver(kr5, np.eye(4), cfg, q0)
    batch = solver.run(hands.t_ns, hands.position, hands.flags)
    want = reference(kr5, solver.zones, cfg, q0, hands, n)
    assert (batch.link[:, 1] >= 0).mean() > 0.3
    np.testing.assert_allclose(batch.target, want, atol=1e-9)
    kinds = {e.kind for e in batch.events}
    assert "tracking_lost" in kinds
