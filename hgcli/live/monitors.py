"""The checks at the boundary: every command passes them just before it leaves for a robot.

:class:`BoundaryMonitor` holds the last command sent and **projects** each new one into what
may follow it, in this order, each a per-joint interval for the step ``q - q_last``:

1. acceleration: within ``amax dt^2`` of the last step (the second difference);
2. velocity: at most ``vmax dt`` (the per-cycle step);
3. position: inside the joint limits intersected with the declared correction window
   (the AXISCORR limits of the robot's RSI context, relative to the pose at connection);
4. Cartesian speed: the fastest check point of every link (the corners of each link's hull
   box, :func:`hgcli.guidance.speed.fastest_point_speed`, the same check as the offline
   safety report) moving at ``step / dt`` stays under the limit; the step is scaled down until it
   does, and held (zero) if three tries do not get there.

The position interval always holds zero (the last command was inside), so the result is
always inside the limits, the step and the speed limit; only the acceleration can give way,
to the position limit. A command the projection had to change is a **violation**: the
caller sends the projected command and brakes. :class:`FollowingMonitor` compares the
measured axes with what was commanded: a following error past its bound, or an axis that
does not move while its command does (a stuck axis, caught in ``stuck_cycles`` packets).
Each violation is one line naming the axis.

A robot that did not take the last command (its answer came late) holds the one before:
:meth:`BoundaryMonitor.rollback` then makes that one the last command again, so what follows
is bounded against where the robot really is, never two cycles' step in one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hgcli.errors import LiveError
from hgcli.guidance._jit import jit
from hgcli.guidance.speed import fastest_point_speed
from hgcli.guidance.zones import ZoneSet
from hgcli.robot.model import F64, RobotModel

REL_TOL = 1e-6        # relative slack on the step, acceleration and speed bounds (round-off)
CHANGED_TOL = 1e-9    # rad; a projection moving a command further than this is a violation
SPEED_TRIES = 3


@jit
def _project(q: F64, last_step: F64, want_q: F64, astep: F64, vstep: F64, lower: F64,
             upper: F64, out: F64) -> int:
    """The step ``out`` (n,) from ``q`` toward ``want_q`` within the acceleration, velocity
    and position intervals (in that order, position last); returns the first axis whose
    step had to change, or -1. A non-finite command holds."""
    first = -1
    for j in range(q.shape[0]):
        want = want_q[j] - q[j]
        if not math.isfinite(want):
            want = 0.0
            first = j if first < 0 else first
        s = min(max(want, last_step[j] - astep[j]), last_step[j] + astep[j])
        s = min(max(s, -vstep[j]), vstep[j])
        s = min(max(s, lower[j] - q[j]), upper[j] - q[j])
        if first < 0 and abs(s - want) > CHANGED_TOL:
            first = j
        out[j] = s
    return first


@jit
def _bounded_step(q: F64, last_step: F64, want_q: F64, astep: F64, vstep: F64, lower: F64,
                  upper: F64, inv_dt: float, cap: float, origins: F64, axes: F64,
                  prismatic: NDArray[np.bool_], points: F64, point_seg: NDArray[np.int64],
                  out: F64) -> tuple[int, float]:
    """:func:`_project`, then the Cartesian speed: the step ``out`` (n,) scaled down until
    the fastest link point moving at ``out / dt`` is under ``cap``, at most ``SPEED_TRIES``
    times, then held (zero). Returns (the first axis the projection changed or -1, the
    speed over the cap the step first had, or 0.0). One compiled call per command: the
    answering thread wakes cache-cold every cycle, and each call into Python costs it."""
    changed = _project(q, last_step, want_q, astep, vstep, lower, upper, out)
    n = q.shape[0]
    at = np.empty(n)
    rate = np.empty(n)
    over = 0.0
    for tries in range(SPEED_TRIES + 1):
        for j in range(n):
            at[j] = q[j] + out[j]
            rate[j] = out[j] * inv_dt
        speed = fastest_point_speed(at, rate, origins, axes, prismatic, points, point_seg)
        if speed <= cap * (1.0 + REL_TOL):
            break
        if over == 0.0:
            over = speed
        if tries == SPEED_TRIES:
            out[:] = 0.0
            break
        scale = cap / speed * (1.0 - 1e-3)
        for j in range(n):
            out[j] *= scale
    return changed, over


@jit
def _follow(measured: F64, ref: F64, ref_prev: F64, last: F64, stuck: NDArray[np.int64],
            bound: float, min_step: float, ratio: float, has_prev: bool) -> tuple[int, int,
                                                                                   float]:
    """(code, axis, worst error): code 0 fine, 1 following error on ``axis``, 2 ``axis``
    stuck (its count in ``stuck`` (n,) reached by the caller's threshold is checked there);
    the stuck counters are updated in place."""
    worst, axis = 0.0, 0
    for j in range(measured.shape[0]):
        e = abs(measured[j] - ref[j])
        if e > worst:
            worst, axis = e, j
    if worst > bound:
        return 1, axis, worst
    if not has_prev:
        return 0, 0, worst
    best, which = 0, 0
    for j in range(measured.shape[0]):
        dcmd = abs(ref[j] - ref_prev[j])
        if dcmd > min_step and abs(measured[j] - last[j]) < ratio * dcmd:
            stuck[j] += 1
        else:
            stuck[j] = 0
        if stuck[j] > best:
            best, which = stuck[j], j
    return (2 if best > 0 else 0), which, worst


@dataclass(frozen=True)
class Violation:
    """A command or a measurement past a bound: which ``check``, on which ``axis`` (a joint
    name, or the link for the speed check), and one line for people."""

    check: str
    axis: str
    message: str


@dataclass(frozen=True)
class Limits:
    """What the boundary enforces: ``lower``, ``upper`` (n,) rad (joint limits intersected
    with the correction window), ``vmax``, ``amax`` (n,) per s, per s^2,
    ``cartesian_m_s`` on every link point, ``cycle_s`` the controller cycle."""

    lower: F64
    upper: F64
    vmax: F64
    amax: F64
    cartesian_m_s: float
    cycle_s: float

    @classmethod
    def for_robot(cls, robot: RobotModel, cycle_s: float, *, velocity_scale: float = 1.0,
                  acceleration_scale: float = 1.0, cartesian_m_s: float = 0.25,
                  window: tuple[F64, F64] | None = None) -> Limits:
        lower, upper = robot.lower.copy(), robot.upper.copy()
        if window is not None:
            lower = np.maximum(lower, window[0])
            upper = np.minimum(upper, window[1])
            if np.any(lower > upper):
                j = int(np.argmax(lower > upper))
                raise LiveError(f"the correction window of {robot.joint_names[j]} lies "
                                "outside its joint limits",
                                hint="check --corr-limits against the pose at connection")
        return cls(lower, upper, robot.max_velocity * velocity_scale,
                   robot.max_acceleration * acceleration_scale, cartesian_m_s, cycle_s)


def corr_window(aspos_rad: ArrayLike, corr_deg: ArrayLike) -> tuple[F64, F64]:
    """The absolute joint window from the pose at connection ``aspos_rad`` (n,) and the
    AXISCORR limits ``corr_deg``: (n, 2) lower and upper, or (n,) / one number for ± each."""
    c = np.asarray(corr_deg, np.float64)
    q0 = np.asarray(aspos_rad, np.float64)
    if c.ndim == 0:
        c = np.full(len(q0), float(c))
    lo, hi = (c[:, 0], c[:, 1]) if c.ndim == 2 else (-np.abs(c), np.abs(c))
    if c.shape[0] != len(q0) or np.any(lo > 0) or np.any(hi < 0) or not np.all(np.isfinite(c)):
        raise LiveError(f"the correction limits {c.tolist()} do not hold the start pose",
                        hint="give per-axis lower <= 0 <= upper in degrees")
    return q0 + np.radians(lo), q0 + np.radians(hi)


class BoundaryMonitor:
    """Projects each command into the limits (see the module docstring)."""

    def __init__(self, robot: RobotModel, zones: ZoneSet, limits: Limits) -> None:
        self.names = robot.joint_names
        self.limits = limits
        dt = limits.cycle_s
        self._vstep = limits.vmax * dt * (1.0 + REL_TOL)
        self._astep = limits.amax * dt * dt * (1.0 + REL_TOL)
        self._cap = limits.cartesian_m_s
        self._inv_dt = 1.0 / dt
        self._origins = np.ascontiguousarray(robot.segment_origins)
        self._axes = np.ascontiguousarray(robot.axes)
        self._prismatic = np.ascontiguousarray(robot.is_prismatic)
        self._points = np.ascontiguousarray(zones.check_points)
        self._point_seg = np.ascontiguousarray(zones.check_segment)
        self.q = np.zeros(robot.dof)
        self.step = np.zeros(robot.dof)
        self.prev_step = np.zeros(robot.dof)    # the step before ``step``
        self._undo: tuple[F64, F64, F64] | None = None
        self.violations = 0

    def start(self, q: ArrayLike) -> None:
        """The robot at rest at ``q`` (n,): it must lie inside the limits."""
        q = np.asarray(q, np.float64)
        lim = self.limits
        outside = (q < lim.lower - CHANGED_TOL) | (q > lim.upper + CHANGED_TOL)
        if np.any(outside):
            j = int(np.argmax(outside))
            raise LiveError(f"{self.names[j]} is at {np.degrees(q[j]):.3f} deg, outside the "
                            f"allowed {np.degrees(lim.lower[j]):.3f} .. "
                            f"{np.degrees(lim.upper[j]):.3f} deg",
                            hint="move the robot inside its limits and correction window first")
        self.q = q.copy()
        self.step = np.zeros(len(q))
        self.prev_step = np.zeros(len(q))
        self._undo = None
        # loads the compiled checks before the clock runs
        _bounded_step(self.q, self.step, self.q, self._astep, self._vstep, lim.lower,
                      lim.upper, self._inv_dt, self._cap, self._origins, self._axes,
                      self._prismatic, self._points, self._point_seg, np.empty_like(self.q))

    def enforce(self, q_cmd: ArrayLike) -> tuple[F64, Violation | None]:
        """The command to send for ``q_cmd`` (n,), and the first bound it broke (or None).
        The result becomes the last command sent."""
        want = np.asarray(q_cmd, np.float64)
        lim = self.limits
        step = np.empty_like(self.q)
        changed, over = _bounded_step(self.q, self.step, want, self._astep, self._vstep,
                                      lim.lower, lim.upper, self._inv_dt, self._cap,
                                      self._origins, self._axes, self._prismatic,
                                      self._points, self._point_seg, step)
        first = None
        if changed >= 0:
            first = self._explain(want - self.q, changed)
        elif over > 0.0:
            first = Violation("cartesian_speed", "link",
                              f"a link point would move at {over * 1e3:.0f} mm/s, over "
                              f"the {self._cap * 1e3:.0f} mm/s limit")
        if first is not None:
            self.violations += 1
        self._undo = (self.q, self.step, self.prev_step)
        self.prev_step = self.step
        self.q = self.q + step
        self.step = step
        return self.q, first

    def rollback(self) -> F64 | None:
        """The robot did not take the last command: the one before it becomes the last
        again (position, step and the step before), and the command it did not take is
        returned (None when there is nothing to undo: at start, or already rolled back)."""
        if self._undo is None:
            return None
        missed = self.q
        self.q, self.step, self.prev_step = self._undo
        self._undo = None
        return missed

    def _explain(self, want: F64, j: int) -> Violation:
        name, lim = self.names[j], self.limits
        if not math.isfinite(want[j]):
            return Violation("position", name, f"{name} commanded to a value that is not "
                                               "finite")
        target = self.q[j] + want[j]
        if target < lim.lower[j] - CHANGED_TOL or target > lim.upper[j] + CHANGED_TOL:
            return Violation("position", name,
                             f"{name} commanded to {np.degrees(target):.3f} deg, outside "
                             f"{np.degrees(lim.lower[j]):.3f} .. "
                             f"{np.degrees(lim.upper[j]):.3f} deg")
        if abs(want[j]) > self._vstep[j]:
            return Violation("velocity", name,
                             f"{name} step {np.degrees(want[j]):.4f} deg in one cycle, over "
                             f"{np.degrees(self._vstep[j]):.4f} deg (its speed limit)")
        return Violation("acceleration", name,
                         f"{name} step changes by {np.degrees(want[j] - self.step[j]):.5f} "
                         f"deg per cycle, over {np.degrees(self._astep[j]):.5f} deg "
                         "(its acceleration limit)")


class FollowingMonitor:
    """Measured axes against the commands sent: AIPos in a packet reflects the command
    sent ``delay_cycles`` packets before the last one. A following error past
    ``bound_rad``, or an axis whose command moves more than ``min_step_rad`` a cycle while it
    moves less than ``stuck_ratio`` of that for ``stuck_cycles`` packets in a row, is a
    violation."""

    def __init__(self, joint_names: tuple[str, ...], *, bound_rad: float = math.radians(1.0),
                 delay_cycles: int = 0, stuck_cycles: int = 2, min_step_rad: float = 5e-5,
                 stuck_ratio: float = 0.1) -> None:
        if delay_cycles < 0 or stuck_cycles < 1 or not bound_rad > 0:
            raise LiveError("following monitor: delay >= 0, stuck cycles >= 1 and a "
                            "positive bound are needed")
        n = len(joint_names)
        self.names = joint_names
        self.bound = float(bound_rad)
        self.delay = delay_cycles
        self.stuck_cycles = stuck_cycles
        self.min_step = float(min_step_rad)
        self.ratio = float(stuck_ratio)
        self._sent = np.zeros((delay_cycles + 2, n))   # a ring of the last commands sent
        self._count = 0
        self._last = np.zeros(n)
        self._has_last = False
        self._stuck = np.zeros(n, np.int64)
        self.max_error_rad = 0.0

    def sent(self, q: F64) -> None:
        """Record the command just sent (n,)."""
        self._sent[self._count % len(self._sent)] = q
        self._count += 1

    def warm(self) -> None:
        """Compile the check (before the robot's clock runs)."""
        n = len(self.names)
        _follow(np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n, np.int64),
                1.0, 1.0, 0.1, True)

    def observe(self, measured: F64, robot_late: bool = False) -> Violation | None:
        """A packet's measured axes (n,) rad, before this cycle's command is sent.
        ``robot_late``: the packet's Delay counter rose, so the robot did not take the last
        answer; the axes are compared with the command before it, and the stuck count
        neither rises nor restarts."""
        ring, c, d = self._sent, self._count, self.delay + int(robot_late)
        if c < d + 1:
            self._last[:] = measured
            self._has_last = True
            return None
        ref = ring[(c - 1 - d) % len(ring)]
        prev = ring[(c - 2 - d) % len(ring)]
        stuck = self._stuck.copy() if robot_late else self._stuck
        code, j, worst = _follow(measured, ref, prev, self._last, stuck, self.bound,
                                 self.min_step, self.ratio, self._has_last and c >= d + 2)
        self._last[:] = measured
        self._has_last = True
        self.max_error_rad = max(self.max_error_rad, worst)
        name = self.names[j]
        if code == 1:
            return Violation("following_error", name,
                             f"{name} is {math.degrees(worst):.3f} deg from its command "
                             f"(bound {math.degrees(self.bound):.3f} deg)")
        if code == 2 and self._stuck[j] >= self.stuck_cycles:
            return Violation("stuck_axis", name,
                             f"{name} does not follow its command: it stayed within "
                             f"{self.ratio:.0%} of its commanded step "
                             f"{math.degrees(abs(ref[j] - prev[j])):.4f} deg for "
                             f"{self._stuck[j]} cycles in a row")
        return None
