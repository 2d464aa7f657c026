"""Record the CPU time a virtual machine's host takes from each core (steal, /proc/stat)
every 20 ms, until stopped with SIGTERM, and write the samples to an .npz: ``t_ns``
(``time.perf_counter_ns``, CLOCK_MONOTONIC, the clock rsi-sim stamps its cycles on) and
``steal_ticks`` (samples × cores, cumulative, in USER_HZ ticks).

    python bench/steal_sampler.py OUT.npz

A separate process, so that the run it watches carries none of its work.
"""

from __future__ import annotations

import signal
import sys
import time
from pathlib import Path
from types import FrameType

import numpy as np

PERIOD_S = 0.02


def per_core_steal(stat: str) -> list[int]:
    """Each core's cumulative steal ticks from the text of /proc/stat."""
    return [int(line.split()[8]) for line in stat.splitlines()
            if line.startswith("cpu") and not line.startswith("cpu ")]


def main() -> None:
    out = Path(sys.argv[1])
    stopped = False

    def stop(_sig: int, _frame: FrameType | None) -> None:
        nonlocal stopped
        stopped = True

    signal.signal(signal.SIGTERM, stop)
    times: list[int] = []
    rows: list[list[int]] = []
    with Path("/proc/stat").open() as stat:
        while not stopped:
            stat.seek(0)
            rows.append(per_core_steal(stat.read()))
            times.append(time.perf_counter_ns())
            time.sleep(PERIOD_S)
    np.savez(out, t_ns=np.array(times, np.int64), steal_ticks=np.array(rows, np.int64))


if __name__ == "__main__":
    main()
