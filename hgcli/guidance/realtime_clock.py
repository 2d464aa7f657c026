"""When the real-time loop computes a command: the cycle-clock seam.

The command loop asks its :class:`CycleClock` to wait for cycle ``k``, computes the cycle's
command, and hands it back to the clock. Today's clock is :class:`TimerClock`: cycle ``k``
is due at ``start + k T`` on our clock, it sleeps until then, and a command ready after its
slot ended (``start + (k + 1) T``) is late. The clock hands nothing on: the command goes
to the recorded trajectory, the live MCAP file and the viewer.

A robot driver that owns the clock implements the same three calls: over KUKA RSI each
packet received from the controller is one cycle (``wait`` returns when it arrived),
``deliver`` sends the cycle's command back as the answer to that packet, and a command
not answered within the controller's window is late. Such a clock ``connect``s after the
warm-up (the guidance then starts from the robot's measured joints), may narrow the joint
ranges the guidance plans in (``position_limits``: the robot's correction window, which
its controller enforces too), its ``wait`` returns None once the link has ended, and
``close`` brings the robot to rest and reports. A robot's clock does not wait for the
guidance: with ``plan_ahead`` > 0, ``deliver`` also gets the plan's next samples after the
command, which the link follows on its own while the guidance is held up; ``take_over``
then tells the loop which cycles the robot ran that way, so it carries on from there.
"""

from __future__ import annotations

import time
from typing import Any, Protocol

from hgcli.robot.model import F64


class CycleClock(Protocol):
    """The controller cycle's timing (see the module docstring)."""

    plan_ahead: int     # samples of the plan after each command for ``deliver`` (0: none)

    def connect(self, seed: F64) -> F64:
        """Start the controller's link (after the warm-up); the joints (n,) the guidance
        starts from: a robot's measured ones, or ``seed`` where there is no robot."""
        ...

    def position_limits(self) -> tuple[F64, F64] | None:
        """After :meth:`connect`: the lower and upper joint positions (n,) every command
        must stay within, when narrower than the robot's joint limits (else None)."""
        ...

    def start(self, start_ns: int) -> None:
        """The loop's first cycle is due at perf-counter time ``start_ns``."""

    def wait(self, k: int) -> int | None:
        """Return when cycle ``k`` is to be computed, with its due time (perf ns); None
        once the controller's link has ended."""
        ...

    def deliver(self, k: int, position: F64, velocity: F64, acceleration: F64,
                ahead: F64 | None) -> None:
        """Cycle ``k``'s command (n,) each, as soon as it is computed; ``ahead`` the plan's
        next ``plan_ahead`` samples (m, 3, n) (position, velocity, acceleration), or None."""

    def take_over(self, k: int) -> F64 | None:
        """After :meth:`wait` for cycle ``k``: None, or the samples (m, 3, n) of a plan
        ahead the robot ran on its own for cycles ``k .. k + m - 1`` while the guidance
        was held up; the guidance carries on from the last of them, at cycle ``k + m``."""
        ...

    def is_late(self, due_ns: int, done_ns: int) -> bool:
        """Whether a command computed at ``done_ns`` for a cycle due at ``due_ns`` came
        too late."""
        ...

    def close(self, reason: str) -> dict[str, Any] | None:
        """Bring the controller to rest and end its link; its report (None: no link)."""
        ...


class TimerClock:
    """Cycles at absolute deadlines ``start + k cycle_ns`` (a held-up loop catches up
    cycle by cycle, each counted late, so the recorded trajectory stays continuous)."""

    plan_ahead = 0

    def __init__(self, cycle_ns: int) -> None:
        self.cycle_ns = cycle_ns
        self.start_ns = 0

    def connect(self, seed: F64) -> F64:
        return seed

    def position_limits(self) -> tuple[F64, F64] | None:
        return None

    def start(self, start_ns: int) -> None:
        self.start_ns = start_ns

    def wait(self, k: int) -> int | None:
        due = self.start_ns + k * self.cycle_ns
        now = time.perf_counter_ns()
        if now < due:
            time.sleep((due - now) * 1e-9)
        return due

    def deliver(self, k: int, position: F64, velocity: F64, acceleration: F64,
                ahead: F64 | None) -> None:
        return None

    def take_over(self, k: int) -> F64 | None:
        return None

    def is_late(self, due_ns: int, done_ns: int) -> bool:
        return done_ns > due_ns + self.cycle_ns

    def close(self, reason: str) -> dict[str, Any] | None:
        return None
