"""The offline driver: a whole recording through the solver and the command generator.

The solver runs over the frames in compiled passes of ``SOLVE_BLOCK`` frames, ahead of
the controller clock, which runs from the first frame to rest after the last, feeding each
cycle the newest target, the watchdog every frame's status, and the speed-scaling hook
every cycle. A stop (the hand let go or was lost, or the watchdog fired) is the
one place the two stages talk back: the generator brakes at once, and after the robot has
braked to rest, the solver is reset to where it stopped and re-run from the next
frame (frames that arrive while it brakes are ignored). Solving in blocks keeps that
linear: only the rest of the current block is solved twice (re-solving the whole remaining
recording at every stop made a long session with a stop every 30 s quadratic). Cycles at
rest with nothing new to do are filled in bulk.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from hgcli.arrays import I64
from hgcli.guidance.config import GuideConfig
from hgcli.guidance.lead import LeadBound, LeadStats, reanchor_event
from hgcli.guidance.solver import GuidanceSolver
from hgcli.guidance.trajectory import CommandGenerator
from hgcli.guidance.types import ST_OK, EeHook, FrameBatch, GainProvider, SpeedScaler
from hgcli.guidance.watchdog import STOP_WHY, Watchdog
from hgcli.robot.model import F64, RobotModel
from hgcli.session.artifacts import Event
from hgcli.session.model import HandTrack

SETTLE_LIMIT_S = 30.0   # s; the longest the clock runs after the last frame to reach rest
SOLVE_BLOCK = 1024      # frames per solver pass (~17 s at 60 Hz; a pass costs ~4 ms)


@dataclass(frozen=True)
class OfflineResult:
    """Commands ``t_ns`` (M,), ``position``/``velocity``/``acceleration`` (M, n), ``gain``
    (M,) in force; the solver's frames; all events in time order; the stop count and
    worst stop duration (s) of the watchdog, the stops on a release or a lost hand;
    the ``lead`` summary (:class:`hgcli.guidance.lead.LeadStats`); the generator's replan counts."""

    t_ns: I64
    position: F64
    velocity: F64
    acceleration: F64
    gain: F64
    frames: FrameBatch
    events: list[Event]
    watchdog_stops: int
    release_stops: int
    replans: int
    rejected_plans: int
    braking_time_bound_s: float
    lead: dict[str, Any]


class _Blocks:
    """The solver's results for the frames, solved a block ahead of the clock.

    What it keeps is what solving the whole recording once, and again from the next frame
    after each solver reset, gives: the frames before a restart from the solve in force
    then, the rest from the new one. ``statuses``, ``gains`` (lists) and ``targets`` (clamped
    into ``[lower, upper]``, (B, n)) are the current block's, frames ``start .. end - 1``.
    """

    def __init__(self, solver: GuidanceSolver, hands: HandTrack, lower: F64,
                 upper: F64, *, follow: bool = False) -> None:
        self.solver = solver
        self.hands = hands
        self.count = len(hands.t_ns)
        self.lower, self.upper = lower, upper
        self.done: list[FrameBatch] = []
        # With ``follow`` (the bounded lead) a frame with a hand engaged may have to be
        # pulled back to the commanded robot before the next frame is solved: blocks end
        # at the first engaged frame, and while a hand is engaged they are one frame long.
        self.follow = follow
        self._tight = False
        self._solve(0)

    def _run(self, start: int, stop: int) -> FrameBatch:
        h = self.hands
        return self.solver.run(h.t_ns[start:stop], h.position[start:stop],
                               h.flags[start:stop], h.orientation[start:stop])

    def _solve(self, start: int) -> None:
        stop = min(start + (1 if self._tight else SOLVE_BLOCK), self.count)
        # (the end-effector hook keeps its own state per engagement, which a second solve
        # would not undo: with it, frames are solved one at a time)
        if self.follow and self.solver.ee is not None:
            stop = start + 1
        saved = self.solver.save_state() if self.follow and stop - start > 1 else None
        b = self._run(start, stop)
        if saved is not None:
            engaged = np.flatnonzero((b.link >= 0).any(axis=1))
            if engaged.size and start + int(engaged[0]) + 1 < stop:
                # Solve again up to the first engaged frame (that frame moves nothing):
                # the frames after it must see the robot's state.
                self.solver.restore_state(saved)
                stop = start + int(engaged[0]) + 1
                b = self._run(start, stop)
        if self.follow:
            self._tight = bool((b.link[-1] >= 0).any()) if len(b.t_ns) else False
        self.batch, self.start, self.end = b, start, stop
        self.statuses: list[int] = b.status.tolist()
        self.gains: list[float] = b.gain.tolist()
        # every frame's target clamped at once (what set_target does per frame, the same)
        self.targets: F64 = np.minimum(np.maximum(b.target, self.lower), self.upper)

    def pull_back(self, f: int, q: F64) -> None:
        """Frame ``f`` (the last one solved) leads the robot too far: its target becomes
        ``q`` (n,), and the solver re-anchors there."""
        i = f - self.start
        if f != self.end - 1:
            raise AssertionError("a pull-back of a frame that is not the last one solved")
        self.batch.grasp_local[i] = self.solver.reanchor(q)
        self.batch.target[i] = self.solver.q
        self.targets[i] = np.minimum(np.maximum(self.solver.q, self.lower), self.upper)

    def ensure(self, f: int) -> None:
        """Solve on, with the solver's current state, until frame ``f`` is solved."""
        while self.end <= f and self.end < self.count:
            self.done.append(self.batch)
            self._solve(self.end)

    def restart(self, f: int, q: F64) -> None:
        """Reset the solver at joint values ``q`` (n,) and solve again from frame ``f``."""
        self.ensure(f - 1)           # frames before f keep the results of the old state
        self.solver.reset(q)
        self._tight = False
        if f >= self.count:
            return
        b, keep = self.batch, f - self.start
        cut = int(self.hands.t_ns[f])
        self.done.append(FrameBatch(b.t_ns[:keep], b.target[:keep], b.link[:keep],
                                    b.status[:keep], b.grasp_local[:keep], b.gain[:keep],
                                    [e for e in b.events if e.t_ns < cut]))
        self._solve(f)

    def finish(self) -> FrameBatch:
        """All frames' results as one batch (frames not reached are solved now)."""
        self.ensure(self.count - 1)
        parts = [*self.done, self.batch]
        return FrameBatch(
            np.concatenate([p.t_ns for p in parts]),
            np.concatenate([p.target for p in parts]),
            np.concatenate([p.link for p in parts]),
            np.concatenate([p.status for p in parts]),
            np.concatenate([p.grasp_local for p in parts]),
            np.concatenate([p.gain for p in parts]),
            [e for p in parts for e in p.events],
        )


