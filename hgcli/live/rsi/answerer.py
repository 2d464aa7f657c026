"""The RSI loop in a process of its own, fed through shared memory.

Live guidance computes in Python threads (frames, commands, outputs) that hold the
interpreter lock for hundreds of microseconds at a time, inside ruckig or a compiled
kernel. An answering thread in the same process waits for that lock after every packet,
which alone costs the robot's 4 ms cycle a third of a millisecond at the median and
milliseconds in the tail. So :class:`Answerer` starts the loop of
:mod:`hgcli.live.rsi.loop` (its endpoint and monitors too) in a child process with its own
interpreter: the guidance hands it commands through a ring of rows in shared memory
(:class:`SharedFeed`), and gets the loop's record back when it ends.

The child never waits on the guidance: with no command ready it holds, or brakes if it was
moving. When the guidance process goes away (a crash, a kill), the child's end of the pipe
closes: it brakes the robot to rest and ends, answering every packet until then.
"""

from __future__ import annotations

import contextlib
import gc
import multiprocessing as mp
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from hgcli.errors import LiveError
from hgcli.robot.model import F64, RobotModel

RING_ROWS = 64          # commands the guidance may be ahead (it keeps a few at most)
START_TIMEOUT_S = 60.0  # the child's start-up: imports and loading compiled kernels


class SharedFeed:
    """Commands (n,) one per cycle in a ring of shared memory: the guidance writes a row,
    then moves the write count; the loop reads the row, then moves the read count (each
    count has one writer, and x86 keeps the stores in order). The loop's view offers what
    :class:`~hgcli.live.rsi.loop.CommandFeed` does."""

    def __init__(self, dof: int, rows: int = RING_ROWS) -> None:
        ctx = mp.get_context("spawn")
        self.dof = dof
        self.rows = rows
        self._buf = ctx.RawArray("d", rows * dof)
        self._counts = ctx.RawArray("q", 4)        # written, read, released, loop done
        self._attach()

    def _attach(self) -> None:
        self._ring = np.frombuffer(self._buf, np.float64).reshape(self.rows, self.dof)
        self._count = np.frombuffer(self._counts, np.int64)

    def __getstate__(self) -> dict[str, Any]:
        return {"dof": self.dof, "rows": self.rows, "_buf": self._buf,
                "_counts": self._counts}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._attach()

    # the guidance's side
    def put(self, rows: F64) -> None:
        for row in np.asarray(rows, np.float64).reshape(-1, self.dof):
            w = int(self._count[0])
            if w - int(self._count[1]) >= self.rows:
                raise LiveError("the RSI command ring is full: the loop took no command "
                                f"for {self.rows} cycles")
            self._ring[w % self.rows] = row
            self._count[0] = w + 1

    def release(self) -> None:
        self._count[2] = 1

    @property
    def loop_done(self) -> bool:
        return bool(self._count[3])

    # the loop's side
    finished = False             # live guidance has no last command

    @property
    def released(self) -> SharedFeed:
        return self

    def is_set(self) -> bool:
        return bool(self._count[2])

    def take(self) -> F64 | None:
        if not self._count[2]:
            return None
        r = int(self._count[1])
        if r >= int(self._count[0]):
            return None
        row: F64 = self._ring[r % self.rows].copy()
        self._count[1] = r + 1
        return row

    def mark_done(self) -> None:
        self._count[3] = 1

    def __len__(self) -> int:
        return int(self._count[0]) - int(self._count[1])


@dataclass(frozen=True)
class Connected:
    """What the child reports once the robot's first packet came: the setpoints at
    connection and the measured axes (n,) rad, and the position limits its boundary
    enforces (the joint limits ∩ the correction window)."""

    aspos: F64
    measured: F64
    lower: F64
    upper: F64


