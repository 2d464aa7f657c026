"""The robot-clocked command loop: one received packet, one answer, never a wait on compute.

Commands are computed ahead, off the answer path, into a :class:`CommandFeed` (a producer
thread for a recorded trajectory, the guidance for live use). Each packet the loop

1. checks the measured axes against what was sent (:class:`~hgcli.live.monitors.
   FollowingMonitor`);
2. takes the next command ready in the feed, or holds position when none is ready at rest
   (a feed that runs dry while the robot moves is a fault: it brakes);
3. passes it through the boundary (:class:`~hgcli.live.monitors.BoundaryMonitor`), which
   sends only what lies inside every limit;
4. answers with ``AK = command - ASPos`` at connection, echoing the IPOC, and records the
   cycle.

A packet whose Delay counter rose says the robot did not take the last answer (it came
late, or the packet before was lost) and holds the command before it. The boundary then
rolls back to that one and the command the robot missed is sent again before the feed (or
the brake) moves on, so the robot never gets two cycles' step at once; the guidance falls
one cycle further behind the robot's clock, and the feed absorbs it. A lost packet whose
answer was never due looks the same from here and costs one held cycle: the safe reading.

A violation, a stop request (Ctrl-C) or a dry feed switches to the **brake**: the collinear
stop of :mod:`hgcli.guidance.stop` from the last command sent (its velocity and
acceleration from the last two steps), sampled one cycle at a time through the boundary,
then held (a brake the boundary had to cut comes to rest at the acceleration limit: the
loop counts rest only once the step sent is zero). Every packet is answered meanwhile; the
loop ends ``hold_cycles`` after rest (and stops answering: the controller's Timeout then
ends RSI with the robot at rest), or when the robot stops sending.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from hgcli.guidance.stop import CollinearStop
from hgcli.live.monitors import BoundaryMonitor, FollowingMonitor, Violation
from hgcli.live.rsi.endpoint import RsiEndpoint
from hgcli.live.rsi.protocol import RobPacket
from hgcli.robot.model import F64, RobotModel

HOLD, RUN, BRAKE, REST = 0, 1, 2, 3
PHASES = ("hold", "run", "brake", "rest")
REST_STEP = 1e-12      # rad per cycle; a smaller step is rest


class Flag(Protocol):
    def is_set(self) -> bool: ...


class Feed(Protocol):
    """Where the loop takes its commands: :class:`CommandFeed` in this process, or the
    shared-memory ring of :mod:`hgcli.live.rsi.answerer`."""

    @property
    def finished(self) -> bool:
        """The producer has put its last command."""
        ...

    @property
    def released(self) -> Flag:
        """Set once commands may be taken (the loop holds until then)."""
        ...

    def take(self) -> F64 | None:
        """The next command (n,), or None when none is ready."""
        ...

    def take_ahead(self) -> F64 | None:
        """When :meth:`take` had none while moving: the next command of the plan the
        producer wrote ahead of its last one, which :meth:`take` then goes on with until
        the producer takes over again or the plan runs out (None: there is none)."""
        ...

    @property
    def ahead_cycles(self) -> int:
        """The commands taken from a plan ahead so far."""
        ...

    def __len__(self) -> int: ...


class CommandFeed:
    """Joint commands (n,) rad computed ahead, one per cycle, handed to the loop without a
    lock (``deque`` appends and pops are atomic). Nothing is taken before :meth:`release`
    (the loop holds position until then)."""

    def __init__(self) -> None:
        self._rows: deque[F64] = deque()
        self.released = threading.Event()
        self.finished = False          # the producer has put its last command
        self.error: BaseException | None = None
        self.taken = threading.Event()   # set at every command taken (for a producer)

    def put(self, rows: F64) -> None:
        """Commands (m, n) for the next m cycles."""
        self._rows.extend(np.array(rows, np.float64, copy=True))

    def finish(self) -> None:
        self.finished = True

    def release(self) -> None:
        self.released.set()

    def take(self) -> F64 | None:
        if not self.released.is_set():
            return None
        try:
            row = self._rows.popleft()
        except IndexError:
            return None
        self.taken.set()
        return row

    def take_ahead(self) -> F64 | None:
        return None        # a recorded trajectory is computed whole before it is played

    ahead_cycles = 0

    def __len__(self) -> int:
        return len(self._rows)


@dataclass
class LoopRecord:
    """Per cycle: ``ipoc``, ``t_ns`` (arrival, from the first packet), ``answer_ns``
    (arrival → send), ``delay`` (the robot's late counter), ``phase`` (0 hold, 1 run,
    2 brake, 3 rest), ``resent`` (the command the robot missed, sent again), ``measured``
    (K, n) rad (NaN: no AIPos), ``command`` (K, n) rad, ``ak_deg`` (K, n); ``missed`` counts
    the answers the robot did not take, ``ahead`` the times the producer was held up and
    the loop went on along its plan ahead, for ``ahead_cycles`` cycles in all."""

    ipoc: list[int] = field(default_factory=list)
    t_ns: list[int] = field(default_factory=list)
    answer_ns: list[int] = field(default_factory=list)
    delay: list[int] = field(default_factory=list)
    phase: list[int] = field(default_factory=list)
    resent: list[bool] = field(default_factory=list)
    measured: list[F64] = field(default_factory=list)
    command: list[F64] = field(default_factory=list)
    ak_deg: list[list[float]] = field(default_factory=list)
    missed: int = 0
    ahead: int = 0
    ahead_cycles: int = 0

    def arrays(self, n: int) -> dict[str, NDArray[Any]]:
        k = len(self.ipoc)
        return {"ipoc": np.array(self.ipoc, np.int64), "t_ns": np.array(self.t_ns, np.int64),
                "answer_ns": np.array(self.answer_ns, np.int64),
                "delay": np.array(self.delay, np.int64),
                "phase": np.array(self.phase, np.int8),
                "resent": np.array(self.resent, bool),
                "measured": np.array(self.measured, np.float64).reshape(k, n),
                "command": np.array(self.command, np.float64).reshape(k, n),
                "ak_deg": np.array(self.ak_deg, np.float64).reshape(k, n)}


@dataclass(frozen=True)
class LoopEvent:
    """Something the loop did or saw: ``cycle``, ``kind`` (a monitor's check, brake,
    at_rest, link_lost, ...), ``axis`` and one line."""

    cycle: int
    kind: str
    axis: str
    message: str


@dataclass
class LoopResult:
    reason: str
    fault: Violation | None
    record: LoopRecord
    events: list[LoopEvent]
    at_rest: bool
    max_following_error_rad: float


class RsiLoop:
    """Runs the cycle for one connection; :meth:`run` returns when the link ends."""

    def __init__(self, endpoint: RsiEndpoint, robot: RobotModel, boundary: BoundaryMonitor,
                 following: FollowingMonitor, feed: Feed, first: RobPacket,
                 first_arrival: int, *, hold_cycles: int = 25) -> None:
        assert first.aspos is not None and first.aipos is not None
        self.endpoint = endpoint
        self.robot = robot
        self.boundary = boundary
        self.following = following
        self.feed = feed
        self.aspos0 = first.aspos
        self.dt = endpoint.opts.cycle_s
        self.hold_cycles = hold_cycles
        self._first = (first, first_arrival)
        self._stop_reason: str | None = None
        self.phase = HOLD
        self.events: list[LoopEvent] = []
        self.record = LoopRecord()
        self._brake: CollinearStop | None = None
        self._brake_t = 0.0
        self._resend: F64 | None = None      # the command the robot did not take
        self._brake_why = "the trajectory ended"
        self.fault: Violation | None = None
        self._vmax = robot.max_velocity
        self._amax = robot.max_acceleration
        self._jmax = robot.max_jerk

    @property
    def aspos0_rad(self) -> F64:
        return np.radians(np.asarray(self.aspos0, np.float64))

    def request_stop(self, reason: str) -> None:
        """Brake to rest and end (thread-safe: the loop reads it at its next packet)."""
        if self._stop_reason is None:
            self._stop_reason = reason

    def _event(self, kind: str, axis: str, message: str) -> None:
        self.events.append(LoopEvent(len(self.record.ipoc), kind, axis, message))

    def _start_brake(self, why: str) -> None:
        if self.phase in (BRAKE, REST):
            return
        self._brake_why = why
        b = self.boundary
        self._resend = None                 # the brake starts from where the robot is
        v = b.step / self.dt
        a = (b.step - b.prev_step) / (self.dt * self.dt)
        moving = bool(np.any(np.abs(b.step) > REST_STEP))
        self.phase = BRAKE if moving else REST
        if moving:
            self._brake = CollinearStop(b.q, v, a, self._vmax, self._amax, self._jmax)
            self._brake_t = 0.0
            self._event("brake", "", f"{why}: braking, {self._brake.duration * 1e3:.0f} ms to "
                                     "rest")
        else:
            self._event("brake", "", f"{why}: at rest, holding")

    def _next_command(self) -> F64:
        b = self.boundary
        missed = self._resend
        if missed is not None:
            self._resend = None
            return missed
        if self.phase in (HOLD, RUN):
            q = self.feed.take()
            if q is not None:
                self.phase = RUN
                return q
            if self.feed.finished and self.feed.released.is_set() and len(self.feed) == 0:
                self._start_brake("the trajectory ended")
            elif np.any(np.abs(b.step) > REST_STEP):
                q = self.feed.take_ahead()
                if q is not None:
                    self.record.ahead += 1
                    return q
                self._start_brake("no command was ready while moving")
            else:
                return b.q
        # A brake started here sends its first sample now: holding for a cycle first would
        # cut the speed at the acceleration limit, and the brake would then catch up faster.
        if self.phase == BRAKE and self._brake is not None:
            self._brake_t += self.dt
            if self._brake_t >= self._brake.duration:
                self.phase = REST
            return np.asarray(self._brake.at_time(min(self._brake_t, self._brake.duration))[0])
        return b.q

    def run(self) -> LoopResult:
        """Answer packets until the link ends; the first packet is answered first."""
        ep, rec = self.endpoint, self.record
        aspos = self.aspos0
        n = self.robot.dof
        t_first = self._first[1]
        got: tuple[RobPacket, int] | None = self._first
        rest_since: int | None = None
        reason = ""
        deg = 180.0 / math.pi
        last_delay = self._first[0].delay
        while True:
            if got is None:
                reason = "the robot stopped sending"
                if rest_since is None:
                    lost = Violation("link_lost", "", f"the robot sent no packet for "
                                     f"{ep.opts.lost_cycles * self.dt * 1e3:.0f} ms while "
                                     f"{PHASES[self.phase]} (RSI stopped on the robot)")
                    self.fault = self.fault or lost
                    self._event(lost.check, "", lost.message)
                break
            packet, arrival = got
            missed = packet.delay > last_delay >= 0
            if missed:
                self._resend = self.boundary.rollback()
                rec.missed += 1
            if packet.aipos is not None:
                measured = np.radians(np.asarray(packet.aipos, np.float64))
                seen = self.following.observe(measured, missed)
                if seen is not None and self.fault is None and self.phase in (HOLD, RUN):
                    self.fault = seen
                    self._event(seen.check, seen.axis, seen.message)
                    self._start_brake(seen.message)
            else:
                measured = np.full(n, np.nan)
                ep.stats.no_aipos += 1
                if ep.stats.no_aipos == 1:
                    ep.stats.warn("a packet without AIPos: answered, following not checked")
            if self._stop_reason is not None and self.phase in (HOLD, RUN):
                self._event("stop", "", self._stop_reason)
                self._start_brake(self._stop_reason)
            resent = self._resend is not None
            q, broke = self.boundary.enforce(self._next_command())
            if broke is not None and self.phase in (HOLD, RUN):
                if self.fault is None:
                    self.fault = broke
                self._event(broke.check, broke.axis, broke.message)
            ak = [q[i] * deg - aspos[i] for i in range(n)]
            sent = ep.answer(ak, packet.ipoc)
            self.following.sent(q)
            if broke is not None and self.phase in (HOLD, RUN):
                self._start_brake(broke.message)
            rec.ipoc.append(packet.ipoc)
            rec.t_ns.append(arrival - t_first)
            rec.answer_ns.append(sent - arrival)
            rec.delay.append(packet.delay)
            last_delay = packet.delay
            rec.phase.append(self.phase)
            rec.resent.append(resent)
            rec.measured.append(measured)
            rec.command.append(q)
            rec.ak_deg.append(ak)
            if self.phase == REST and float(np.max(np.abs(self.boundary.step))) <= REST_STEP:
                if rest_since is None:
                    rest_since = len(rec.ipoc)
                    self._event("at_rest", "", "at rest")
                if len(rec.ipoc) - rest_since >= self.hold_cycles:
                    reason = (self._stop_reason or (self.fault.message if self.fault else
                                                    self._brake_why))
                    break
            got = ep.receive()
        rec.ahead_cycles = self.feed.ahead_cycles
        return LoopResult(reason, self.fault, rec, self.events,
                          rest_since is not None, self.following.max_error_rad)


def wait_ready(feed: CommandFeed, count: int, timeout_s: float) -> bool:
    """Wait (off the loop's thread) until ``count`` commands are ready or the feed ended."""
    end = time.monotonic() + timeout_s
    while len(feed) < count and not feed.finished and time.monotonic() < end:
        time.sleep(0.001)
    return len(feed) >= count or feed.finished
