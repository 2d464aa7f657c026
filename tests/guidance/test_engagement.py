"""Engagement: the two-hands rule, pinch hysteresis, settling, and the solver's hooks."""

from __future__ import annotations

import numpy as np

from hgcli.guidance.config import GuideConfig
from hgcli.guidance.solver import EeRequest, GuidanceSolver
from hgcli.robot.model import RobotModel
from hgcli.session.artifacts import Event
from hgcli.session.model import INDEX_TIP, THUMB_TIP
from tests.guidance.streams import frame_times, hands_from_points, riding_point

Q0 = np.radians([10.0, -80.0, 80.0, 0.0, 30.0, 0.0])
EXACT = GuideConfig(filter_min_cutoff_hz=1000.0, filter_beta=0.0, dead_band_m=0.0, passes=8)


def _point(robot: RobotModel, q: np.ndarray, link: str, local: np.ndarray) -> np.ndarray:
    pose = robot.link_pose(q, link)
    return pose[:3, :3] @ local + pose[:3, 3]


def test_a_hand_holding_a_link_pins_its_joints(kr5: RobotModel) -> None:
    n = 90
    still = np.tile(_point(kr5, Q0, "link_2", np.array([0.35, 0.0, 0.08])), (n, 1))
    # the right hand rides link_3 as if A2 and A3 moved; the left hand holds link_2 still
    q_path = Q0 + np.linspace(0, 1, n)[:, None] * np.radians([0, -5, 10, 0, 0, 0])
    moving = riding_point(kr5, q_path, "link_3", np.array([0.1, 0.0, 0.05]), np.eye(4))
    held = hands_from_points(frame_times(n), moving, hand=1, other=still)
    alone = hands_from_points(frame_times(n), moving, hand=1)
    solver = GuidanceSolver(kr5, np.eye(4), EXACT, Q0)
    names = solver.zones.link_names
    batch = solver.run(held.t_ns, held.position, held.flags)
    assert names[batch.link[-1, 0]] == "link_2" and names[batch.link[-1, 1]] == "link_3"
    # held: A1 and A2 (which move link_2) stay exactly; A3 alone follows the hand
    np.testing.assert_array_equal(batch.target[:, :2], np.tile(Q0[:2], (n, 1)))
    assert batch.target[-1, 2] - Q0[2] > np.radians(1.0)
    # alone: A2 takes its share and the point follows the hand to a millimetre
    free = GuidanceSolver(kr5, np.eye(4), EXACT, Q0).run(alone.t_ns, alone.position,
                                                         alone.flags)
    assert abs(free.target[-1, 1] - Q0[1]) > np.radians(2.0)
    local = np.array([0.1, 0.0, 0.05])
    got = _point(kr5, free.target[-1], "link_3", local)
    assert np.linalg.norm(got - moving[-1]) < 1e-3


def test_both_hands_on_one_link_first_and_average(kr5: RobotModel) -> None:
    n = 60
    q_path = Q0 + np.linspace(0, 1, n)[:, None] * np.radians([6, -4, 5, 0, 0, 0])
    a = riding_point(kr5, q_path, "link_3", np.array([0.1, 0.0, 0.05]), np.eye(4))
    b = riding_point(kr5, q_path, "link_3", np.array([0.3, 0.0, 0.05]), np.eye(4))
    still = np.tile(b[0], (n, 1))
    # first: the left hand (0) engages first and holds still: the right hand's push is
    # ignored
    hands = hands_from_points(frame_times(n), a, hand=1, other=still)
    # make the left hand engage a frame earlier: the right hand appears at frame 1
    hands.position[0, 1] = np.nan
    hands.flags[0, 1] = 0
    first = GuidanceSolver(kr5, np.eye(4), EXACT, Q0).run(hands.t_ns, hands.position,
                                                          hands.flags)
    np.testing.assert_allclose(first.target[-1], Q0, atol=1e-12)
    # average: both hands ride the link: the link follows them
    both = hands_from_points(frame_times(n), a, hand=1, other=b)
    cfg = GuideConfig(**{**EXACT.__dict__, "two_hands": "average"})
    avg = GuidanceSolver(kr5, np.eye(4), cfg, Q0).run(both.t_ns, both.position, both.flags)
    got = _point(kr5, avg.target[-1], "link_3", np.array([0.2, 0.0, 0.05]))
    want = _point(kr5, q_path[-1], "link_3", np.array([0.2, 0.0, 0.05]))
    assert np.linalg.norm(got - want) < 2e-3


