"""A jerk-limited stop whose joint velocities move on straight segments (the safe brake).

From a moving state ``(p, v, a)`` no stop can avoid the velocity the acceleration still
carries: with jerk at most ``j``, joint j's velocity rises by at least ``a_j^2 / (2 j_j)``
before it can fall. The fastest stop of each joint on its own (what ruckig plans) makes
these rises peak at different times, so the robot's link speeds during it are not bounded
by anything the state shows. :class:`CollinearStop` brakes in two phases instead:

1. **Ramp.** Every joint's acceleration goes to zero linearly in the same time
   ``T = max_j |a_j| / j_j`` (jerk ``a_j / T``, within each joint's limit). The joint
   velocities move on the straight segment from ``v`` to ``v' = v + a T / 2``.
2. **Stop.** From ``(v', 0)`` the velocities shrink along ``v'`` to zero with one
   jerk-limited profile ``lambda(t)`` from 1 to 0, its acceleration and jerk bounded by the
   joint that needs the most (``min_j a_j / |v'_j|``, ``min_j j_j / |v'_j|``).

A link point's speed is convex in the joint velocities (it is the norm of a linear map),
so along both segments it never exceeds the larger of its values at ``v`` and ``v'``
(for the joint values of the start; the joints move a little while braking, and the
generator verifies the stop at every cycle). The command generator checks both ends at
every command it sends (:func:`hgcli.guidance.speed.window_speed`), so this stop is
always there under the Cartesian speed limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from hgcli.robot.model import F64


@dataclass(frozen=True)
class Extremum:
    """A joint's smallest and largest position over a stop (as ruckig's ``Bound`` has)."""

    min: float
    max: float


class CollinearStop:
    """The two-phase stop from ``(p, v, a)`` (n,) within ``vmax``, ``amax``, ``jmax`` (n,).

    Offers what the command generator uses of a ruckig trajectory: ``duration``,
    ``at_time(t)`` (position, velocity, acceleration lists) and ``position_extrema``.
    ``within_velocity`` is False when the ramp's end ``v'`` exceeds a velocity limit (the
    stop must not be used then).
    """

    def __init__(self, p: ArrayLike, v: ArrayLike, a: ArrayLike, vmax: F64, amax: F64,
                 jmax: F64) -> None:
        self.p = np.asarray(p, dtype=np.float64)
        self.v = np.asarray(v, dtype=np.float64)
        self.a = np.asarray(a, dtype=np.float64)
        self.ramp = float(np.max(np.abs(self.a) / jmax))
        ramp = self.ramp
        self.v1 = self.v + 0.5 * ramp * self.a
        self.p1 = self.p + self.v * ramp + self.a * (ramp * ramp / 3.0)
        self.within_velocity = bool(np.all(np.abs(self.v1) <= vmax * (1.0 + 1e-12)))
        speed = np.abs(self.v1)
        moving = speed > 0.0
        if np.any(moving):
            acc = float(np.min(amax[moving] / speed[moving]))   # on lambda, per s^2
            jerk = float(np.min(jmax[moving] / speed[moving]))  # on lambda, per s^3
            acc = min(acc, math.sqrt(jerk))                     # too short to reach it
            self._acc, self._jerk = acc, jerk
            self._t1 = acc / jerk                               # jerk phases
            self._t2 = 1.0 / acc - acc / jerk                   # constant deceleration
        else:
            self._acc = self._jerk = self._t1 = self._t2 = 0.0
        self.duration = ramp + 2.0 * self._t1 + self._t2
        self.position_extrema = self._extrema()

    def _ramp_at(self, t: float) -> tuple[F64, F64, F64]:
        ramp = self.ramp
        if ramp <= 0.0:
            return self.p.copy(), self.v.copy(), self.a.copy()
        a = self.a
        return (self.p + self.v * t + a * (t * t / 2.0 - t ** 3 / (6.0 * ramp)),
                self.v + a * (t - t * t / (2.0 * ramp)),
                a * (1.0 - t / ramp))

    def _lam(self, t: float) -> tuple[float, float, float]:
        """The stop's profile at ``t`` s after the ramp: (integral, lambda, d lambda / dt)."""
        acc, jerk, t1, t2 = self._acc, self._jerk, self._t1, self._t2
        if jerk == 0.0:
            return 0.0, 0.0, 0.0
        if t <= t1:
            return t - jerk * t ** 3 / 6.0, 1.0 - jerk * t * t / 2.0, -jerk * t
        l1 = 1.0 - acc * acc / (2.0 * jerk)
        i1 = t1 - jerk * t1 ** 3 / 6.0
        if t <= t1 + t2:
            s = t - t1
            return i1 + l1 * s - acc * s * s / 2.0, l1 - acc * s, -acc
        l2 = l1 - acc * t2
        i2 = i1 + l1 * t2 - acc * t2 * t2 / 2.0
        s = min(t - t1 - t2, t1)
        return (i2 + l2 * s - acc * s * s / 2.0 + jerk * s ** 3 / 6.0,
                max(l2 - acc * s + jerk * s * s / 2.0, 0.0), -acc + jerk * s)

    def at_time(self, t: float) -> tuple[list[float], list[float], list[float]]:
        """(position, velocity, acceleration) at ``t`` s after the start, each (n,)."""
        if t <= self.ramp:
            p, v, a = self._ramp_at(max(t, 0.0))
            return p.tolist(), v.tolist(), a.tolist()
        if t >= self.duration:          # at rest where the stop ends
            integral, lam, dlam = self._lam(2.0 * self._t1 + self._t2)[0], 0.0, 0.0
        else:
            integral, lam, dlam = self._lam(t - self.ramp)
        v1 = self.v1
        return ((self.p1 + v1 * integral).tolist(), (v1 * lam).tolist(),
                (v1 * dlam).tolist())

    def _extrema(self) -> list[Extremum]:
        """Per joint: the ramp's velocity is monotonic (its derivative keeps the sign of
        ``a``) and may cross zero once, the stop's keeps its sign; so the extrema lie at
        the start, the crossing, the ramp's end and the final position."""
        candidates = [self.p, self.p1, np.asarray(self.at_time(self.duration)[0])]
        ramp = self.ramp
        if ramp > 0.0:
            # v + a t - a t^2 / (2 T) = 0  ->  t^2 - 2 T t - 2 T v / a = 0
            with np.errstate(divide="ignore", invalid="ignore"):
                disc = ramp * ramp + 2.0 * ramp * self.v / self.a
                root = ramp - np.sqrt(np.maximum(disc, 0.0))
            ok = (self.a != 0.0) & (disc >= 0.0) & (root > 0.0) & (root < ramp)
            if np.any(ok):
                t = np.where(ok, root, 0.0)
                cross = self.p + self.v * t + self.a * (t * t / 2.0 - t ** 3 / (6.0 * ramp))
                candidates.append(np.where(ok, cross, self.p))
        stack = np.stack(candidates)
        return [Extremum(float(lo), float(hi))
                for lo, hi in zip(stack.min(axis=0), stack.max(axis=0), strict=True)]


def travel_bound(v: ArrayLike, a: ArrayLike, amax: F64, jmax: F64) -> F64:
    """How far (rad or m, (n,)) each joint travels at most in :class:`CollinearStop` from
    velocity ``v`` and acceleration ``a`` (n,): the ramp at most ``|v'| T`` (its velocity
    runs straight from ``v`` to ``v' = v + a T / 2``, ``|v'| <= |v| + |a| T / 2``), the
    stop exactly ``|v'| D / 2``, since ``lambda`` falls from 1 to 0 point-symmetrically
    about its middle, in ``D <= max |v'| / a_max + max a_max / j_max``. The command
    generator takes another brake only if no joint of it travels farther (the collision
    scaler's braking reach counts on it).
    """
    va, aa = np.abs(np.asarray(v, np.float64)), np.abs(np.asarray(a, np.float64))
    ramp = float(np.max(aa / jmax))
    v1 = va + 0.5 * aa * ramp
    stop = float(np.max(v1 / amax)) + float(np.max(amax / jmax))
    out: F64 = v1 * (ramp + 0.5 * stop)
    return out
