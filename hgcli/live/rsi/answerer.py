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
AHEAD_ROWS = 64         # room for the plan ahead of the newest command
START_TIMEOUT_S = 60.0  # the child's start-up: imports and loading compiled kernels


class SharedFeed:
    """Commands (n,) one per cycle in a ring of shared memory, and the plan ahead of the
    newest one. Each count and field has one writer, and x86 keeps stores in order, so a
    row is written before the count or tag that shows it.

    Rows carry the cycle they are for and the *line* they belong to. The guidance writes
    cycle k's command, then the plan's next samples after it (:meth:`put_ahead`, under a
    sequence lock). When the loop finds no command for the robot's next cycle while it
    moves, it takes that plan ahead (:meth:`take_ahead`) into its own memory and follows it
    for as long as it lasts, raising the line: rows the guidance wrote for the old line are
    never taken. The guidance sees the new line, picks a cycle a little ahead of the robot
    on the plan it wrote, carries on from the plan's state there (:meth:`ahead_taken`), and
    writes its rows on the new line from that cycle; the loop takes them from that cycle
    on. So a held-up guidance costs no brake while its plan lasts, and the robot only
    ever follows one continuous plan. The loop's view offers what
    :class:`~hgcli.live.rsi.loop.Feed` does."""

    def __init__(self, dof: int, rows: int = RING_ROWS, ahead: int = AHEAD_ROWS) -> None:
        ctx = mp.get_context("spawn")
        self.dof = dof
        self.rows = rows
        self.ahead = ahead
        self._buf = ctx.RawArray("d", rows * dof)
        self._tags = ctx.RawArray("q", 3 * rows)    # per row: its cycle, line, line's start
        # written (one past the newest cycle), read (the robot's next cycle), released,
        # loop done, the loop's line, the plan-ahead sequence the loop follows
        self._counts = ctx.RawArray("q", 6)
        self._plan = ctx.RawArray("d", ahead * 3 * dof)
        self._plan_head = ctx.RawArray("q", 4)             # sequence, first cycle, rows, line
        self._attach()
        self._line = 0                 # the guidance's line and the cycle its rows go on
        self._start = 0                # from (its side only)
        self._own: F64 | None = None   # the plan ahead the loop follows (its side only)
        self._own_first = 0
        self.ahead_cycles = 0

    def _attach(self) -> None:
        self._ring = np.frombuffer(self._buf, np.float64).reshape(self.rows, self.dof)
        self._tag = np.frombuffer(self._tags, np.int64).reshape(self.rows, 3)
        self._count = np.frombuffer(self._counts, np.int64)
        self._ahead = np.frombuffer(self._plan, np.float64).reshape(self.ahead, 3, self.dof)
        self._head = np.frombuffer(self._plan_head, np.int64)

    def __getstate__(self) -> dict[str, Any]:
        return {"dof": self.dof, "rows": self.rows, "ahead": self.ahead, "_buf": self._buf,
                "_tags": self._tags, "_counts": self._counts, "_plan": self._plan,
                "_plan_head": self._plan_head, "_line": 0, "_start": 0, "_own": None,
                "_own_first": 0, "ahead_cycles": 0}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._attach()

    # the guidance's side
    def put(self, cycle: int, row: F64) -> None:
        """Cycle ``cycle``'s command (n,) on the guidance's line."""
        if cycle - int(self._count[1]) >= self.rows:
            raise LiveError("the RSI command ring is full: the loop took no command "
                            f"for {self.rows} cycles")
        slot = cycle % self.rows
        self._ring[slot] = row
        self._tag[slot, 0] = cycle
        self._tag[slot, 1] = self._line
        self._tag[slot, 2] = self._start
        self._count[0] = max(int(self._count[0]), cycle + 1)

    def put_ahead(self, first: int, samples: F64) -> int:
        """The plan's samples (m, 3, n) for cycles ``first ..``, after the newest row;
        returns the sequence number they carry (for :meth:`ahead_taken`)."""
        head = self._head
        seq = int(head[0]) + 1
        head[0] = seq                         # odd: being written
        m = min(len(samples), self.ahead)
        self._ahead[:m] = samples[:m]
        head[1] = first
        head[2] = m
        head[3] = self._line
        head[0] = seq + 1
        return seq + 1

    def ahead_taken(self) -> tuple[int, int] | None:
        """When the loop follows a plan ahead the guidance has not taken over yet (it went
        onto one since the guidance last looked, or the robot got past the cycle the
        guidance meant to take over at): the plan's sequence number and the robot's next
        cycle; else None."""
        line = int(self._count[4])
        if line == self._line and self._count[1] <= self._count[0]:
            return None
        self._line = line
        return int(self._count[5]), int(self._count[1])

    def take_over(self, cycle: int) -> None:
        """The guidance's rows from ``cycle`` on carry on from the plan ahead the loop
        follows, at that cycle: the loop goes back to them there."""
        self._start = cycle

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
        slot = r % self.rows
        tag = self._tag[slot]
        if (r < int(self._count[0]) and tag[0] == r and tag[1] == self._count[4]
                and (self._own is None or tag[2] == r)):
            row: F64 = self._ring[slot].copy()
            self._own = None
            self._count[1] = r + 1
            return row
        if self._own is not None and 0 <= r - self._own_first < len(self._own):
            ahead: F64 = self._own[r - self._own_first].copy()
            self._count[1] = r + 1
            self.ahead_cycles += 1
            return ahead
        return None

    def take_ahead(self) -> F64 | None:
        """The robot's next cycle from the plan the guidance wrote after the command just
        taken, which the loop follows from now on (None: there is none for it)."""
        if not self._count[2] or self._own is not None:
            return None
        head = self._head
        seq = int(head[0])
        r = int(self._count[1])
        if seq % 2 or head[1] != r or head[3] != self._count[4] or head[2] < 1:
            return None
        own = self._ahead[:int(head[2]), 0].copy()
        if int(head[0]) != seq:
            return None                       # rewritten while copied
        self._own, self._own_first = own, r
        self._count[5] = seq
        self._count[4] += 1                   # the guidance's rows so far are not taken
        self._count[1] = r + 1
        self.ahead_cycles += 1
        first: F64 = own[0].copy()
        return first

    def mark_done(self) -> None:
        self._count[3] = 1

    def __len__(self) -> int:
        """The guidance's rows not yet taken (none once the robot is past them)."""
        return max(0, int(self._count[0]) - int(self._count[1]))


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