def test_pinch_engages_with_hysteresis(kr5: RobotModel) -> None:
    n = 40
    p = np.tile(_point(kr5, Q0, "link_3", np.array([0.1, 0.0, 0.05])), (n, 1))
    hands = hands_from_points(frame_times(n), p)
    gap = np.full(n, 0.05)       # open
    gap[5:15] = 0.01             # pinch (below 2 cm)
    gap[15:25] = 0.03            # between on and off: still pinching
    gap[25:] = 0.04              # above 3.5 cm: released
    hands.position[:, 1, THUMB_TIP] = hands.position[:, 1, INDEX_TIP] + np.stack(
        [gap, np.zeros(n), np.zeros(n)], axis=1).astype(np.float32)
    cfg = GuideConfig(engage="pinch", control_point="index_tip")
    batch = GuidanceSolver(kr5, np.eye(4), cfg, Q0).run(hands.t_ns, hands.position,
                                                        hands.flags)
    engaged = batch.link[:, 1] >= 0
    assert not engaged[:5].any()
    assert engaged[6:25].all()
    assert not engaged[25:].any()
    assert [e.kind for e in batch.events] == ["engage", "release"]


def test_a_sweeping_hand_does_not_engage_until_it_settles(kr5: RobotModel) -> None:
    # A hand sweeps across link_3's zone at 1 m/s and stops on it: with the settling rule
    # the sweep moves nothing (only the filter's last few millimetres of catching up);
    # without it (engage at any speed) the sweep drags the link along.
    n = 60
    target = _point(kr5, Q0, "link_3", np.array([0.1, 0.0, 0.05]))
    t = np.arange(n) / 60.0
    p = target + np.outer(np.clip(0.5 - t, 0.0, None), [0.0, 1.0, 0.0])
    hands = hands_from_points(frame_times(n), p)
    moved = []
    for speed in (0.1, 100.0):
        cfg = GuideConfig(engage_speed_m_s=speed, release_speed_m_s=max(0.3, 2 * speed))
        batch = GuidanceSolver(kr5, np.eye(4), cfg, Q0).run(hands.t_ns, hands.position,
                                                            hands.flags)
        moved.append(float(np.abs(batch.target[-1] - Q0).max()))
        if speed == 0.1:
            first = int(np.flatnonzero(batch.link[:, 1] >= 0)[0])
            assert t[first] >= 0.4
    assert moved[0] < 0.1 * moved[1]


def test_gain_provider_and_end_effector_hook(kr5: RobotModel) -> None:
    n = 60
    q_path = Q0 + np.linspace(0, 1, n)[:, None] * np.radians([0, 0, 6, 0, 0, 0])
    p = riding_point(kr5, q_path, "link_3", np.array([0.1, 0.0, 0.05]), np.eye(4))
    hands = hands_from_points(frame_times(n), p)

    def half(t_ns: np.ndarray, position: np.ndarray, flags: np.ndarray) -> np.ndarray:
        return np.full(len(t_ns), 0.5)

    full = GuidanceSolver(kr5, np.eye(4), EXACT, Q0).run(hands.t_ns, hands.position,
                                                         hands.flags)
    halved = GuidanceSolver(kr5, np.eye(4), EXACT, Q0, gain=half).run(
        hands.t_ns, hands.position, hands.flags)
    np.testing.assert_allclose(halved.target[-1, 2] - Q0[2],
                               0.5 * (full.target[-1, 2] - Q0[2]), rtol=0.02)
    assert np.all(halved.gain == 0.5)
    calls: list[EeRequest] = []

    def hook(req: EeRequest) -> tuple[np.ndarray, list[Event]]:
        calls.append(req)
        q = req.q.copy()
        q[5] += 0.001
        return q, [Event(req.t_ns, "ee_step", req.hand)]

    cfg = GuideConfig(**{**EXACT.__dict__, "mode": "ee"})
    ee = GuidanceSolver(kr5, np.eye(4), cfg, Q0, ee=hook).run(hands.t_ns, hands.position,
                                                              hands.flags)
    moving = int(np.count_nonzero(ee.link[:, 1] >= 0)) - 1   # the engage frame makes none
    assert len(calls) == moving
    np.testing.assert_allclose(ee.target[-1, 5], Q0[5] + 0.001 * moving)
    np.testing.assert_array_equal(ee.target[-1, :5], Q0[:5])
    assert sum(e.kind == "ee_step" for e in ee.events) == moving


