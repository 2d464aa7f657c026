"""``guide --realtime --rsi``: live guidance on the robot's clock.

:class:`RsiClock` is the cycle clock the real-time command loop of
:mod:`hgcli.guidance.realtime` takes instead of its own sleep: the loop computes each
command one cycle ahead and hands it over with :meth:`RsiClock.deliver`; :meth:`RsiClock.wait`
lets it compute the next one once the robot has taken one (so the guidance runs at the
robot's rate, ``LOOKAHEAD`` commands ahead of the answer). The answers themselves come from
an :class:`~hgcli.live.rsi.loop.RsiLoop` on its own thread, which never waits on the
guidance: without a command ready it holds at rest, and brakes if it runs dry while moving.
:meth:`RsiClock.connect` starts the link and returns the robot's measured joints, which
the guidance starts from.
"""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np

from hgcli.errors import LiveError
from hgcli.live.monitors import BoundaryMonitor, FollowingMonitor, Limits, corr_window
from hgcli.live.rsi.drive import DriveOptions, loop_report
from hgcli.live.rsi.endpoint import RsiEndpoint
from hgcli.live.rsi.loop import CommandFeed, LoopResult, RsiLoop
from hgcli.robot.model import F64, RobotModel
from hgcli.scheduling import raise_priority

LOOKAHEAD = 2             # commands computed ahead of the robot
SEED_WARN_DEG = 5.0       # a measured pose this far from the session's seed is reported


class RsiClock:
    """The robot's clock and sink for the real-time loop (see the module docstring)."""

    def __init__(self, robot: RobotModel, zones: Any, opts: DriveOptions) -> None:
        self.robot = robot
        self.zones = zones
        self.opts = opts
        self.feed = CommandFeed()
        self.endpoint: RsiEndpoint | None = None
        self.loop: RsiLoop | None = None
        self._done = threading.Event()
        self._result: list[LoopResult] = []
        self._errors: list[BaseException] = []
        self.warnings: list[str] = []
        self.cycle_ns = round(opts.endpoint.cycle_s * 1e9)
        self._limits: tuple[F64, F64] | None = None

    def connect(self, seed: F64) -> F64:
        """Listen, take the robot's first packet, start answering; the measured joints."""
        FollowingMonitor(self.robot.joint_names).warm()
        self.endpoint = RsiEndpoint(self.opts.endpoint)
        first, arrival = self.endpoint.connect()
        assert first.aspos is not None and first.aipos is not None
        aspos0 = np.radians(np.asarray(first.aspos, np.float64))
        measured = np.radians(np.asarray(first.aipos, np.float64))
        lim = self.opts.corr_limits_deg
        window = corr_window(aspos0, lim if len(lim) > 1 else lim[0])
        boundary = BoundaryMonitor(self.robot, self.zones,
                                   Limits.for_robot(self.robot, self.opts.endpoint.cycle_s,
                                                    window=window))
        boundary.start(aspos0)
        self._limits = (boundary.limits.lower.copy(), boundary.limits.upper.copy())
        following = FollowingMonitor(self.robot.joint_names,
                                     bound_rad=np.radians(self.opts.following_deg),
                                     delay_cycles=self.opts.following_delay)
        self.loop = RsiLoop(self.endpoint, self.robot, boundary, following, self.feed, first,
                            arrival, hold_cycles=self.opts.hold_cycles)
        off = np.degrees(np.abs(measured - np.asarray(seed, np.float64)))
        if float(off.max()) > SEED_WARN_DEG:
            j = int(np.argmax(off))
            self.warnings.append(f"the robot's {self.robot.joint_names[j]} is {off[j]:.1f} deg "
                                 "from the session's seed joints: guidance starts from the "
                                 "robot's measured pose")
        threading.Thread(target=self._serve, name="rsi", daemon=True).start()
        self.feed.release()
        return measured.copy()

    def _serve(self) -> None:
        raise_priority(self.opts.priority)
        assert self.loop is not None
        try:
            self._result.append(self.loop.run())
        except BaseException as err:     # surfaced by close()
            self._errors.append(err)
        finally:
            self._done.set()
            self.feed.taken.set()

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
        while len(self.feed) >= LOOKAHEAD:
            if self._done.is_set():
                return None
            self.feed.taken.wait(0.01)
            self.feed.taken.clear()
        return None if self._done.is_set() else time.perf_counter_ns()

    def deliver(self, k: int, position: F64, velocity: F64, acceleration: F64) -> None:
        """The next cycle's command (n,) rad, queued for the robot's next answer."""
        self.feed.put(np.asarray(position, np.float64)[None])

    def is_late(self, due_ns: int, done_ns: int) -> bool:
        """Computed after the robot took the command ahead of it: the answer loop then
        holds or brakes (counted in the link's report), so here it counts as late."""
        return done_ns - due_ns > self.cycle_ns

    def close(self, reason: str) -> dict[str, Any]:
        """Brake to rest and end the link; the link's report."""
        if self.loop is None or self.endpoint is None:
            return {}
        self.loop.request_stop(reason)
        self._done.wait(30.0)
        self.endpoint.close()
        if self._errors:
            raise LiveError(f"the RSI loop failed: {self._errors[0]}") from self._errors[0]
        if not self._result:
            raise LiveError("the RSI loop did not end within 30 s")
        report = loop_report(self._result[0], self.endpoint, self.robot.dof)
        report["warnings"] = self.warnings
        return report
