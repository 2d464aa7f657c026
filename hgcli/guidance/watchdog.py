"""The stop monitor: a hand that lets go, a lost hand and a stalled stream stop the robot.

Every driver feeds it each frame's status (the solver's ``ST_*``) and asks it every
controller cycle whether to brake. It asks for a stop

- **at once when the controlling hand disengages**: the last hand holding a link leaves
  its zone, opens the pinch or pulls away (``ST_RELEASED``), or is lost by a fault
  (tracking lost, glitch: ``ST_FAULT``). A person who lets go expects the robot to stop,
  not to drive on to where the hand was last (the target can lead the robot); the command
  generator then brakes from its current state (:meth:`CommandGenerator.brake`, the
  verified jerk-limited stop), so the grasped point travels only the braking distance;
- **after ``timeout_s`` without a valid engaged hand** while armed: a stream that stalls
  (no frames at all) while a hand holds a link, or a lost hand that did not come back.

After a release the drivers start the solver over from where the robot stopped (frames
that arrive while it brakes are ignored); after a loss they keep solving, so a hand that
returns in time takes its link back, and only frames with a hand holding a link
(``ST_OK``) give the generator a target, so the stale target of the lost hand is never
driven to.

:attr:`Watchdog.reason` names the last stop (``release``, ``lost`` or ``timeout``); the
drivers record ``release_stop`` events for the first two and ``watchdog_stop`` for the
last.
"""

from __future__ import annotations

from typing import Literal

from hgcli.guidance.types import ST_FAULT, ST_OK, ST_RELEASED

StopReason = Literal["release", "lost", "timeout"]
STOP_WHY: dict[str, str] = {"release": "hand let go", "lost": "hand lost",
                            "timeout": "no valid hand in time"}


class Watchdog:
    """Feed it every frame's status; ask it every controller cycle."""

    def __init__(self, timeout_s: float) -> None:
        self.timeout_ns = round(timeout_s * 1e9)
        self.armed = False
        self.last_ok_ns = 0
        self.reason: StopReason = "timeout"
        self._pending: StopReason | None = None
        self._held = False     # the last frame had a hand holding a link

    def feed(self, t_ns: int, status: int) -> None:
        """A frame's status (``ST_*`` from the solver) at time ``t_ns``."""
        if status == ST_OK:
            self.armed = True
            self.last_ok_ns = t_ns
            self._held = True
            return
        if self._held and status in (ST_RELEASED, ST_FAULT):
            self._pending = "release" if status == ST_RELEASED else "lost"
        self._held = False
        if status == ST_RELEASED:
            self.armed = False
        elif status == ST_FAULT:
            self.armed = True

    @property
    def stop_pending(self) -> bool:
        """A release or loss is waiting to stop the robot at the next :meth:`expired`."""
        return self._pending is not None

    def expired(self, now_ns: int) -> bool:
        """True once (then disarmed) when the robot must stop at ``now_ns``; the reason is
        in :attr:`reason`."""
        if self._pending is not None:
            self.reason = self._pending
            self._pending = None
            # A lost hand may come back (and resume its link) within the timeout; if it
            # does not, the timeout fires too and the drivers start over from rest.
            self.armed = self.reason == "lost"
            return True
        if self.armed and now_ns - self.last_ok_ns > self.timeout_ns:
            self.armed = False
            self.reason = "timeout"
            return True
        return False

    @property
    def event_kind(self) -> str:
        """The event kind of the last stop: ``release_stop`` or ``watchdog_stop``."""
        return "watchdog_stop" if self.reason == "timeout" else "release_stop"
