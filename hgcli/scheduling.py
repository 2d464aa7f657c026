"""Real-time scheduling (Linux SCHED_FIFO) for the threads that keep a controller's clock:
the real-time command loop and the threads that answer a robot."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator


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


@contextlib.contextmanager
def priority_raised(priority: int) -> Iterator[bool]:
    """The calling thread under SCHED_FIFO for the block, then as it was. For the threads
    that share the interpreter lock with an answering thread: a holder of the lock that the
    system preempts for ordinary processes would hold the answer up (priority inversion)."""
    if priority <= 0 or not hasattr(os, "sched_getscheduler"):
        yield False
        return
    before = (os.sched_getscheduler(0), os.sched_getparam(0))
    raised = raise_priority(priority)
    try:
        yield raised
    finally:
        if raised:
            with contextlib.suppress(OSError):
                os.sched_setscheduler(0, before[0], before[1])
