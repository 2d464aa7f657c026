"""Real time against offline on a shipped session: the same frames give the same targets.

With collision off, the two drivers share everything up to the frame targets (the setup,
the solver, its hooks): the real-time loop solves each frame as it arrives, the offline
driver a block of frames at once. On kr5_push_a1 (no watchdog stop offline, so no solver
reset whose moment depends on the wall clock) every frame's time, raw joint target and
engaged links must agree exactly, and the real-time run must pass its own limit check.
"""

from __future__ import annotations

import numpy as np

from hgcli.guidance.realtime import RealtimeOptions, run_realtime
from hgcli.session.artifacts import load_ground_truth
from tests.guidance.test_shipped_trajectories import CASES, SESSIONS, guide_case


def test_realtime_and_offline_give_the_same_frame_targets() -> None:
    session, cfg = CASES["push_joint"]
    assert not cfg.collision.enabled
    offline = guide_case("push_joint")
    assert offline.summary["watchdog_stops"] == 0
    gt = load_ground_truth(SESSIONS / session)
    assert gt is not None
    live = run_realtime(SESSIONS / session, cfg, RealtimeOptions(speed=20.0),
                        base2world=gt.robot_base2world)
    traj = live.trajectory
    assert live.report["frames"] == len(offline.frame_t_ns) == 601
    assert live.report["watchdog_stops"] == []
    np.testing.assert_array_equal(traj.frame_t_ns, offline.frame_t_ns)
    np.testing.assert_array_equal(traj.frame_link, offline.frame_link)
    np.testing.assert_array_equal(traj.frame_target, offline.frame_target)
    # the targets move the robot: the comparison is not between two resting arms
    assert np.ptp(offline.frame_target[:, 0]) > np.radians(15.0)
    assert all(v == 0 for k, v in live.report["safety"].items() if k.endswith("violations"))
