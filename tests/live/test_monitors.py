"""The monitors at the boundary, alone and inside the robot-clocked loop.

Property tests drive random command streams and random robot behaviour (lag, noise, a stuck
axis, missing AIPos, late answers) through the loop and check every AK it sends against the
joint limits ∩ the correction window, the per-cycle step (velocity x cycle) and 250 mm/s on
every link point (the project's link-point speed, as in the offline safety report). The
robot's side is checked too: the AK it holds each cycle (the last one it took, when an
answer came late) must keep those bounds, so a late answer never makes a double step.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hgcli.errors import LiveError
from hgcli.guidance.speed import max_point_speeds
from hgcli.guidance.zones import ZoneSet, build_zones
from hgcli.live.monitors import (
    BoundaryMonitor,
    FollowingMonitor,
    Limits,
    corr_window,
)
from hgcli.live.rsi.endpoint import EndpointOptions, LinkStats
from hgcli.live.rsi.loop import CommandFeed, RsiLoop
from hgcli.live.rsi.protocol import RobPacket
from hgcli.robot.model import RobotModel

from .conftest import KRL_START

DT = 0.004


@pytest.fixture(scope="module")
def zones(kr5: RobotModel) -> ZoneSet:
    return build_zones(kr5, 0.04)


def link_speed(robot: RobotModel, zones: ZoneSet, q: np.ndarray, dq: np.ndarray) -> float:
    return float(max_point_speeds(q[None].copy(), dq[None].copy(), robot.segment_origins.copy(),
                                  robot.axes.copy(), robot.is_prismatic.copy(),
                                  zones.check_points, zones.check_segment)[0])


def test_corr_window_is_relative_to_the_start() -> None:
    lo, hi = corr_window(np.zeros(6), 10.0)
    assert np.allclose(np.degrees(hi), 10.0) and np.allclose(np.degrees(lo), -10.0)
    lo, hi = corr_window(np.ones(6), [[-1, 2]] * 6)
    assert np.allclose(lo, 1 - math.radians(1)) and np.allclose(hi, 1 + math.radians(2))
    with pytest.raises(LiveError):
        corr_window(np.zeros(6), [[1, 2]] * 6)       # the start outside its own window


def test_a_jump_is_cut_to_one_step_and_named(kr5: RobotModel, zones: ZoneSet) -> None:
    b = BoundaryMonitor(kr5, zones, Limits.for_robot(kr5, DT))
    b.start(KRL_START)
    jump = KRL_START.copy()
    jump[2] += 0.5
    q, broke = b.enforce(jump)
    assert broke is not None and broke.axis == "joint_a3"
    assert broke.check == "velocity"            # 0.5 rad in 4 ms is past its speed
    assert abs(q[2] - KRL_START[2]) <= kr5.max_acceleration[2] * DT * DT * (1 + 1e-6)
    assert np.array_equal(np.delete(q, 2), np.delete(KRL_START, 2))


def test_window_edge_holds(kr5: RobotModel, zones: ZoneSet) -> None:
    window = corr_window(KRL_START, 1.0)
    b = BoundaryMonitor(kr5, zones, Limits.for_robot(kr5, DT, window=window))
    b.start(KRL_START)
    target = KRL_START + math.radians(5.0)
    worst = 0.0
    broke_any = None
    for _ in range(400):
        q, broke = b.enforce(target)
        broke_any = broke_any or broke
        worst = max(worst, float(np.max(q - window[1])))
    assert worst <= 0.0 and broke_any is not None and broke_any.check == "position"


def test_non_finite_command_holds(kr5: RobotModel, zones: ZoneSet) -> None:
    b = BoundaryMonitor(kr5, zones, Limits.for_robot(kr5, DT))
    b.start(KRL_START)
    q, broke = b.enforce(np.full(6, np.nan))
    assert np.array_equal(q, KRL_START) and broke is not None


def test_stuck_axis_caught_within_three_cycles() -> None:
    names = tuple(f"joint_a{i}" for i in range(1, 7))
    f = FollowingMonitor(names)
    q = KRL_START.copy()
    measured = q.copy()
    stuck_at = 40
    frozen = 0.0
    for k in range(100):
        speed = min(k, 20) * 0.002 / 20         # A2 ramps up to 0.5 rad/s, then cruises
        if k >= 1:
            measured = q.copy()                 # a lag-free robot reports the last command
            if k > stuck_at:
                measured[1] = frozen
        if k == stuck_at:
            frozen = q[1]
        seen = f.observe(measured)
        if seen is not None:
            assert seen.check == "stuck_axis" and seen.axis == "joint_a2"
            assert k - stuck_at <= 3
            return
        q = q.copy()
        q[1] += speed
        f.sent(q)
    pytest.fail("the stuck axis was not caught")


def test_following_error_names_the_axis() -> None:
    f = FollowingMonitor(tuple(f"joint_a{i}" for i in range(1, 7)), bound_rad=math.radians(1))
    f.sent(KRL_START)
    off = KRL_START.copy()
    off[4] += math.radians(1.5)
    seen = f.observe(off)
    assert seen is not None and seen.axis == "joint_a5" and "1.500 deg" in seen.message


# ---- the loop, with a scripted robot --------------------------------------------------------
class ScriptedRobot:
    """An endpoint stand-in: the robot's packets come from a behaviour model of the axes;
    every answer is kept, and per cycle the AK the robot holds (``held``: the last one it
    took; a late answer is not taken)."""

    def __init__(self, behaviour: dict[str, float], cycles: int, seed: int) -> None:
        self.opts = EndpointOptions(cycle_s=DT)
        self.stats = LinkStats()
        self.rng = np.random.default_rng(seed)
        self.b = behaviour
        self.cycles = cycles
        self.k = 0
        self.axes = np.degrees(KRL_START)
        self.aspos = tuple(np.degrees(KRL_START).tolist())
        self.delay = 0
        self.ak: list[list[float]] = []
        self.held: list[list[float]] = []
        self._in_force = [0.0] * 6
        self.late_at: set[int] = set()         # answers (by count) that come late

    def packet(self, *, first: bool = False) -> RobPacket:
        missing = not first and self.rng.random() < self.b["missing"]
        noisy = self.axes + self.rng.normal(0, self.b["noise_deg"], 6)
        return RobPacket(None if missing else tuple(noisy.tolist()), self.aspos, self.delay,
                         1000 + 4 * self.k)

    def receive(self) -> tuple[RobPacket, int] | None:
        self.k += 1
        if self.k >= self.cycles:
            return None
        return self.packet(), 0

    def answer(self, ak: list[float], ipoc: int) -> int:
        self.ak.append(list(ak))
        if len(self.ak) - 1 in self.late_at or self.rng.random() < self.b["late"]:
            self.delay += 1                    # the robot did not take it
            self.held.append(list(self._in_force))
            return 0
        self._in_force = list(ak)
        self.held.append(list(ak))
        goal = np.asarray(self.aspos) + np.asarray(ak)
        follow = 1.0 - math.exp(-1.0 / self.b["lag"]) if self.b["lag"] > 0 else 1.0
        move = (goal - self.axes) * follow
        if self.k >= self.b["stuck_at"]:
            move[int(self.b["stuck_axis"])] = 0.0
        self.axes = self.axes + move
        return 0


commands = st.lists(st.tuples(st.integers(0, 5), st.floats(-3.0, 3.0),
                              st.integers(1, 40)), min_size=1, max_size=8)
behaviours = st.fixed_dictionaries({
    "lag": st.sampled_from([0.0, 0.0, 2.0, 6.0]),
    "noise_deg": st.sampled_from([0.0, 1e-4, 0.05, 2.0]),
    "missing": st.sampled_from([0.0, 0.1]),
    "late": st.sampled_from([0.0, 0.05, 0.5]),
    "stuck_at": st.sampled_from([10**9, 30.0, 80.0]),
    "stuck_axis": st.integers(0, 5),
})


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                 HealthCheck.function_scoped_fixture])
@given(commands, behaviours, st.integers(0, 2**31), st.sampled_from([3.0, 30.0]),
       st.booleans())
def test_every_ak_sent_is_inside_every_limit(kr5: RobotModel, zones: ZoneSet,
                                             stream: list[tuple[int, float, int]],
                                             behaviour: dict[str, float], seed: int,
                                             corr_deg: float, nan_burst: bool) -> None:
    """Random target streams (steps of up to ±3 rad held for 1-40 cycles, so jumps the
    boundary must cut) under random robot behaviour."""
    rng = np.random.default_rng(seed)
    rows = []
    q = KRL_START.copy()
    for axis, delta, hold in stream:
        q = q.copy()
        q[axis] += delta
        rows += [q + rng.normal(0, 1e-3, 6)] * hold
    if nan_burst:
        rows.insert(len(rows) // 2, np.full(6, np.nan))
    robot = ScriptedRobot(behaviour, cycles=len(rows) + 300, seed=seed)
    window = corr_window(KRL_START, corr_deg)
    limits = Limits.for_robot(kr5, DT, window=window)
    boundary = BoundaryMonitor(kr5, zones, limits)
    boundary.start(KRL_START)
    feed = CommandFeed()
    feed.put(np.array(rows))
    feed.finish()
    feed.release()
    first = robot.packet(first=True)         # connect() hands over one with AIPos
    loop = RsiLoop(robot, kr5, boundary, FollowingMonitor(kr5.joint_names), feed,  # type: ignore[arg-type]
                   first, 0, hold_cycles=5)
    result = loop.run()
    sent = KRL_START + np.radians(np.asarray(robot.ak))
    prev = np.vstack([KRL_START, sent[:-1]])
    step = sent - prev
    assert np.all(sent >= window[0] - 1e-9) and np.all(sent <= window[1] + 1e-9)
    assert np.all(sent >= kr5.lower - 1e-9) and np.all(sent <= kr5.upper + 1e-9)
    assert np.all(np.abs(step) <= kr5.max_velocity * DT * (1 + 1e-6) + 1e-12)
    speeds = [link_speed(kr5, zones, sent[k], step[k] / DT) for k in range(len(sent))]
    assert max(speeds) <= 0.25 * (1 + 1e-6)
    held = KRL_START + np.radians(np.asarray(robot.held))
    held_step = np.diff(np.vstack([KRL_START, held]), axis=0)
    assert np.all(np.abs(held_step) <= kr5.max_velocity * DT * (1 + 1e-6) + 1e-12)
    speeds = [link_speed(kr5, zones, held[k], held_step[k] / DT) for k in range(len(held))]
    assert max(speeds) <= 0.25 * (1 + 1e-6)
    if result.fault is not None:                 # a fault ends in rest, never in silence
        assert result.at_rest or result.reason == "the robot stopped sending"
    if result.at_rest:
        assert np.all(np.abs(step[-1]) < 1e-9)


def run_scripted(kr5: RobotModel, zones: ZoneSet, rows: np.ndarray, late_at: set[int],
                 stop_at: int | None = None) -> tuple[ScriptedRobot, RsiLoop]:
    behaviour = {"lag": 0.0, "noise_deg": 0.0, "missing": 0.0, "late": 0.0,
                 "stuck_at": 10**9, "stuck_axis": 0}
    robot = ScriptedRobot(behaviour, cycles=len(rows) + 200, seed=0)
    robot.late_at = late_at
    boundary = BoundaryMonitor(kr5, zones, Limits.for_robot(kr5, DT))
    boundary.start(KRL_START)
    feed = CommandFeed()
    feed.put(rows)
    feed.finish()
    feed.release()
    loop = RsiLoop(robot, kr5, boundary, FollowingMonitor(kr5.joint_names), feed,  # type: ignore[arg-type]
                   robot.packet(first=True), 0, hold_cycles=5)
    if stop_at is not None:
        real_answer = robot.answer

        def answer(ak: list[float], ipoc: int) -> int:
            if len(robot.ak) == stop_at:
                loop.request_stop("stop pressed")
            return real_answer(ak, ipoc)
        robot.answer = answer  # type: ignore[method-assign]
    loop.run()
    return robot, loop


def ramp(kr5: RobotModel, cycles: int) -> np.ndarray:
    """A1 accelerating at half its limit up to 0.1 rad/s (under 250 mm/s), then cruising."""
    v = np.minimum(np.arange(1, cycles + 1) * DT * 0.5 * kr5.max_acceleration[0], 0.1)
    rows = np.tile(KRL_START, (cycles, 1))
    rows[:, 0] += np.cumsum(v * DT)
    return rows


def test_a_late_answer_is_sent_again_never_skipped(kr5: RobotModel, zones: ZoneSet) -> None:
    """Two answers come late mid-motion (one of them twice in a row): the robot holds, then
    gets the command it missed, and every command of the trajectory reaches it, in order,
    one step per cycle."""
    rows = ramp(kr5, 120)
    robot, loop = run_scripted(kr5, zones, rows, late_at={40, 80, 81})
    held = KRL_START + np.radians(np.asarray(robot.held))
    step = np.diff(np.vstack([KRL_START, held]), axis=0)
    # the trajectory's own largest step: the late cycles add none larger
    assert float(np.abs(step).max()) <= float(np.abs(np.diff(rows[:, 0])).max()) + 1e-9
    # until the trajectory ends, what the robot moved to is the trajectory, all of it, in order
    running = np.asarray(loop.record.phase) == 1
    moving = held[running & np.any(np.abs(step) > 1e-12, axis=1)]
    assert np.allclose(moving, rows, atol=1e-9)
    assert loop.record.missed == 3 and sum(loop.record.resent) == 3
    assert_brakes_slow_down(loop, step)


def assert_brakes_slow_down(loop: RsiLoop, step: np.ndarray) -> None:
    """While braking, no axis speeds up (the steps the robot held shrink, cycle by cycle)."""
    braking = np.flatnonzero(np.asarray(loop.record.phase) == 2)
    assert len(braking) > 5
    speed = np.abs(step[braking[0] - 1:braking[-1] + 1])
    assert np.all(np.diff(speed, axis=0) <= 1e-12)


def test_a_stop_after_a_late_answer_brakes_from_where_the_robot_is(
        kr5: RobotModel, zones: ZoneSet) -> None:
    rows = ramp(kr5, 200)
    robot, loop = run_scripted(kr5, zones, rows, late_at={60}, stop_at=61)
    held = KRL_START + np.radians(np.asarray(robot.held))
    step = np.diff(np.vstack([KRL_START, held]), axis=0)
    assert float(np.abs(step).max()) <= float(np.abs(np.diff(rows[:, 0])).max()) + 1e-9
    assert loop.phase == 3 and float(np.abs(step[-1]).max()) < 1e-12    # at rest
    # it stopped short of where the trajectory would have gone
    assert held[-1, 0] < rows[-1, 0] - 1e-3
    assert_brakes_slow_down(loop, step)
