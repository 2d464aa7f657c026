"""Raw joint targets → commands at the controller rate, jerk-limited, within every limit.

:class:`CommandGenerator` is an online trajectory generator around ruckig (the
jerk-limited successor of the Reflexxes library the paper used). Each controller cycle it
returns the next (position, velocity, acceleration). It replans from the current state
when the target changes, when the speed scale changes, and every ``REPLAN_S`` while moving,
with:

- the robot's velocity, acceleration and jerk limits (times the config's scales);
- the **Cartesian speed limit** on the tool and every point of every link: the joint
  velocity limits become ``min(vmax_j, c |target_j - q_j|)`` (all joints share one cruise
  time, so the motion follows the target direction), with ``c`` such that moving along
  that direction brings no link point above ``speed_margin`` times the limit. Every new
  plan is then **verified**: its commands up to the next replan are sampled and the
  exact speed of every link's box corners computed, and on at 3 and 6 cycles after that
  and over the time a joint needs to stop accelerating, as the next plan cannot bend the
  speed sooner (:func:`hgcli.guidance.speed.window_speed`); while any exceeds
  ``HARD_SHARE`` of the limit, ``c`` is lowered by the excess and the plan remade. The
  verification also covers, at every sampled command, the **stop that can follow it**
  (:class:`hgcli.guidance.stop.CollinearStop`, whose link speeds are bounded by its two
  ends), so a brake from any command sent stays under the limit: the acceleration a
  joint carries cannot push the speed over while it stops (jerk is limited). When no new
  plan passes, the generator keeps its plan only if it (and the stops from it) is under
  ``HARD_SHARE`` at every remaining cycle, else brakes, a brake being verified at every
  cycle to rest. Since the generator replans at least every ``REPLAN_S`` while moving,
  every command it emits lies in a verified window, brakes included;
- a speed scale 0..1 from outside (collision awareness) multiplying the velocity
  limits; 0 brakes to rest;
- **position limits by construction**: targets are clamped into the joint ranges, and a
  new plan is only accepted when its position extrema stay inside them; otherwise the
  generator brakes (if the brake stays inside) or keeps following its previous plan, which
  was inside and ends at rest. So the commanded positions never leave the limits.

``brake()`` (the watchdog) plans ruckig's time-synchronised stop, else the collinear stop
(always under the speed limit from a verified command), else ruckig's per-joint stop:
the first that stays inside the position limits and under the speed limit at every cycle
(and, for ruckig's, within the collinear stop's travel per joint, which the collision
scaler's braking reach counts on). While none verifies, the plan goes on and the next
cycle tries again.
"""

from __future__ import annotations

from bisect import bisect_left
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from hgcli.guidance.config import GuideConfig
from hgcli.guidance.speed import plan_limits, window_speed
from hgcli.guidance.stop import CollinearStop, travel_bound
from hgcli.guidance.zones import ZoneSet
from hgcli.robot.model import F64, RobotModel

REPLAN_S = 0.02       # s; replan this often while moving (the Jacobian changes with q)
LIMIT_TOL = 1e-9      # rad (m); numerical slack on position limits
MIN_SPEED_SCALE = 1e-3
HARD_SHARE = 0.95     # verified plans keep every link point below this share of the limit
RETRIES = 4


