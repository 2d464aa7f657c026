"""Real time against offline on a shipped session: the same frames give the same targets.

With collision off, the two drivers share everything up to the frame targets (the setup,
the solver, its hooks, the lead bound): the real-time loop solves each frame as it
arrives, the offline driver a block of frames at once. On kr5_push_a1, replayed in real
time, every frame up to
the first release must agree exactly (time, raw joint target, engaged links): there the
target never leads by the bound offline (so no pull-back whose size depends on the wall
clock), and no stop has yet reset the solver at a moment the wall clock picks. After a
release both drivers brake and skip the frames that arrive meanwhile, so the real-time
run records every frame but those, and stops as often, for the same reason. It must also
pass its own limit check.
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
    assert offline.summary["lead"]["reanchors"] == 0
    releases = offline.summary["release_stops"]
    assert releases == 2
    gt = load_ground_truth(SESSIONS / session)
    assert gt is not None
    # in real time: a faster pace moves the hand faster than the robot can follow, and
    # the lead bound would pull the targets back (by how far the wall clock let it lag)
    live = run_realtime(SESSIONS / session, cfg, RealtimeOptions(speed=1.0),
                        base2world=gt.robot_base2world)
    traj, report = live.trajectory, live.report
    assert len(offline.frame_t_ns) == 601
    assert report["frames"] + report["frames_skipped_braking"] == 601
    assert [s["reason"] for s in report["watchdog_stops"]] == ["release"] * releases
    assert traj.summary["release_stops"] == releases and traj.summary["watchdog_stops"] == 0
    assert traj.summary["lead"]["reanchors"] == 0
    first_release = min(e.t_ns for e in offline.events if e.kind == "release")
    m = int(np.count_nonzero(offline.frame_t_ns <= first_release))
    np.testing.assert_array_equal(traj.frame_t_ns[:m], offline.frame_t_ns[:m])
    np.testing.assert_array_equal(traj.frame_link[:m], offline.frame_link[:m])
    np.testing.assert_array_equal(traj.frame_target[:m], offline.frame_target[:m])
    # the targets move the robot: the comparison is not between two resting arms
    assert np.ptp(offline.frame_target[:m, 0]) > np.radians(15.0)
    assert all(v == 0 for k, v in report["safety"].items() if k.endswith("violations"))
