"""Real-time scheduling for a thread that answers a controller's clock."""

from __future__ import annotations

import contextlib
import os


def raise_priority(priority: int) -> bool:
    """Put the calling thread under SCHED_FIFO at ``priority`` (1-99, Linux; the thread's
    waits block, so it takes the CPU only when a packet comes). False when 0 or not
    allowed (no CAP_SYS_NICE / rtprio limit): it then runs at normal priority."""
    if priority <= 0 or not hasattr(os, "sched_setscheduler"):
        return False
    with contextlib.suppress(OSError):
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(min(priority, 99)))
        return True
    return False