def _bound_lead(lead: LeadBound, stats: LeadStats, blocks: _Blocks, f: int, t_ns: int,
                commanded: F64, events: list[Event]) -> None:
    """Frame ``f`` (solved, at ``t_ns``) within the lead bound of the commanded joints
    ``commanded`` (n,): its target pulled back and the grasp re-anchored when it leads too
    far; the lead recorded in ``stats`` (and a ``reanchor`` event per run of pulls)."""
    i = f - blocks.start
    link = blocks.batch.link[i]
    if link[0] < 0 and link[1] < 0:
        stats.frame(False, t_ns, 0.0, 0.0)
        return
    bounded = lead.apply(blocks.batch.target[i], commanded, link, blocks.batch.grasp_local[i])
    if bounded.slide_m > 0.0:
        blocks.pull_back(f, bounded.q)
    if stats.frame(True, t_ns, bounded.lead_m, bounded.slide_m):
        events.append(reanchor_event(t_ns, bounded))


def _stop(dog: Watchdog, gen: CommandGenerator, blocks: _Blocks, f: int, now: int,
          events: list[Event]) -> bool:
    """The stop the monitor asks for at ``now``: brake from the current state, record the
    event; returns whether the solver must start over once the robot rests. After a loss
    the solver goes on (the hand may resume its link); else it starts over, at once when
    the robot is already at rest."""
    duration = gen.brake()
    events.append(Event(now, dog.event_kind, -1, "",
                        f"{STOP_WHY[dog.reason]}: braking {duration * 1e3:.0f} ms"))
    start_over = dog.reason != "lost"
    if start_over and not gen.braking:
        blocks.restart(f, gen.p)
    return gen.braking and start_over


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
    lead = LeadBound(robot, solver.zones, cfg.lead_bound_m)
    lead_stats = LeadStats(cfg.lead_bound_m)
    blocks = _Blocks(solver, hands, gen.lower, gen.upper, follow=True)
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
    k = 0
    f = 0                       # next frame to absorb
    current_gain = float(cfg.gain)
    ignore_until = -1           # frames before this index are ignored (braking)
    brake_pending = False
    times: list[int] = t_f.tolist()
    while k < capacity:
        now = t0 + k * cycle
        while f < count and times[f] <= now:
            if f >= ignore_until:
                if f >= blocks.end:
                    blocks.ensure(f)
                i = f - blocks.start
                _bound_lead(lead, lead_stats, blocks, f, times[f], gen.p, events)
                status = blocks.statuses[i]
                dog.feed(times[f], status)
                if status == ST_OK:   # only a held link moves the target (watchdog.py)
                    gen.set_clamped_target(blocks.targets[i])
                current_gain = blocks.gains[i]
            f += 1
        if dog.expired(now):
            brake_pending = _stop(dog, gen, blocks, f, now, events)
        if f >= count and not gen.moving and not brake_pending and not dog.armed:
            break
        # Cycles until the next thing to decide: a frame arrives or the watchdog's deadline.
        stop_k = capacity
        if f < count:
            stop_k = -(-(times[f] - t0) // cycle)
        if dog.stop_pending:
            stop_k = k + 1
        elif dog.armed:
            stop_k = min(stop_k, (dog.last_ok_ns + dog.timeout_ns - t0) // cycle + 1)
        if speed_scaler is not None or brake_pending:
            stop_k = k + 1
        stop_k = max(k + 1, min(stop_k, capacity))
        if speed_scaler is not None:
            gen.set_speed_scale(speed_scaler(now, gen.p, gen.v, gen.a, gen.target))
        done = gen.advance(stop_k - k, pos, vel, acc, k, until_rest=f >= count)
        gains[k:k + done] = current_gain
        k += done
        if brake_pending and not gen.braking:
            brake_pending = False
            # Frames up to now arrived while braking: ignore them.
            while f < count and times[f] <= now + cycle:
                f += 1
            ignore_until = f
            blocks.restart(f, gen.p)
    t_ns = t0 + np.arange(k, dtype=np.int64) * cycle
    batch = blocks.finish()
    all_events = sorted(batch.events + events, key=lambda e: e.t_ns)
    stops = sum(e.kind == "watchdog_stop" for e in events)
    release_stops = sum(e.kind == "release_stop" for e in events)
    return OfflineResult(t_ns, pos[:k].copy(), vel[:k].copy(), acc[:k].copy(),
                         gains[:k].copy(), batch, all_events, stops, release_stops,
                         gen.replans, gen.rejected, gen.braking_time_bound(),
                         lead_stats.summary())
