"""The command generator's collision hook: certified gaps on the controller clock.

:class:`CollisionScaler` is the ``speed_scaler`` the command generator asks every cycle;
it makes the collision margin a property of the commands (:mod:`hgcli.guidance.collision`
explains the method, :class:`CollisionScaler` the rule).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from hgcli.arrays import F64
from hgcli.guidance.collision import CollisionChecker, Status
from hgcli.robot.model import RobotModel

if TYPE_CHECKING:
    from hgcli.session.artifacts import Event

CRAWL = 0.01   # speed scale (of the joint velocity limits) when backing out from the margin
MIN_SCALE = 1e-3   # the command generator brakes below this speed scale
EPISODE_NS = 250_000_000   # free this long before a slow-down counts as a new episode


class CollisionScaler:
    """The ``speed_scaler`` hook of the command generator:
    ``(t_ns, q, dq, ddq=None, target=None) -> factor`` in [0, 1] for the next cycle.

    Called every controller cycle with the commanded position ``q``, velocity ``dq`` and,
    where the driver has them, the acceleration ``ddq`` and the generator's target (all
    (n,)). It keeps **certified gaps** at the commanded position, to the cell and for
    each group of link pairs: the larger of a fresh clearance and the last certified gap
    minus how far the lever arms let any sphere have moved since (between two links only
    the joints between them move one against the other, so a pair's gap is charged only
    their motion). They never exceed the true gaps. Fresh clearances are taken every
    ``recheck_s`` inside the band and whenever the certified gaps alone would stop the
    robot; far from everything not until a certified gap could have reached the band.

    ``reach`` (:func:`~hgcli.guidance.collision_kernels.motion_bounds`) bounds how far any
    sphere can travel in one more cycle plus a brake from the state after it, within
    ``max_acceleration`` and ``max_jerk`` (n,), by the same joints per gap. **Stop
    rule**: when a certified gap minus its reach is below the margin (closing in: below
    the margin plus ``hold_m``), the factor is 0 and the generator brakes. So no commanded
    position brings a certified gap below the margin: the cycle that chose not to brake
    proved the brake after it safe (by induction from the start, if that is outside the
    margin). Without ``ddq`` the acceleration is bounded from the last two velocities
    (plus the jerk limit over a cycle; the limit itself after a gap in the calls).

    Closing in or not: toward a target that is nearer to everything; without a target,
    any motion in the band counts as closing in (so backing out from a stop goes by short
    crawls from rest: drivers should pass the target). Inside the band and closing in, the
    factor lets the fastest link point move at most the gap's factor
    (:meth:`CollisionChecker.factor`) of the Cartesian limit (measured at
    ``speed_points``; in steps of 2^(1/8), since a new factor is a new plan). An
    approach so stops at ``hold_m`` (5 mm) above the margin; moving away from there goes
    at a crawl (``CRAWL`` of the speed limits), whose brake that distance covers, until
    the gap has grown.
    ``events`` collects ``collision_slowdown`` and ``collision_stop`` (one each per
    episode); ``min_clearance`` the smallest certified gap at a commanded position,
    ``where`` between what.
    """

    def __init__(self, checker: CollisionChecker, *, max_velocity: F64,
                 max_acceleration: F64, max_jerk: F64, cycle_s: float,
                 cartesian_limit_m_s: float = 0.25, recheck_s: float = 0.012,
                 hold_m: float = 0.005,
                 speed_points: tuple[F64, NDArray[np.int64]] | None = None) -> None:
        self.checker = checker
        self.vmax = np.asarray(max_velocity, np.float64)
        self.cartesian_limit = float(cartesian_limit_m_s)
        # Points (P, 3) in their segments' frames (P,) whose speed bounds every link
        # point's (ZoneSet.check_points): the slow-down measures the links' speed by them,
        # else by the lever arms (two to three times the real speed of a guided arm).
        self._speed_pts = None if speed_points is None else (
            np.ascontiguousarray(speed_points[0], np.float64),
            np.ascontiguousarray(speed_points[1], np.int64))
        self.amax = np.asarray(max_acceleration, np.float64)
        self.jmax = np.asarray(max_jerk, np.float64)
        self.dt = float(cycle_s)
        self.recheck_ns = int(recheck_s * 1e9)
        self.hold = hold_m
        self._upto = checker.threshold + 0.05
        self.events: list[Event] = []
        self.min_clearance = np.inf
        self.where = ("", "")
        self.checks = 0
        self.brakes = 0
        # Certified gaps at the last commanded position: to the cell (row 0, all joints
        # move it) and per group of link pairs (only the joints between them do).
        self._masks = np.vstack([np.ones((1, len(self.amax)), bool), checker.group_masks])
        self._gaps = np.full(len(self._masks), -np.inf)
        self._moved = np.zeros(len(self._masks))
        self._reach = np.zeros(len(self._masks))
        self._where_env = ("", "environment")
        self._where_links = ("", "")
        self._q_prev: F64 | None = None
        self._v_prev = np.zeros(len(self.amax))
        self._t_prev = -1
        self._fresh_ns = -(1 << 62)
        self._fresh = np.inf      # the last fresh clearance
        self._state: Status = "free"
        self._free_ns = -(1 << 62)
        self._episode = {"slow": False, "stop": False}
        self._target_gap: tuple[list[float], float] | None = None
        n = len(self.amax)
        self._zero = np.zeros(n)
        # load the compiled bound now, not in the first controller cycle
        checker._k.scaler_bounds(self._zero, self._zero, self._zero, False, 0.0,
                                 np.zeros(n), np.zeros(n), checker.lever, self.vmax,
                                 self.amax, self.jmax, self.dt, self._masks,
                                 np.zeros(len(self._masks)), np.zeros(len(self._masks)))
        self.link_speed(self._zero, self._zero + 1e-3)

    @property
    def _env(self) -> float:
        return float(self._gaps[0])

    @property
    def _links(self) -> float:
        return float(self._gaps[1:].min()) if len(self._gaps) > 1 else float("inf")

    @classmethod
    def for_guide(cls, checker: CollisionChecker, robot: RobotModel, *,
                  velocity_scale: float, acceleration_scale: float, jerk_scale: float,
                  cycle_ns: int, cartesian_limit_m_s: float = 0.25,
                  speed_points: tuple[F64, NDArray[np.int64]] | None = None
                  ) -> CollisionScaler:
        """A scaler for a command generator with the robot's limits times the scales."""
        return cls(checker, max_velocity=robot.max_velocity * velocity_scale,
                   cartesian_limit_m_s=cartesian_limit_m_s,
                   max_acceleration=robot.max_acceleration * acceleration_scale,
                   max_jerk=robot.max_jerk * jerk_scale, cycle_s=cycle_ns * 1e-9,
                   speed_points=speed_points)

    def link_speed(self, q: F64, dq: F64) -> float:
        """The fastest link point's speed (m/s) at ``q`` moving at ``dq`` (n,); without
        speed points the lever arms' bound on it."""
        if self._speed_pts is None:
            return float(self.checker.lever @ np.abs(dq))
        from hgcli.guidance.speed import max_point_speeds

        ch = self.checker
        return float(max_point_speeds(q[None], dq[None], ch._origins, ch._axes,
                                      ch._prismatic, *self._speed_pts)[0])

    def _refresh(self, t_ns: int, q: F64) -> None:
        self.checks += 1
        # exact a little above the band: a bound at its edge would hold a motion whose
        # reach is large at full speed
        cl = self.checker.clearance(q, self._upto)
        self._fresh = cl.distance
        self._fresh_ns = t_ns
        if cl.environment >= self._env:
            self._gaps[0] = cl.environment
            if cl.other == "environment":
                self._where_env = (cl.link, cl.other)
        if cl.links >= self._links and cl.other != "environment":
            self._where_links = (cl.link, cl.other)
        if len(cl.groups):
            np.maximum(self._gaps[1:], cl.groups, out=self._gaps[1:])

    def _target_opens(self, q: F64, target: F64 | None) -> bool:
        """Whether the target is farther from everything than ``q`` (one clearance per
        new target)."""
        if target is None:
            return False
        tl = np.asarray(target, np.float64).tolist()
        if self._target_gap is None or self._target_gap[0] != tl:
            self._target_gap = (tl, self.checker.clearance(np.asarray(tl)).distance)
        return self._target_gap[1] > self._fresh + 1e-6

    def __call__(self, t_ns: int, q: F64, dq: F64, ddq: F64 | None = None,
                 target: F64 | None = None) -> float:
        ch = self.checker
        m = ch.cfg.margin_m
        qa = np.ascontiguousarray(q, np.float64)
        va = np.ascontiguousarray(dq, np.float64)
        if self._q_prev is None:
            self._q_prev = qa.copy()
        if self._t_prev >= 0:
            span = (t_ns - self._t_prev) * 1e-9
        else:
            # The generator starts at rest: from rest (velocity 0 = the zeros it had) the
            # acceleration bound is the jerk over one cycle; moving, the limit.
            span = 0.0 if np.any(va) else self.dt
        ratio, at_rest = ch._k.scaler_bounds(
            qa, va, self._zero if ddq is None else np.ascontiguousarray(ddq, np.float64),
            ddq is not None, span if 0.0 < span <= 1.5 * self.dt else 0.0, self._q_prev,
            self._v_prev, ch.lever, self.vmax, self.amax, self.jmax, self.dt, self._masks,
            self._moved, self._reach)
        self._t_prev = t_ns
        self._gaps -= self._moved
        gap = float(self._gaps.min())
        spare = float((self._gaps - self._reach).min())
        hold = m + self.hold
        if spare < ch.threshold and (spare < hold or t_ns - self._fresh_ns >= self.recheck_ns):
            self._refresh(t_ns, qa)
            gap = float(self._gaps.min())
            spare = float((self._gaps - self._reach).min())
        if gap < self.min_clearance:
            self.min_clearance = gap
            self.where = self._where_env if self._env <= self._links else self._where_links
        # Without a target any motion in the band may close in (the field's reading steps
        # by millimetres between cells, too much to tell a direction by); from rest it may
        # start (the reach of one cycle from rest is below a micrometre).
        closing = (not self._target_opens(qa, target) if target is not None
                   else not at_rest)
        if spare < (hold if closing else m):
            if gap < m and not closing and self._fresh_ns == t_ns:
                # Started inside the margin (nothing else gets there): only backing out.
                self._set(t_ns, "slow", gap)
                return CRAWL
            self.brakes += 1
            self._set(t_ns, "stop", gap)
            return 0.0
        if spare < hold:
            # Moving away from where an approach stopped (``hold_m`` above the margin): at
            # a crawl, whose brake the hold distance covers, until the gap has grown.
            self._set(t_ns, "slow", gap)
            return CRAWL
        if gap >= ch.threshold or not closing or at_rest:
            self._set(t_ns, "free", gap)
            return 1.0
        # Closing in inside the band, the links may move at most the gap's factor of the
        # Cartesian limit. The scale multiplies the joint velocity limits, which that limit
        # keeps far above the speeds guiding uses: find the share of them at which the
        # motion's direction (the fastest joint at ``ratio`` of its limit) reaches that
        # speed. A fixed share would not do: one joint's share means 1.6 m/s of link speed
        # for the KR 5's A1 and 0.1 m/s for its wrist.
        speed = self.link_speed(qa, va)
        allowed = ch.factor(gap) * self.cartesian_limit
        share = ratio * allowed / speed if speed > 0.0 else 1.0
        scale = min(share, 1.0)
        if scale >= MIN_SCALE:  # steps of 2^(1/8): a new scale is a new plan, not every cycle
            scale = 2.0 ** (math.floor(8.0 * math.log2(scale)) / 8.0)
        # below the generator's smallest scale it brakes: that is a stop
        self._set(t_ns, "stop" if scale < MIN_SCALE else "slow", gap)
        return scale

    def _set(self, t_ns: int, state: Status, gap: float) -> None:
        """Track the state; one ``collision_slowdown`` and at most one ``collision_stop``
        per episode (an episode ends after ``EPISODE_NS`` free: held at the margin the
        robot brakes and moves off again many times)."""
        from hgcli.session.artifacts import Event

        if state == self._state:
            return
        was = self._state
        self._state = state
        if state == "free":
            self._free_ns = t_ns
            return
        if was == "free" and t_ns - self._free_ns >= EPISODE_NS:
            self._episode = {"slow": False, "stop": False}
        if self._episode[state]:
            return
        self._episode[state] = True
        link, other = self._where_env if self._env <= self._links else self._where_links
        kind = "collision_stop" if state == "stop" else "collision_slowdown"
        self.events.append(Event(t_ns, kind, -1, link, f"{gap * 1e3:.0f} mm from {other}"))
