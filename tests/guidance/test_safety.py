"""Property tests: whatever the hands do, the commands stay within every limit, a hand that
lets go or is lost brings the robot to rest within the braking time, a stalled stream
within the watchdog time plus the braking time, and the target never leads the commanded
robot by more than the bound."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hgcli.guidance.config import GuideConfig
from hgcli.guidance.offline import run_offline
from hgcli.guidance.safety import check_commands
from hgcli.guidance.solver import GuidanceSolver
from hgcli.robot import load_robot
from tests.guidance.streams import frame_times, hands_from_points

ROBOT = load_robot("kr5_arc")
Q0 = np.radians([10.0, -80.0, 80.0, 0.0, 30.0, 0.0])
CFG = GuideConfig()
ZONES = GuidanceSolver(ROBOT, np.eye(4), CFG, Q0).zones


def _start_point() -> np.ndarray:
    pose = ROBOT.link_pose(Q0, "link_3")
    return pose[:3, :3] @ np.array([0.1, 0.0, 0.05]) + pose[:3, 3]


@st.composite
def hand_streams(draw: st.DrawFn) -> np.ndarray:
    """A hand that starts on link_3 and then does one of many things, adversarial ones
    included: fast pushes into the limits, teleports, NaNs, dropouts, oscillation at the
    filter's corner frequency."""
    n = draw(st.integers(30, 150))
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 60.0
    kind = draw(st.sampled_from(["push", "fast", "brisk", "oscillate", "walk"]))
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    if kind == "push":
        pts = _start_point() + np.outer(t, direction * draw(st.floats(0.05, 0.6)))
    elif kind == "fast":       # hand far faster than the robot may go, into the limits
        pts = _start_point() + np.outer(t, direction * 2.5)
    elif kind == "brisk":      # just below the release speed: the robot must lag safely
        pts = _start_point() + np.outer(t, direction * 0.29)
    elif kind == "oscillate":  # at the filter's corner frequency
        amp = draw(st.floats(0.005, 0.1))
        pts = _start_point() + np.outer(np.sin(2 * np.pi * CFG.filter_min_cutoff_hz * t),
                                        direction * amp)
    else:
        pts = _start_point() + np.cumsum(rng.normal(0, 0.01, (n, 3)), axis=0)
    for _ in range(draw(st.integers(0, 3))):   # teleports
        i = int(rng.integers(1, n))
        pts[i:] += rng.normal(0, 0.5, 3)
    for _ in range(draw(st.integers(0, 3))):   # NaNs and dropouts
        i = int(rng.integers(1, n))
        pts[i:i + int(rng.integers(1, 30))] = np.nan
    return pts


@settings(max_examples=int(__import__("os").environ.get("HG_SAFETY_EXAMPLES", "1000")),
          deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(hand_streams())
def test_commands_never_break_a_limit(pts: np.ndarray) -> None:
    hands = hands_from_points(frame_times(len(pts)), pts)
    res = run_offline(ROBOT, np.eye(4), CFG, hands, Q0)
    report = check_commands(ROBOT, ZONES, CFG, res.position.copy(), res.velocity,
                            res.acceleration)
    assert report.ok, report.to_dict()
    # positions are continuous with the commanded velocities (no jumps)
    dt = CFG.cycle_ns * 1e-9
    step = np.abs(np.diff(res.position, axis=0))
    assert np.all(step <= ROBOT.max_velocity * dt * (1 + 1e-6) + 1e-12)
    # a hand that lets go or is lost stops the robot at once: after the last valid frame
    # of an engaged hand, rest within the next frame, a cycle and the braking time
    ok = res.frames.status == 1
    if ok.any():
        k_ok = int(np.flatnonzero(ok)[-1])
        last_ok = int(res.frames.t_ns[k_ok])
        later = [e for e in res.events if e.t_ns > last_ok and e.kind == "engage"]
        if not later and k_ok + 1 < len(res.frames.t_ns):
            deadline = int(res.frames.t_ns[k_ok + 1]) + CFG.cycle_ns + (
                res.braking_time_bound_s * 1e9)
            moving = np.any(res.velocity != 0.0, axis=1) & (res.t_ns > deadline)
            # (frames that arrive while the robot brakes are ignored, so the last valid
            # frame may come after the stop that its engagement already ended in)
            grasp = max(e.t_ns for e in res.events if e.kind in ("engage", "resume")
                        and e.t_ns <= last_ok)
            stops = [e for e in res.events if e.kind in ("release_stop", "watchdog_stop")
                     and e.t_ns >= grasp - res.braking_time_bound_s * 1e9]
            assert stops, ("letting go did not stop the robot",
                           [(e.t_ns, e.kind) for e in res.events])
            assert not moving.any()
    # the target never leads the commanded robot by more than the bound
    assert res.lead["max_lead_m"] <= CFG.lead_bound_m + 1e-9


def test_a_hand_lost_while_pushing_stops_the_robot_at_once() -> None:
    n = 120
    pts = _start_point() + np.outer(np.arange(n) / 60.0, [0.0, 0.2, 0.0])
    pts[60:] = np.nan
    hands = hands_from_points(frame_times(n), pts)
    res = run_offline(ROBOT, np.eye(4), CFG, hands, Q0)
    lost = int(hands.t_ns[60])
    stops = [e for e in res.events if e.kind in ("release_stop", "watchdog_stop")]
    # at once, then the watchdog (the hand did not come back) starts over from rest
    assert [e.kind for e in stops] == ["release_stop", "watchdog_stop"]
    # at the first cycle after the frame that lost the hand, not a watchdog time later
    assert lost <= stops[0].t_ns <= lost + CFG.cycle_ns
    moving = np.any(res.velocity != 0.0, axis=1)
    rest = int(res.t_ns[np.flatnonzero(moving)[-1]])
    assert rest <= stops[0].t_ns + res.braking_time_bound_s * 1e9
    assert rest > lost   # it was still moving when tracking went


def test_a_stalled_stream_still_fires_the_watchdog() -> None:
    n = 60
    pts = _start_point() + np.outer(np.arange(n) / 60.0, [0.0, 0.2, 0.0])
    t = frame_times(n)
    t[-1] = t[-2] + 10**9          # the last frame comes a second late
    res = run_offline(ROBOT, np.eye(4), CFG, hands_from_points(t, pts), Q0)
    stops = [e for e in res.events if e.kind == "watchdog_stop"]
    assert len(stops) == 1
    last_ok = int(t[-2])
    assert last_ok + CFG.watchdog_s * 1e9 < stops[0].t_ns <= last_ok + CFG.watchdog_s * 1e9 \
        + CFG.cycle_ns