def test_a_repeated_timestamp_releases_instead_of_jumping(kr5: RobotModel) -> None:
    n = 30
    q_path = Q0 + np.linspace(0, 1, n)[:, None] * np.radians([0, 0, 5, 0, 0, 0])
    pts = riding_point(kr5, q_path, "link_3", np.array([0.1, 0.0, 0.05]), np.eye(4))
    hands = hands_from_points(frame_times(n), pts)
    solver = GuidanceSolver(kr5, np.eye(4), GuideConfig(), Q0)
    for i in range(10):
        solver.step(int(hands.t_ns[i]), hands.position[i], hands.flags[i])
    before = solver.q.copy()
    res = solver.step(int(hands.t_ns[9]), hands.position[20], hands.flags[20])
    assert [e.kind for e in res.events] == ["glitch"]
    assert res.engaged_link[1] == -1
    np.testing.assert_array_equal(res.target_q, before)


def _push_with_dropout(kr5: RobotModel, start: int, frames: int,
                       comeback_offset: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """A palm that rests on link_3 for 0.5 s, then pushes it at 0.15 m/s (faster than a
    hand may engage), untracked for ``frames`` frames from ``start``, coming back
    ``comeback_offset`` m above where the push would be."""
    n = 150
    q0 = np.radians([10.0, -80.0, 80.0, 0.0, 30.0, 0.0])
    pose = kr5.link_pose(q0, "link_3")
    start_point = pose[:3, :3] @ np.array([0.1, 0.0, 0.05]) + pose[:3, 3]
    t = np.arange(n) / 60.0
    pts = start_point + np.outer(np.clip(t - 0.5, 0.0, None), [0.0, 0.15, 0.0])
    pts[start:start + frames] = np.nan
    pts[start + frames:, 2] += comeback_offset
    return q0, pts


def _run(kr5: RobotModel, q0: np.ndarray, pts: np.ndarray,
         cfg: GuideConfig) -> tuple[list[str], np.ndarray]:
    from hgcli.guidance.offline import run_offline

    hands = hands_from_points(frame_times(len(pts)), pts)
    res = run_offline(kr5, np.eye(4), cfg, hands, q0)
    return [e.kind for e in res.events], res


def test_a_hand_lost_mid_push_resumes_its_link(kr5: RobotModel) -> None:
    """Lost for 83 ms (under the watchdog's 100 ms) while pushing at 0.15 m/s: it takes
    link_3 back at once and the push goes on, with no watchdog stop until the recording
    ends; with resume off the moving hand cannot engage again and the watchdog stops the
    robot right after the loss."""
    q0, pts = _push_with_dropout(kr5, 60, 5)
    end = int(frame_times(len(pts))[-1])
    kinds, res = _run(kr5, q0, pts, GuideConfig())
    assert "tracking_lost" in kinds and "resume" in kinds
    assert not [e for e in res.events if e.kind == "watchdog_stop" and e.t_ns < end]
    after = res.t_ns > int(frame_times(len(pts))[70])
    assert np.abs(res.velocity[after]).max() > 0.01          # still pushed after the gap
    kinds_off, res_off = _run(kr5, q0, pts, GuideConfig(resume=False))
    assert "resume" not in kinds_off
    assert [e for e in res_off.events if e.kind == "watchdog_stop" and e.t_ns < end]
    # resumed, the robot went on with the hand: farther along than when it was stopped
    assert np.abs(res.position[-1] - q0).sum() > np.abs(res_off.position[-1] - q0).sum()


def test_a_hand_that_comes_back_elsewhere_or_late_does_not_resume(kr5: RobotModel) -> None:
    """Back 12 cm off, or after the watchdog time (300 ms): no resume; the watchdog stops
    the robot."""
    end_frame = 149
    for start, frames, offset in ((60, 5, 0.12), (60, 18, 0.0)):
        q0, pts = _push_with_dropout(kr5, start, frames, comeback_offset=offset)
        kinds, res = _run(kr5, q0, pts, GuideConfig())
        end = int(frame_times(len(pts))[end_frame])
        assert "tracking_lost" in kinds and "resume" not in kinds
        assert [e for e in res.events if e.kind == "watchdog_stop" and e.t_ns < end]
