"""The collinear stop: within every joint limit, continuous, at rest at its end, its
velocities on the two straight segments it promises, and its link speed under the bound
the command generator checks (against the 4x4 reference speed and finite differences)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hgcli.guidance.config import GuideConfig
from hgcli.guidance.solver import GuidanceSolver
from hgcli.guidance.speed import max_point_speeds, window_speed
from hgcli.guidance.stop import CollinearStop, travel_bound
from hgcli.guidance.trajectory import CommandGenerator
from hgcli.robot import load_robot

ROBOT = load_robot("kr5_arc")
Q0 = np.radians([10.0, -80.0, 80.0, 0.0, 30.0, 0.0])
ZONES = GuidanceSolver(ROBOT, np.eye(4), GuideConfig(), Q0).zones
VMAX, AMAX, JMAX = ROBOT.max_velocity, ROBOT.max_acceleration, ROBOT.max_jerk
ARGS = (np.ascontiguousarray(ROBOT.segment_origins), np.ascontiguousarray(ROBOT.axes),
        np.ascontiguousarray(ROBOT.is_prismatic), ZONES.check_points, ZONES.check_segment)


def _state(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    p = rng.uniform(ROBOT.lower * 0.8, ROBOT.upper * 0.8)
    v = rng.uniform(-0.3, 0.3, ROBOT.dof) * VMAX * (rng.random(ROBOT.dof) < 0.8)
    a = rng.uniform(-1.0, 1.0, ROBOT.dof) * AMAX * (rng.random(ROBOT.dof) < 0.8)
    return p, v, a


def _sampled(stop: CollinearStop, dt: float) -> tuple[np.ndarray, ...]:
    t = np.append(np.arange(0.0, stop.duration, dt), stop.duration)
    rows = [stop.at_time(float(x)) for x in t]
    return t, *(np.array([r[i] for r in rows]) for i in range(3))


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_stop_respects_every_joint_limit_and_ends_at_rest(seed: int) -> None:
    p, v, a = _state(seed)
    stop = CollinearStop(p, v, a, VMAX, AMAX, JMAX)
    dt = 5e-4
    t, pos, vel, acc = _sampled(stop, dt)
    assert np.allclose(pos[0], p) and np.allclose(vel[0], v) and np.allclose(acc[0], a)
    assert np.all(vel[-1] == 0.0) and np.all(acc[-1] == 0.0)
    assert np.all(np.abs(acc) <= AMAX * (1 + 1e-9))
    if stop.within_velocity:
        assert np.all(np.abs(vel) <= VMAX * (1 + 1e-9))
    # the derivatives are the ones given: finite differences of position and velocity
    assert np.allclose(np.diff(pos, axis=0) / np.diff(t)[:, None],
                       0.5 * (vel[1:] + vel[:-1]), atol=float(JMAX.max()) * dt * dt)
    assert np.allclose(np.diff(vel, axis=0) / np.diff(t)[:, None],
                       0.5 * (acc[1:] + acc[:-1]), atol=float(JMAX.max()) * dt)
    jerk = np.diff(acc, axis=0) / np.diff(t)[:, None]
    assert np.all(np.abs(jerk) <= JMAX * (1 + 1e-6) + 1e-6)
    # the extrema cover every sampled position
    lo = np.array([e.min for e in stop.position_extrema])
    hi = np.array([e.max for e in stop.position_extrema])
    assert np.all(pos >= lo - 1e-12) and np.all(pos <= hi + 1e-12)
    # the velocities lie on the segment v -> v' and then on v' -> 0
    v1 = v + 0.5 * stop.ramp * a
    for row in vel:
        assert _on_segment(row, v, v1) or _on_segment(row, v1, np.zeros_like(v1)), row


def _on_segment(x: np.ndarray, a: np.ndarray, b: np.ndarray) -> bool:
    d = b - a
    n2 = float(d @ d)
    if n2 == 0.0:
        return bool(np.allclose(x, a, atol=1e-9))
    s = float((x - a) @ d) / n2
    return -1e-9 <= s <= 1 + 1e-9 and bool(np.allclose(a + s * d, x, atol=1e-9))


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_stop_link_speed_is_within_the_checked_ends(seed: int) -> None:
    """At the start's joint values the stop is never faster than the larger of its two
    ends (convexity), which is what ``window_speed`` reports for the state."""
    p, v, a = _state(seed)
    stop = CollinearStop(p, v, a, VMAX, AMAX, JMAX)
    _, _, vel, _ = _sampled(stop, 2e-3)
    q = np.repeat(p[None], len(vel), axis=0)
    during = max_point_speeds(q, vel, *ARGS).max()
    state = np.stack([p, v, a])[None]
    checked = window_speed(state, *ARGS, 1.0 / JMAX)
    assert during <= checked * (1 + 1e-9) + 1e-12
    # and the check is the exact speed at the two ends (the 4x4 reference)
    ends = max_point_speeds(np.stack([p, p]), np.stack([v, stop.v1]), *ARGS).max()
    assert checked == pytest.approx(float(ends), rel=1e-12, abs=1e-15)


def _moving_generator() -> tuple[CommandGenerator, int]:
    """A generator 0.3 s into a long move of A1-A3 (cruising near the speed limit)."""
    gen = CommandGenerator(ROBOT, GuideConfig(), Q0, ZONES)
    gen.set_target(Q0 + np.radians([40.0, 20.0, -30.0, 0.0, 0.0, 0.0]))
    steps = int(0.3 / gen.dt)
    for _ in range(steps):
        gen.step()
    assert np.abs(gen.v).max() > 0.05
    return gen, steps


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_no_joint_travels_farther_in_the_stop_than_its_travel_bound(seed: int) -> None:
    # The collision scaler's braking reach rests on this bound; the oracle is the stop's
    # own path, sampled finely (sum of |dp|: a joint that turns back travels both ways).
    p, v, a = _state(seed)
    stop = CollinearStop(p, v, a, VMAX, AMAX, JMAX)
    _, pos, _, _ = _sampled(stop, 2e-4)
    path = np.sum(np.abs(np.diff(pos, axis=0)), axis=0)
    bound = travel_bound(v, a, AMAX, JMAX)
    assert np.all(path <= bound * (1 + 1e-9) + 1e-12)
    # and it is not loose for the joint that sets the pace: from constant velocity
    # (no ramp), long enough to reach full deceleration (|v| / a >= a / j; the KR 5's
    # a / j is 0.1 s on every joint), its path is |v| D / 2, D = |v| / a + a / j
    stop = CollinearStop(p, v, np.zeros_like(a), VMAX, AMAX, JMAX)
    _, pos, _, _ = _sampled(stop, 2e-4)
    path = np.sum(np.abs(np.diff(pos, axis=0)), axis=0)
    bound = travel_bound(v, np.zeros_like(a), AMAX, JMAX)
    pace = int(np.argmax(np.abs(v) / AMAX))
    if np.abs(v[pace]) / AMAX[pace] >= AMAX[pace] / JMAX[pace]:
        assert path[pace] == pytest.approx(bound[pace], rel=1e-3)


def test_speed_scale_zero_stops_as_fast_as_a_watchdog_brake() -> None:
    """A speed scale of 0 (collision awareness) brakes once and follows that stop to rest:
    replanning the stop from its own states every 20 ms would restart its ramp each time
    and never reach full deceleration."""
    gen, _ = _moving_generator()
    expected = gen.brake()                 # the watchdog's stop from the same state
    gen2, _ = _moving_generator()
    gen2.set_speed_scale(0.0)
    cycles = 0
    rows = []
    while gen2.moving and cycles < 2_000:
        rows.append([*gen2.step()])
        cycles += 1
    assert not gen2.moving
    assert cycles * gen2.dt <= expected + 2 * gen2.dt
    pos, vel, acc = (np.array([r[i] for r in rows]) for i in range(3))
    speed = max_point_speeds(pos, vel, *ARGS)
    assert speed.max() <= GuideConfig().cartesian_speed_limit_m_s
    assert np.all(np.abs(acc) <= AMAX * (1 + 1e-9))
