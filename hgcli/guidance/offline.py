"""The offline driver: a whole recording through the solver and the command generator.

The solver runs over all frames in one compiled pass; then the controller clock runs from
the first frame to rest after the last, feeding each cycle the newest target, the watchdog
every frame's status, and the speed-scaling hook (issue 7) every cycle. A watchdog stop is
the one place the two stages talk back: after the robot has braked to rest, the solver is
reset to where it stopped and re-run from the next frame (frames that arrive while it
brakes are ignored). Cycles at rest with nothing new to do are filled in bulk.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hgcli.guidance.config import GuideConfig
from hgcli.guidance.solver import EeHook, FrameBatch, GainProvider, GuidanceSolver
from hgcli.guidance.trajectory import CommandGenerator
from hgcli.guidance.watchdog import Watchdog
from hgcli.robot.model import F64, RobotModel
from hgcli.session.artifacts import Event
from hgcli.session.model import HandTrack

I64 = NDArray[np.int64]
SETTLE_LIMIT_S = 30.0   # s; the longest the clock runs after the last frame to reach rest


class SpeedScaler(Protocol):
    """Collision awareness (issue 7): a factor in [0, 1] on the velocity limits for the
    next cycle, from the time and the current command (position, velocity (n,))."""

    def __call__(self, t_ns: int, q: F64, dq: F64) -> float: ...


@dataclass(frozen=True)
class OfflineResult:
    """Commands ``t_ns`` (M,), ``position``/``velocity``/``acceleration`` (M, n), ``gain``
    (M,) in force; the solver's frames; all events in time order; the stop count and
    worst stop duration (s) of the watchdog; the generator's replan counts."""

    t_ns: I64
    position: F64
    velocity: F64
    acceleration: F64
    gain: F64
    frames: FrameBatch
    events: list[Event]
    watchdog_stops: int
    replans: int
    rejected_plans: int
    braking_time_bound_s: float


def _splice(batch: FrameBatch, tail: FrameBatch, start: int) -> FrameBatch:
    """``batch`` with frames from ``start`` on replaced by ``tail``."""
    keep = [e for e in batch.events if e.t_ns < int(batch.t_ns[start])]
    return FrameBatch(
        batch.t_ns,
        np.concatenate([batch.target[:start], tail.target]),
        np.concatenate([batch.link[:start], tail.link]),
        np.concatenate([batch.status[:start], tail.status]),
        np.concatenate([batch.grasp_local[:start], tail.grasp_local]),
        np.concatenate([batch.gain[:start], tail.gain]),
        keep + tail.events,
    )


def run_offline(robot: RobotModel, base2world: ArrayLike, cfg: GuideConfig, hands: HandTrack,
                q0: ArrayLike, *, gain: GainProvider | None = None, ee: EeHook | None = None,
                speed_scaler: SpeedScaler | None = None,
                solver: GuidanceSolver | None = None) -> OfflineResult:
    """Guide ``robot`` (at ``base2world``, starting at rest at ``q0`` (n,)) by ``hands``."""
    solver = solver or GuidanceSolver(robot, base2world, cfg, q0, gain=gain, ee=ee)
    gen = CommandGenerator(robot, cfg, solver.q, solver.zones)
    dog = Watchdog(cfg.watchdog_s)
    t_f = hands.t_ns
    count = len(t_f)
    batch = solver.run(t_f, hands.position, hands.flags, hands.orientation)
    n = robot.dof
    cycle = cfg.cycle_ns
    t0 = int(t_f[0]) if count else 0
    span = (int(t_f[-1]) - t0) if count else 0
    capacity = span // cycle + 2 + int(SETTLE_LIMIT_S * 1e9) // cycle
    pos = np.empty((capacity, n))
    vel = np.zeros((capacity, n))
    acc = np.zeros((capacity, n))
    gains = np.empty(capacity)
    events: list[Event] = []
    stops = 0
    k = 0
    f = 0                       # next frame to absorb
    current_gain = float(cfg.gain)
    ignore_until = -1           # frames before this index are ignored (braking)
    brake_pending = False
    times: list[int] = t_f.tolist()
    statuses: list[int] = batch.status.tolist()
    gains_f: list[float] = batch.gain.tolist()
    # every frame's target clamped into the joint ranges at once (what set_target does
    # per frame, elementwise the same)
    targets = np.minimum(np.maximum(batch.target, gen.lower), gen.upper)
    while k < capacity:
        now = t0 + k * cycle
        while f < count and times[f] <= now:
            if f >= ignore_until:
                dog.feed(times[f], statuses[f])
                gen.set_clamped_target(targets[f])
                current_gain = gains_f[f]
            f += 1
        if dog.expired(now):
            duration = gen.brake()
            stops += 1
            events.append(Event(now, "watchdog_stop", -1, "",
                                f"braking {duration * 1e3:.0f} ms"))
            brake_pending = gen.braking
            if not brake_pending:
                solver.reset(gen.p)
                if f < count:
                    batch = _splice(batch, solver.run(t_f[f:], hands.position[f:],
                                                      hands.flags[f:],
                                                      hands.orientation[f:]), f)
                    statuses, gains_f = batch.status.tolist(), batch.gain.tolist()
                    targets = np.minimum(np.maximum(batch.target, gen.lower), gen.upper)
        if f >= count and not gen.moving and not brake_pending and not dog.armed:
            break
        # Cycles until the next thing to decide: a frame arrives or the watchdog's deadline.
        stop_k = capacity
        if f < count:
            stop_k = -(-(times[f] - t0) // cycle)
        if dog.armed:
            stop_k = min(stop_k, (dog.last_ok_ns + dog.timeout_ns - t0) // cycle + 1)
        if speed_scaler is not None or brake_pending:
            stop_k = k + 1
        stop_k = max(k + 1, min(stop_k, capacity))
        if speed_scaler is not None:
            gen.set_speed_scale(speed_scaler(now, gen.p, gen.v))
        done = gen.advance(stop_k - k, pos, vel, acc, k, until_rest=f >= count)
        gains[k:k + done] = current_gain
        k += done
        if brake_pending and not gen.braking:
            brake_pending = False
            solver.reset(gen.p)
            # Frames up to now arrived while braking: ignore them.
            while f < count and times[f] <= now + cycle:
                f += 1
            ignore_until = f
            if f < count:
                batch = _splice(batch, solver.run(t_f[f:], hands.position[f:],
                                                  hands.flags[f:], hands.orientation[f:]), f)
                statuses, gains_f = batch.status.tolist(), batch.gain.tolist()
                targets = np.minimum(np.maximum(batch.target, gen.lower), gen.upper)
    t_ns = t0 + np.arange(k, dtype=np.int64) * cycle
    all_events = sorted(batch.events + events, key=lambda e: e.t_ns)
    return OfflineResult(t_ns, pos[:k].copy(), vel[:k].copy(), acc[:k].copy(),
                         gains[:k].copy(), batch, all_events, stops, gen.replans,
                         gen.rejected, gen.braking_time_bound())
