"""``guide --realtime --rsi``: live guidance on the robot's clock.

:class:`RsiClock` is the cycle clock the real-time command loop of
:mod:`hgcli.guidance.realtime` takes instead of its own sleep: the loop computes each
command one cycle ahead and hands it over with :meth:`RsiClock.deliver`; :meth:`RsiClock.wait`
lets it compute the next one once the robot has taken one (so the guidance runs at the
robot's rate, ``LOOKAHEAD`` commands ahead of the answer), each with the plan's next
``PLAN_AHEAD_S`` after it: while the guidance is held up (this machine's scheduler, a
virtual machine's host), the robot goes on along that plan, and :meth:`RsiClock.take_over`
hands the guidance back the cycles it ran so, a few cycles ahead of the robot, to carry on
from (:class:`~hgcli.live.rsi.answerer.SharedFeed`). The answers themselves come from
an :class:`~hgcli.live.rsi.loop.RsiLoop` in a process of its own
(:mod:`hgcli.live.rsi.answerer`), which never waits on the guidance: without a command
ready it holds at rest, and brakes if it runs dry while moving. :meth:`RsiClock.connect`
starts the link and returns the robot's measured joints, which the guidance starts from.
With ``record_dir`` (the session) :meth:`RsiClock.close` writes what was received and sent
per cycle there, as ``drive`` does (:mod:`hgcli.session.drive_record`).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from hgcli.errors import LiveError
from hgcli.live.rsi.answerer import Answerer
from hgcli.live.rsi.drive import DriveOptions, loop_report, save_record
from hgcli.robot.model import F64, RobotModel

# Commands computed ahead of the robot: each one more is a cycle (4 ms) more latency from
# hand to robot. Three did not outlast the guidance's longest stalls (bench/rsi_live.py).
LOOKAHEAD = 2
# The plan after each command that the robot follows on its own while the guidance is held
# up, then brakes: long enough for the stalls seen here (12 to 36 ms, when the virtual
# machine's host takes a core away), short enough that a hand let go meanwhile is
# answered within the watchdog's bound plus this.
PLAN_AHEAD_S = 0.05
TAKE_OVER_CYCLES = 2      # how far ahead of the robot the guidance takes over again
KEEP_PLANS = 4            # plans ahead kept by sequence number, for a take-over
SEED_WARN_DEG = 5.0       # a measured pose this far from the session's seed is reported
POLL_S = 2e-4             # how often a waiting guidance looks whether the robot took one
ALIVE_EVERY = 50          # polls between checks that the answering process still runs


class RsiClock:
    """The robot's clock and sink for the real-time loop (see the module docstring)."""

    def __init__(self, robot: RobotModel, zones: Any, opts: DriveOptions,
                 record_dir: Path | None = None) -> None:
        self.robot = robot
        self.record_dir = record_dir
        self.zones = zones
        self.opts = opts
        self.answerer: Answerer | None = None
        self.warnings: list[str] = []
        self.cycle_ns = round(opts.endpoint.cycle_s * 1e9)
        self._limits: tuple[F64, F64] | None = None
        self._ended = False
        self.plan_ahead = max(1, round(PLAN_AHEAD_S / opts.endpoint.cycle_s))
        self._plans: dict[int, tuple[int, F64]] = {}   # sequence → first cycle, samples
        self.taken_over = 0
        # How close the guidance came to leaving the robot without a command: the cycles
        # it found every command taken, and the longest it was away between two looks.
        self.caught_up = 0
        self.longest_away_ns = 0
        self._looked_ns: int | None = None

    def connect(self, seed: F64) -> F64:
        """Start the answering process, take the robot's first packet, start answering;
        the measured joints."""
        self.answerer = Answerer(self.robot, self.zones, self.opts)
        try:
            connected = self.answerer.connect()
        except BaseException:
            self.answerer.kill()
            self.answerer = None
            raise
        self._limits = (connected.lower, connected.upper)
        measured = np.asarray(connected.measured, np.float64)
        off = np.degrees(np.abs(measured - np.asarray(seed, np.float64)))
        if float(off.max()) > SEED_WARN_DEG:
            j = int(np.argmax(off))
            self.warnings.append(f"the robot's {self.robot.joint_names[j]} is {off[j]:.1f} deg "
                                 "from the session's seed joints: guidance starts from the "
                                 "robot's measured pose")
        return measured.copy()

    def position_limits(self) -> tuple[F64, F64] | None:
        """The joint limits ∩ the correction window the boundary enforces: the guidance
        plans inside them, so dragging toward the window's edge slows and stops there
        instead of tripping the boundary."""
        return self._limits

    def start(self, start_ns: int) -> None:
        """Nothing to do: the robot's packets set the pace."""

    def wait(self, k: int) -> int | None:
        """Block until the robot has room for another command; when that was (perf ns),
        or None once the link ended."""
        a = self.answerer
        if a is None or self._ended:
            return None
        polls = 0
        self.caught_up += len(a.feed) == 0
        while len(a.feed) >= LOOKAHEAD:
            polls += 1
            if a.feed.loop_done or (polls % ALIVE_EVERY == 0 and not a.alive()):
                self._ended = True
                return None
            self._look()
            time.sleep(POLL_S)
        self._look()
        if a.feed.loop_done:
            self._ended = True
            return None
        return time.perf_counter_ns()

    def _look(self) -> None:
        now = time.perf_counter_ns()
        if self._looked_ns is not None:
            self.longest_away_ns = max(self.longest_away_ns, now - self._looked_ns)
        self._looked_ns = now

    def deliver(self, k: int, position: F64, velocity: F64, acceleration: F64,
                ahead: F64 | None) -> None:
        """Cycle ``k``'s command (n,) rad, queued for the robot's answer of that cycle,
        then the plan ``ahead`` (m, 3, n) after it."""
        if self.answerer is None or self._ended:
            return
        feed = self.answerer.feed
        feed.put(k, np.asarray(position, np.float64))
        if ahead is not None:
            seq = feed.put_ahead(k + 1, ahead)
            self._plans[seq] = (k + 1, ahead.copy())
            if len(self._plans) > KEEP_PLANS:
                del self._plans[min(self._plans)]

    def take_over(self, k: int) -> F64 | None:
        """The samples (m, 3, n) the robot ran on its own from cycle ``k``, when it went
        onto a plan ahead: the guidance carries on ``TAKE_OVER_CYCLES`` ahead of the robot
        (None: it did not, or the plan runs out first, and the robot brakes at its end)."""
        if self.answerer is None or self._ended:
            return None
        feed = self.answerer.feed
        got = feed.ahead_taken()
        if got is None:
            return None
        seq, robot_next = got
        plan = self._plans.get(seq)
        if plan is None:
            return None
        first, samples = plan
        resume = max(robot_next + TAKE_OVER_CYCLES, k + 1)
        if not first <= k < resume <= first + len(samples):
            return None
        feed.take_over(resume)
        self.taken_over += 1
        ran: F64 = samples[k - first:resume - first]
        return ran

    def is_late(self, due_ns: int, done_ns: int) -> bool:
        """Computed after the robot took the command ahead of it: the answer loop then
        holds or brakes (counted in the link's report), so here it counts as late."""
        return done_ns - due_ns > self.cycle_ns

    def close(self, reason: str) -> dict[str, Any]:
        """Brake to rest and end the link; the link's report (and the record written)."""
        if self.answerer is None:
            return {}
        result, stats = self.answerer.finish(reason)
        if result is None:
            raise LiveError("the RSI loop did not end within 30 s")
        report = loop_report(result, stats, self.opts.endpoint.cycle_s, self.robot.dof)
        report["warnings"] = self.warnings
        report["guidance_took_over"] = self.taken_over
        report["guidance_caught_up"] = self.caught_up
        report["guidance_longest_away_ms"] = self.longest_away_ns * 1e-6
        if self.record_dir is not None:
            path = save_record(self.record_dir, result, report, self.robot.joint_names,
                               source="guide")
            report["record"] = str(path)
        return report