def _serve(robot: RobotModel, zones: Any, opts: Any, feed: SharedFeed, conn: Any) -> None:
    """The child: listen, connect, answer until the loop ends; report on ``conn``."""
    import threading

    from hgcli.errors import HgcliError
    from hgcli.live.monitors import FollowingMonitor
    from hgcli.live.rsi.drive import connection_monitors
    from hgcli.live.rsi.endpoint import RsiEndpoint
    from hgcli.live.rsi.loop import RsiLoop
    from hgcli.scheduling import raise_priority

    try:
        FollowingMonitor(robot.joint_names).warm()
        # Everything the first packet's answer needs is loaded now, not when it came: the
        # robot counts each packet not answered in its cycle against RSI's Timeout.
        mid = 0.5 * (robot.lower + robot.upper)
        warm_boundary = connection_monitors(robot, zones, opts, mid)[1]
        warm_boundary.enforce(mid + 1e-4)
        endpoint = RsiEndpoint(opts.endpoint)
    except HgcliError as err:
        conn.send(("error", str(err), getattr(err, "hint", None)))
        return
    try:
        # The record's rows would make the collector scan a growing heap while answering,
        # and a first collection takes tens of milliseconds: collect once now, before the
        # robot connects, then leave it off.
        gc.collect()
        gc.freeze()
        gc.disable()
        # From here on this thread runs one step above the guidance's own threads (they run
        # at ``priority`` too), and so does the watcher it starts: neither the connection
        # nor a packet waits for a command being computed.
        raise_priority(opts.priority + 1 if opts.priority > 0 else 0)
        conn.send(("listening", endpoint.address))
        try:
            first, arrival = endpoint.connect()
            assert first.aspos is not None and first.aipos is not None
            aspos0 = np.radians(np.asarray(first.aspos, np.float64))
            limits, boundary, following = connection_monitors(robot, zones, opts, aspos0)
        except HgcliError as err:
            conn.send(("error", str(err), getattr(err, "hint", None)))
            return
        loop = RsiLoop(endpoint, robot, boundary, following, feed, first, arrival,
                       hold_cycles=opts.hold_cycles)

        def watch() -> None:
            """Blocks on the pipe (it takes the interpreter lock only when a message
            comes): a stop request, or the guidance gone."""
            try:
                while True:
                    message = conn.recv()
                    if message[0] == "stop":
                        loop.request_stop(message[1])
            except (EOFError, OSError):
                loop.request_stop("the guidance process ended")

        conn.send(("connected", Connected(aspos0, np.radians(np.asarray(first.aipos)),
                                          limits.lower, limits.upper)))
        threading.Thread(target=watch, name="rsi-watch", daemon=True).start()
        try:
            outcome: tuple[Any, ...] = ("result", loop.run(), endpoint.stats)
        except Exception as err:     # reported to the guidance
            outcome = ("error", f"the RSI loop failed: {type(err).__name__}: {err}", None)
        finally:
            feed.mark_done()
        conn.send(outcome)
    finally:
        endpoint.close()
        conn.close()


class Answerer:
    """The parent's handle on the answering child (see the module docstring)."""

    def __init__(self, robot: RobotModel, zones: Any, opts: Any) -> None:
        ctx = mp.get_context("spawn")
        self.feed = SharedFeed(robot.dof)
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_serve, args=(robot, zones, opts, self.feed, child),
                                 name="hgcli-rsi", daemon=True)
        self._opts = opts
        self._proc.start()
        child.close()
        self.address: tuple[str, int] | None = None

    def _receive(self, timeout_s: float, what: str) -> Any:
        end = time.monotonic() + timeout_s
        while not self._conn.poll(0.05):
            if not self._proc.is_alive():
                raise LiveError(f"the RSI process ended {what} (exit code "
                                f"{self._proc.exitcode})")
            if time.monotonic() > end:
                raise LiveError(f"the RSI process sent nothing {what} in {timeout_s:g} s")
        try:
            message = self._conn.recv()
        except EOFError:
            raise LiveError(f"the RSI process ended {what}") from None
        if message[0] == "error":
            raise LiveError(message[1], hint=message[2])
        return message

    def connect(self) -> Connected:
        """Wait until the child listens and the robot's first packet came."""
        _, self.address = self._receive(START_TIMEOUT_S, "while starting")
        connected: Connected = self._receive(self._opts.endpoint.connect_timeout_s + 5.0,
                                             "before the robot connected")[1]
        self.feed.release()
        return connected

    def alive(self) -> bool:
        return not self.feed.loop_done and self._proc.is_alive()

    def finish(self, reason: str, timeout_s: float = 30.0) -> tuple[Any, Any]:
        """Brake to rest and end; the loop's result and the link's counts."""
        with contextlib.suppress(OSError):      # the child already gone: its result
            self._conn.send(("stop", reason))    # (or its end) is read below
        try:
            _, result, stats = self._receive(timeout_s, "before it reported")
        finally:
            self._proc.join(5.0)
            if self._proc.is_alive():
                self._proc.kill()
            self._conn.close()
        return result, stats

    def kill(self) -> None:
        """End the child now (set-up failed before anything moved)."""
        if self._proc.is_alive():
            self._proc.kill()
        self._proc.join(5.0)
        self._conn.close()
