"""The watchdog: no valid engaged hand for too long brings the robot to a controlled stop.

It is armed while a hand holds a link, and stays armed when the hand is lost by a fault
(tracking lost, glitch), but not when the hand lets go on purpose (leaves the zone, opens
the pinch): then the robot finishes the motion the hand asked for. It fires when armed and
the last frame with a valid engaged hand is more than ``timeout_s`` old, whether frames
keep arriving (a hand that is not tracked) or not (a stalled stream). The command
generator then brakes to rest as fast as its limits allow.
"""

from __future__ import annotations

from hgcli.guidance.types import ST_FAULT, ST_OK, ST_RELEASED


class Watchdog:
    """Feed it every frame's status; ask it every controller cycle."""

    def __init__(self, timeout_s: float) -> None:
        self.timeout_ns = round(timeout_s * 1e9)
        self.armed = False
        self.last_ok_ns = 0

    def feed(self, t_ns: int, status: int) -> None:
        """A frame's status (``ST_*`` from the solver) at time ``t_ns``."""
        if status == ST_OK:
            self.armed = True
            self.last_ok_ns = t_ns
        elif status == ST_RELEASED:
            self.armed = False
        elif status == ST_FAULT and not self.armed:
            self.armed = True

    def expired(self, now_ns: int) -> bool:
        """True once (then disarmed) when the robot must stop at ``now_ns``."""
        if self.armed and now_ns - self.last_ok_ns > self.timeout_ns:
            self.armed = False
            return True
        return False