class CommandGenerator:
    """Controller-rate commands from raw targets (ruckig inside, the speed limit inside).

    ``q0`` (n,) the start (at rest). :meth:`update` is the per-cycle call for live use;
    :meth:`set_target`, :meth:`set_speed_scale`, :meth:`brake` and :meth:`step` are the
    same thing in pieces, for drivers that decide per cycle.
    """

    def __init__(self, robot: RobotModel, cfg: GuideConfig, q0: ArrayLike,
                 zones: ZoneSet, *, limits: tuple[F64, F64] | None = None) -> None:
        """``limits``: joint position ranges (lower, upper (n,)) narrower than the robot's,
        such as a controller's correction window; the commands stay inside both."""
        import ruckig

        self._rk = ruckig
        self.robot = robot
        self.cfg = cfg
        self.dof = robot.dof
        self.dt = cfg.cycle_ns * 1e-9
        self.vmax = robot.max_velocity * cfg.velocity_scale
        self.amax = robot.max_acceleration * cfg.acceleration_scale
        self.jmax = robot.max_jerk * cfg.jerk_scale
        lo, hi = robot.lower, robot.upper
        if limits is not None:
            lo = np.maximum(lo, np.asarray(limits[0], np.float64))
            hi = np.minimum(hi, np.asarray(limits[1], np.float64))
        self._lo_list, self._hi_list = lo.tolist(), hi.tolist()
        self.lower = lo + LIMIT_TOL
        self.upper = hi - LIMIT_TOL
        self.cart_limit = cfg.cartesian_speed_limit_m_s
        self.margin = cfg.speed_margin
        self._zones = zones
        self._origins = np.ascontiguousarray(robot.segment_origins)
        self._axes = np.ascontiguousarray(robot.axes)
        self._prismatic = np.ascontiguousarray(robot.is_prismatic)
        self._otg = ruckig.Ruckig(self.dof)
        self._inp = ruckig.InputParameter(self.dof)
        self._inp.max_acceleration = self.amax.tolist()
        self._inp.max_jerk = self.jmax.tolist()
        self._inp.target_velocity = [0.0] * self.dof       # every plan ends at rest
        self._inp.target_acceleration = [0.0] * self.dof
        self._inp.control_interface = ruckig.ControlInterface.Position
        self._position_mode = True
        # Two ruckig trajectories take turns as the plan and the spare a new plan is
        # computed into; the plan may also be a CollinearStop (a brake).
        self._pair = (ruckig.Trajectory(self.dof), ruckig.Trajectory(self.dof))
        self._plan: Any = self._pair[0]
        self._spare: Any = self._pair[1]
        self._inv_jerk = 1.0 / self.jmax
        self._no_stop = np.zeros(self.dof)   # brakes are followed to rest: no stop after
        self._has_plan = False
        self._stopping = False     # the plan is a brake
        self._plan_t = 0.0
        self._duration = 0.0
        self._final: F64 | None = np.zeros(self.dof)   # None: not computed yet
        q = robot.check_joints(q0, what="start joint values")
        self.p = np.clip(np.asarray(q, dtype=np.float64), lo, hi)
        self.v = np.zeros(self.dof)
        self.a = np.zeros(self.dof)
        self.target = self.p.copy()
        # The target as a list too: comparing lists is several times cheaper than numpy's
        # elementwise compare + any() on (n,) arrays, and ruckig takes lists.
        self._target_list: list[float] = self.target.tolist()
        self.speed_scale = 1.0
        self.braking = False
        self._dirty = False
        self._since = 0
        self._replan_every = max(1, round(REPLAN_S / self.dt))
        settle = int(np.ceil(float(np.max(self.amax / self.jmax)) / self.dt))
        near = np.arange(1, self._replan_every + 1)
        # After the window: 3 and 6 cycles on, where a plan's speed still rises with the
        # acceleration its joints have (the hypothesis safety test found plans peaking
        # there, unseen), then over the time a joint needs to stop accelerating (a / j).
        r = self._replan_every
        far = np.array([r + 3.0, r + 6.0, r + settle / 2.0, r + settle])
        self._window = (np.concatenate([near, far]) * self.dt).tolist()
        # Samples (W, 3, n) of (position, velocity, acceleration) at the window's instants,
        # written through a flat view in one assignment (row-by-row copies of ruckig's lists
        # cost more than the samples). The accepted plan's buffer is swapped in as the
        # cache: its first replan_every rows are the plan's verified commands.
        self._wbuf = np.empty((len(self._window), 3, self.dof))
        self._cbuf = np.empty_like(self._wbuf)
        self._wflat = self._wbuf.reshape(-1)
        self._cflat = self._cbuf.reshape(-1)
        # The plan time after c cycles, accumulated as the per-cycle loop accumulates it,
        # so the cached cycles end a plan at exactly the cycle the loop would.
        acc_t: list[float] = []
        t = 0.0
        for _ in range(self._replan_every):
            t += self.dt
            acc_t.append(t)
        self._acc_t = acc_t
        self._end_cycle = self._replan_every + 1   # the cached cycle that ends the plan
        self._cycle = 0            # cycles since the current plan started
        self._vlim = self.vmax * self.speed_scale
        self._vel_limits = np.empty(self.dof)
        self.replans = 0
        self.rejected = 0
        self._row_p = np.empty((1, self.dof))
        self._row_v = np.empty((1, self.dof))
        self._row_a = np.empty((1, self.dof))

    # ---- inputs --------------------------------------------------------------------------
    def set_target(self, q: ArrayLike) -> None:
        """A new raw target (n,); clamped into the joint ranges. Ignored while braking."""
        if self.braking:
            return
        self.set_clamped_target(np.minimum(np.maximum(q, self.lower), self.upper))

    def set_clamped_target(self, tgt: F64) -> None:
        """A new raw target (n,) already inside ``[lower, upper]`` (as
        ``minimum(maximum(q, lower), upper)`` gives it: the offline driver clamps all
        frames at once). Ignored while braking."""
        if self.braking:
            return
        tl = tgt.tolist()
        if tl != self._target_list:
            self.target = tgt
            self._target_list = tl
            self._dirty = True

    def set_speed_scale(self, scale: float) -> None:
        """Scale the velocity limits by ``scale`` in [0, 1] (collision awareness). A brake
        under way is not replanned (it is the fastest stop there is); the scale holds for
        the plans after it."""
        s = float(np.clip(scale, 0.0, 1.0)) if np.isfinite(scale) else 0.0
        if s != self.speed_scale:
            self.speed_scale = s
            self._vlim = self.vmax * s
            if not self.braking:
                self._dirty = True

    def brake(self) -> float:
        """Stop as fast as the limits allow; the target becomes where it stops. Returns
        the time to rest (s)."""
        self.braking = True
        self._dirty = False
        if not self.moving:
            self.braking = False
            return 0.0
        if self._plan_brake():
            self.target = self._final_position().copy()
            self._target_list = self.target.tolist()
            return self._duration
        # The brake would leave the limits: the current plan stops inside them, and the
        # next cycle tries to brake again.
        self.target = self._final_position().copy()
        self._target_list = self.target.tolist()
        self._dirty = True
        return self._duration - self._plan_t

    # ---- the cycle -----------------------------------------------------------------------
    @property
    def moving(self) -> bool:
        return self._has_plan

    def step(self) -> tuple[F64, F64, F64]:
        """Advance one controller cycle; returns (position, velocity, acceleration) (n,)."""
        self.advance(1, self._row_p, self._row_v, self._row_a, 0)
        return self.p, self.v, self.a

    def advance(self, count: int, pos: F64, vel: F64, acc: F64, start: int, *,
                until_rest: bool = False) -> int:
        """Advance up to ``count`` cycles with no new input, writing rows ``start ..`` of
        ``pos``, ``vel``, ``acc`` (M, n): the same as that many calls of :meth:`step`,
        faster. With ``until_rest`` it stops after the cycle that reaches rest. Returns the
        number of cycles advanced."""
        i = 0
        dt = self.dt
        while i < count:
            if self._dirty or (self._has_plan and not self.braking
                               and self._since >= self._replan_every):
                self._replan()
            k = start + i
            if not self._has_plan:
                if until_rest and i > 0:
                    return i
                pos[k:start + count] = self.p
                vel[k:start + count] = 0.0
                acc[k:start + count] = 0.0
                self._since += count - i
                self.v = np.zeros(self.dof)
                self.a = np.zeros(self.dof)
                return count
            if self._dirty:      # a brake that did not verify: try again next cycle
                m = 1
            elif self.braking:
                m = count - i
            else:
                m = max(1, min(count - i, self._replan_every - self._since))
            # Cycles within the plan's verified samples are copied in bulk: the same
            # values, times and plan end as the per-cycle loop below would give.
            c = self._cycle
            hi = min(c + m, self._replan_every)
            if hi > c:
                end = self._end_cycle
                last = min(hi, end - 1)          # the last cycle served from the cache
                if last > c:
                    buf = self._cbuf
                    e = k + last - c
                    pos[k:e] = buf[c:last, 0]
                    vel[k:e] = buf[c:last, 1]
                    acc[k:e] = buf[c:last, 2]
                    k = e
                stop = min(hi, end)
                self._plan_t = self._acc_t[stop - 1]
                self._since += stop - c
                self._cycle = stop
                m -= stop - c
                if end <= hi:                   # the plan ends in this chunk: at rest
                    self._end_plan(pos, vel, acc, k)
                    k += 1
                    m = 0
            plan = self._plan
            for _ in range(m):
                self._plan_t += dt
                self._since += 1
                self._cycle += 1
                if self._plan_t >= self._duration:
                    self._end_plan(pos, vel, acc, k)
                    k += 1
                    break
                pos[k], vel[k], acc[k] = plan.at_time(self._plan_t)
                k += 1
            i = k - start
            self.p = pos[k - 1].copy()
            self.v = vel[k - 1].copy()
            self.a = acc[k - 1].copy()
        return count

    def preview(self, out: F64) -> F64:
        """The current plan's next ``len(out)`` samples, as :meth:`step` would give them with
        no new input and no replan, into ``out`` (m, 3, n) (position, velocity,
        acceleration); the generator's state is not touched. A robot's link that cannot
        wait for the guidance follows these for a few cycles (:meth:`resync` then)."""
        t, dt = self._plan_t, self.dt
        for i in range(len(out)):
            t += dt
            if not self._has_plan or t >= self._duration:
                out[i:, 0] = self._final_position() if self._has_plan else self.p
                out[i:, 1:] = 0.0
                break
            out[i] = self._plan.at_time(t)
        return out

    def resync(self, samples: F64) -> None:
        """The robot ran ``samples`` (m, 3, n) of :meth:`preview` on its own (the guidance
        was held up): carry on from the last of them, which becomes the current state. A
        brake is planned anew from there; any other plan is remade from there toward the
        target at the next step. Until a new plan passes, the plan followed goes on at the
        robot's time, where its samples are the robot's."""
        m = len(samples)
        if not self._has_plan:        # at rest: the robot held too
            self._since += m
            return
        self.p = np.array(samples[-1, 0], np.float64)
        self.v = np.array(samples[-1, 1], np.float64)
        self.a = np.array(samples[-1, 2], np.float64)
        self._plan_t += m * self.dt
        self._cycle += m
        self._final = None
        if self.braking:
            if self._plan_brake():
                self.target = self._final_position().copy()
                self._target_list = self.target.tolist()
            return
        self._since = self._replan_every
        self._dirty = True

    def _end_plan(self, pos: F64, vel: F64, acc: F64, k: int) -> None:
        """Write the plan's end, at rest, into row ``k``; the generator has no plan then."""
        pos[k] = self._final_position()
        vel[k] = 0.0
        acc[k] = 0.0
        self._has_plan = False
        self.braking = False

    def update(self, target_q: ArrayLike, speed_scale: float | None = None) -> tuple[F64, F64,
                                                                                     F64]:
        """One controller cycle toward ``target_q`` (n,)."""
        self.set_target(target_q)
        if speed_scale is not None:
            self.set_speed_scale(speed_scale)
        return self.step()

    # ---- planning ------------------------------------------------------------------------
    def _velocity_limits(self, shrink: float) -> F64:
        """Joint velocity limits (n,) toward the target; ``shrink`` in (0, 1] lowers them."""
        z = self._zones
        out = self._vel_limits
        plan_limits(self.p, self.target, self._vlim, self.margin * self.cart_limit * shrink,
                    self._origins, self._axes, self._prismatic, z.check_points,
                    z.check_segment, out)
        return out

    def _window_speed(self, traj: Any, start: float = 0.0, *, stops: bool = True) -> float:
        """The fastest link point over a plan's commands after ``start`` s: every cycle up to
        the next replan (the commands that will be sent unless a new plan comes), then at
        two instants over the time a joint needs to stop accelerating (a / j), so that a
        plan that would run into the limit after the window is not taken either. With
        ``stops``, also over the collinear stop from each of these commands (so that a
        watchdog brake from any command sent stays under the limit)."""
        end = float(traj.duration) - start
        at = traj.at_time
        flat: list[float] = []
        times = self._window
        if start != 0.0 or end <= times[-1]:   # (a fresh plan longer than the window: as is)
            times = [start + (tau if tau < end else end) for tau in times]
        for t in times:
            q, v, a = at(t)
            flat += q
            flat += v
            flat += a
        self._wflat[:] = flat
        z = self._zones
        return window_speed(self._wbuf, self._origins, self._axes, self._prismatic,
                            z.check_points, z.check_segment,
                            self._inv_jerk if stops else self._no_stop)

    def _inside(self, traj: Any) -> bool:
        """Whether a plan's position extrema (over its whole duration) lie in the limits."""
        lo, hi = self._lo_list, self._hi_list
        for j, ext in enumerate(traj.position_extrema):   # one per joint
            if ext.min < lo[j] or ext.max > hi[j]:
                return False
        return True

    def _final_position(self) -> F64:
        """Where the current plan comes to rest (n,)."""
        if self._final is None:
            self._final = np.array(self._plan.at_time(self._duration)[0])
        return self._final

    def _accept(self, plan: Any = None, *, stop: bool = False) -> None:
        """Make ``plan`` (default: the spare ruckig trajectory) the plan followed; ``stop``
        when it is a brake."""
        if plan is None:
            plan = self._spare
            self._spare = self._pair[0] if plan is self._pair[1] else self._pair[1]
        self._plan = plan
        self._stopping = stop
        self._has_plan = True
        self._plan_t = 0.0
        self._duration = float(self._plan.duration)
        self._final = None    # most plans are replaced before they end: only on demand
        self._since = 0
        self._cycle = 0
        # the plan was just verified: its first samples are in the window buffer, which
        # becomes the cache (the next verification writes into the other one)
        self._cbuf, self._wbuf = self._wbuf, self._cbuf
        self._cflat, self._wflat = self._wflat, self._cflat
        self._end_cycle = bisect_left(self._acc_t, self._duration) + 1

    def _replan(self) -> None:
        self._dirty = False
        self._since = 0
        if self.speed_scale < MIN_SPEED_SCALE or self.braking:
            # brake once: a stop replanned from its own states would keep restarting its
            # ramp (and never reach its full deceleration). While no brake verifies (each
            # would leave a limit from this state) the plan goes on, and the next cycle
            # tries again.
            if self.moving and not self._stopping and not self._plan_brake():
                self._dirty = True
            return
        p, v, a = self.p.tolist(), self.v.tolist(), self.a.tolist()
        target = self._target_list
        if not (target != p or any(v) or any(a)):
            self._has_plan = False
            return
        rk = self._rk
        inp = self._inp
        if not self._position_mode:   # the brake left the input in velocity control
            inp.control_interface = rk.ControlInterface.Position
            self._position_mode = True
        inp.synchronization = rk.Synchronization.Time
        inp.current_position = p
        inp.current_velocity = v
        inp.current_acceleration = a
        inp.target_position = target
        self.replans += 1
        hard = HARD_SHARE * self.cart_limit
        shrink = 1.0
        for _ in range(RETRIES):
            inp.max_velocity = self._velocity_limits(shrink).tolist()
            try:
                result = self._otg.calculate(inp, self._spare)
            except (RuntimeError, ValueError, rk.RuckigError):  # unknown result codes too
                result = rk.Result.Error
            if result != rk.Result.Working:
                # ruckig's time synchronisation can fail numerically: plan each joint alone
                inp.synchronization = rk.Synchronization.No
                continue
            if not self._inside(self._spare):
                break
            fastest = self._window_speed(self._spare)
            if fastest <= hard:
                self._accept()
                return
            shrink *= 0.97 * hard / fastest
        self.rejected += 1
        if not self.moving:
            return
        # No new plan: a fallback that is verified at every cycle to its end, since the
        # window of the next replan may not be met either (the speed can keep rising
        # after a window, with the acceleration a joint still has).
        if self._stopping:
            return  # a brake, verified to rest: braking anew would restart its ramp
        if self._full_speed(self._plan, self._plan_t, stops=True) <= hard:
            return  # keep the previous plan: it stays inside the limits and ends at rest
        self._plan_brake()

    def _plan_brake(self) -> bool:
        """Replace the plan by a stop that stays inside the position limits and under the
        speed limit, verified at every cycle to rest: ruckig's time-synchronised stop
        (the shortest: it keeps the deceleration a joint already has), else the collinear
        stop (:mod:`hgcli.guidance.stop`, which the plans' verification keeps under the
        limit), else each joint as fast as it can. False when none is safe."""
        rk = self._rk
        if self._ruckig_stop(rk.Synchronization.Time):
            return True
        stop = CollinearStop(self.p, self.v, self.a, self.vmax, self.amax, self.jmax)
        if stop.within_velocity and self._safe_stop(stop):
            self._accept(stop, stop=True)
            return True
        return self._ruckig_stop(rk.Synchronization.No)

    def _ruckig_stop(self, sync: Any) -> bool:
        """Plan ruckig's stop (velocity control to rest) with synchronisation ``sync``; take
        it if it is safe and no joint of it travels farther than in the collinear stop
        from the same state (:func:`hgcli.guidance.stop.travel_bound`): time
        synchronisation may stretch a joint's profile, and the collision scaler's reach
        bound (:func:`hgcli.guidance.collision_kernels.motion_bounds`) counts on it."""
        rk = self._rk
        inp = self._inp
        inp.control_interface = rk.ControlInterface.Velocity
        self._position_mode = False
        inp.current_position = self.p.tolist()
        inp.current_velocity = self.v.tolist()
        inp.current_acceleration = self.a.tolist()
        inp.max_velocity = np.maximum(self.vmax, np.abs(self.v)).tolist()
        inp.synchronization = sync
        try:
            result = self._otg.calculate(inp, self._spare)
        except (RuntimeError, ValueError, rk.RuckigError):  # unknown result codes too
            return False
        travel = travel_bound(self.v, self.a, self.amax, self.jmax)
        if result == rk.Result.Working and self._safe_stop(self._spare,
                                                          travel * (1.0 + 1e-9) + 1e-12):
            self._accept(stop=True)
            return True
        return False

    def _safe_stop(self, stop: Any, joint_travel: F64 | None = None) -> bool:
        """A stop is followed without replans, so it is verified at every cycle to rest
        (the window first: its samples become the cached commands); with ``joint_travel``
        (n,) no joint may travel farther than that (its path summed over the cycles, plus
        what turning back inside a cycle can add: a dt² / 4 for each cycle whose end
        velocities change sign or reach zero)."""
        if not (self._inside(stop) and self._window_speed(stop, stops=False) <= self.cart_limit):
            return False
        samples = self._cycle_samples(stop)
        if self._samples_speed(samples, stops=False) > self.cart_limit:
            return False
        if joint_travel is None:
            return True
        end = stop.at_time(stop.duration)
        way = np.vstack([self.p[None], samples[:, 0], [end[0]]])
        path = np.sum(np.abs(np.diff(way, axis=0)), axis=0)
        # Between two samples a joint travels |dp| unless it turns back there (its sampled
        # velocity changes sign or reaches zero); a turn adds at most a dt^2 / 4.
        vel = np.vstack([self.v[None], samples[:, 1], [end[1]]])
        prod = vel[:-1] * vel[1:]
        turns = np.sum((prod < 0.0) | ((prod == 0.0) & ((vel[:-1] != 0.0) | (vel[1:] != 0.0))),
                       axis=0)
        return bool(np.all(path + turns * self.amax * (self.dt * self.dt / 4.0)
                           <= joint_travel))

    def _cycle_samples(self, traj: Any, start: float = 0.0) -> F64:
        """(position, velocity, acceleration) (M, 3, n) of a plan at every cycle after
        ``start`` s up to its end, at the times the cycle loop samples it (``start`` plus
        ``dt`` per cycle)."""
        dt = self.dt
        end = float(traj.duration)
        at = traj.at_time
        flat: list[float] = []
        t = start + dt
        while t < end:
            q, v, a = at(t)
            flat += q
            flat += v
            flat += a
            t += dt
        return np.array(flat).reshape(-1, 3, self.dof)

    def _samples_speed(self, samples: F64, *, stops: bool) -> float:
        """The fastest link point over ``samples`` (M, 3, n), and with ``stops`` over the
        collinear stop from each of them."""
        if not len(samples):
            return 0.0
        z = self._zones
        return window_speed(samples, self._origins, self._axes, self._prismatic,
                            z.check_points, z.check_segment,
                            self._inv_jerk if stops else self._no_stop)

    def _full_speed(self, traj: Any, start: float = 0.0, *, stops: bool = False) -> float:
        """The fastest link point at every cycle of a plan after ``start`` s up to its
        end, and with ``stops`` over the collinear stop from each of these cycles."""
        return self._samples_speed(self._cycle_samples(traj, start), stops=stops)

    def braking_time_bound(self) -> float:
        """An upper bound (s) on any stop from within the limits: ``max v/a + 2 max a/j``
        over the joints (the collinear stop's ramp takes at most ``max a/j``, its stop at
        most ``max v/a + max a/j``; a ruckig stop per joint less)."""
        return float(np.max(self.vmax / self.amax) + 2.0 * np.max(self.amax / self.jmax))
