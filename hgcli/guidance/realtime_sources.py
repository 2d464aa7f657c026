"""Where the real-time loop's hand frames come from: the frame-source seam.

A :class:`FrameSource` yields :class:`HandFrame` s in order, each stamped with its arrival
on our clock (``time.perf_counter_ns``); the frame worker solves each as it comes. Sources
today:

- :class:`SessionReplay`: the session's own hands, paced by their time stamps
  (``--speed`` times real time). The trajectory clock is known before the first frame.
- :class:`LineStream`: lines from stdin, UDP or a file through
  :mod:`hgcli.guidance.stream` (a file is a captured stream: replayed paced by its time
  stamps, without the flood limit). The stream's first frame, once the next agrees with
  its clock, starts the trajectory clock.

- :class:`FeedSource`: a live input that decodes its own frames (:class:`FrameFeed`:
  the headset page's WebSocket, the hl2ss stream, in :mod:`hgcli.live`).

A new source implements the same four members; nothing else in the loop changes.

:class:`Origin` is where the trajectory clock meets ours: trajectory time ``t`` at our
``wall``. It is set once, by the loop at its start when the source knows its first time
stamp (:attr:`FrameSource.start_t_ns`), or else by the source at its first frame.
"""

from __future__ import annotations

import queue
import sys
import threading
import time
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any, NamedTuple, Protocol, TextIO

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from hgcli.guidance.stream import StreamFrame
    from hgcli.session.model import HandTrack

POLL_S = 0.02          # s; how long the worker waits for a line before checking its stop
MAX_SLEEP_S = 0.05     # s; longest sleep of a paced source (so a stop is seen soon)


class HandFrame(NamedTuple):
    """One frame for the solver: ``t_ns`` on the sender's (the recording's) clock,
    ``arrival_ns`` on ours, ``position`` (2, 26, 3) world m, ``flags`` (2, 26) OpenXR bits,
    ``orientation`` (2, 26, 4) xyzw, and the source's frame number ``line`` (-1: none)."""

    t_ns: int
    arrival_ns: int
    position: NDArray[Any]
    flags: NDArray[Any]
    orientation: NDArray[Any]
    line: int = -1          # the source's own frame number (a feed's), handed back per cycle


class Origin:
    """Trajectory time ``t`` (ns) at perf-counter time ``wall`` (ns), once ``known``."""

    def __init__(self) -> None:
        self.wall = 0
        self.t = 0
        self.known = False

    def set(self, wall: int, t: int) -> None:
        self.wall, self.t = wall, t
        self.known = True      # last: another thread reading ``known`` sees both values

    def traj_time(self, perf_ns: int) -> int:
        """Our clock's ``perf_ns`` on the trajectory clock."""
        return self.t + (perf_ns - self.wall)


class FrameSource(Protocol):
    """Hand frames for the real-time loop (the seam new live inputs plug into).

    ``ready_line``: what the loop says once it is warm and the clock runs;
    ``start_t_ns``: the first frame's time stamp when known before it arrives (a replay),
    else None (the first frame sets the :class:`Origin`).
    """

    ready_line: str
    start_t_ns: int | None
    max_age_ns: int | None    # a frame older than this once solved is dropped (None: never)

    def open(self) -> None:
        """Start receiving (threads, sockets); called just before the clock starts."""

    def frames(self, origin: Origin, stop: threading.Event) -> Iterator[HandFrame]:
        """Frames in order until the input ends or ``stop`` is set (the frame worker's
        thread iterates it)."""
        ...

    def close(self) -> None:
        """Stop receiving (called once, also after an error)."""

    def stats(self) -> dict[str, Any] | None:
        """Counts of what the input held (the report's ``stream``), or None."""
        ...

    def drop_stale(self) -> None:
        """Count a frame dropped for being older than ``max_age_ns`` once solved."""


def sleep_until(due_ns: int, stop: threading.Event) -> bool:
    """Sleep until perf-counter ``due_ns``; False when ``stop`` was set first."""
    while (now := time.perf_counter_ns()) < due_ns:
        if stop.is_set():
            return False
        time.sleep(min((due_ns - now) * 1e-9, MAX_SLEEP_S))
    return True


class SessionReplay:
    """The session's hands, paced by their time stamps at ``speed`` times real time."""

    ready_line = "ready: replaying the session's hands"
    max_age_ns: int | None = None

    def __init__(self, hands: HandTrack, speed: float) -> None:
        self.hands = hands
        self.speed = speed
        self.start_t_ns: int | None = int(hands.t_ns[0]) if len(hands) else 0

    def open(self) -> None:
        return None

    def close(self) -> None:
        return None

    def stats(self) -> dict[str, Any] | None:
        return None

    def drop_stale(self) -> None:
        return None

    def frames(self, origin: Origin, stop: threading.Event) -> Iterator[HandFrame]:
        h = self.hands
        wall0, t_first = origin.wall, origin.t
        for i in range(len(h)):
            if stop.is_set():
                break
            t = int(h.t_ns[i])
            due = wall0 + int((t - t_first) / self.speed)
            sleep_until(due, stop)
            yield HandFrame(t, due, h.position[i], h.flags[i], h.orientation[i])


class LineStream:
    """Frames parsed from lines of stdin, ``udp://HOST:PORT`` or a file (a captured
    stream, paced by its time stamps at ``speed``); a stream idle for ``idle_timeout_s``
    ends (0: never); live input above ``max_rate_hz`` is dropped and counted, and so is a
    live frame older than ``max_age_s`` (the watchdog time) once solved: a flood costs
    frames, never a backlog of stale hands acted on."""

    start_t_ns: int | None = None

    def __init__(self, spec: str, *, speed: float, idle_timeout_s: float, max_rate_hz: float,
                 max_age_s: float, stdin: TextIO | None = None) -> None:
        from hgcli.guidance.stream_input import open_stream

        self.ready_line = f"ready: reading {spec}"
        # A file is a captured stream: replayed paced by its time stamps, so no flood;
        # so is stdin redirected from a file (``--stream stdin < hands.jsonl``).
        paced = not spec.startswith("udp://") and (
            spec != "stdin" or is_regular_file(stdin if stdin is not None else sys.stdin))
        self.speed = speed
        self.idle_ns = int(idle_timeout_s * 1e9)
        # binds a UDP port now: errors early
        self.parser, self.lines, self.paced = open_stream(
            spec, max_rate_hz=max_rate_hz, max_age_s=max_age_s, stdin=stdin, paced=paced)
        self.max_age_ns: int | None = None if self.paced else round(max_age_s * 1e9)

    def open(self) -> None:
        self.lines.start()

    def close(self) -> None:
        self.lines.stop()

    def stats(self) -> dict[str, Any] | None:
        """The parser's counts, with what was dropped (all causes) and its share, and
        whether the stream was paced by its time stamps."""
        st = self.parser.stats
        out = st.to_dict()
        dropped = (st.malformed + st.out_of_order + st.duplicate + st.time_jumps
                   + st.rate_limited + st.queue_dropped)
        out["dropped"] = dropped
        out["dropped_share"] = dropped / max(dropped + st.frames, 1)
        out["paced"] = self.paced
        return out

    def drop_stale(self) -> None:
        self.parser.stats.stale += 1

    def frames(self, origin: Origin, stop: threading.Event) -> Iterator[HandFrame]:
        last_line = time.perf_counter_ns()
        held: StreamFrame | None = None   # a first frame, until the next agrees with it
        while not stop.is_set():
            try:
                arrival, line = self.lines.lines.get(timeout=POLL_S)
            except queue.Empty:
                if self.idle_ns and time.perf_counter_ns() - last_line > self.idle_ns:
                    return
                continue
            if arrival < 0:
                if held is not None:   # a stream of one frame: nothing can disagree
                    yield from self._emit(held, origin, stop)
                return
            last_line = arrival
            frame = self.parser.feed(line, arrival)
            if frame is None:
                continue
            if frame.first:            # (a new) first frame: its clock is not confirmed
                held = frame
                continue
            for f in (held, frame) if held is not None else (frame,):
                for out in self._emit(f, origin, stop):
                    last_line = out.arrival_ns
                    yield out
            held = None

    def _emit(self, frame: StreamFrame, origin: Origin,
              stop: threading.Event) -> Iterator[HandFrame]:
        """``frame`` as the loop's, at its time (paced: sleeping until it is due); the
        stream's first frame handed on starts the trajectory clock."""
        arrival = frame.arrival_ns
        if not origin.known:
            origin.set(arrival, frame.t_ns)
        if self.paced:
            arrival = origin.wall + int((frame.t_ns - origin.t) / self.speed)
            if not sleep_until(arrival, stop):
                return
        yield HandFrame(frame.t_ns, arrival, frame.position, frame.flags, frame.orientation)


class FrameFeed(Protocol):
    """A live input that decodes its own frames (:mod:`hgcli.live`: the headset page,
    hl2ss): ``frames`` holds objects with the fields of :class:`HandFrame` (``line``:
    the input's own frame number); None ends the stream."""

    frames: queue.Queue[Any]

    def start(self) -> None: ...

    def stop(self) -> None: ...

    def stats(self) -> dict[str, Any]: ...


class FeedSource:
    """A :class:`FrameFeed` as the loop's frame source; its first frame starts the
    trajectory clock."""

    start_t_ns: int | None = None
    max_age_ns: int | None = None      # the feed drops and counts stale frames itself

    def __init__(self, feed: FrameFeed, name: str = "the live input") -> None:
        self.feed = feed
        self.ready_line = f"ready: reading {name}"

    def open(self) -> None:
        self.feed.start()

    def close(self) -> None:
        self.feed.stop()

    def stats(self) -> dict[str, Any] | None:
        return self.feed.stats()

    def drop_stale(self) -> None:
        return None

    def frames(self, origin: Origin, stop: threading.Event) -> Iterator[HandFrame]:
        while not stop.is_set():
            try:
                item = self.feed.frames.get(timeout=POLL_S)
            except queue.Empty:
                continue
            if item is None:
                return
            if not origin.known:
                origin.set(item.arrival_ns, item.t_ns)
            yield HandFrame(item.t_ns, item.arrival_ns, item.position, item.flags,
                            item.orientation, item.line)


def is_regular_file(stream: TextIO) -> bool:
    """True when ``stream`` reads a regular file (not a terminal, pipe or socket)."""
    import os
    import stat

    try:
        return stat.S_ISREG(os.fstat(stream.fileno()).st_mode)
    except (OSError, ValueError, AttributeError):   # no file descriptor (a test's buffer)
        return False


def make_source(spec: str, hands: HandTrack, *, speed: float, idle_timeout_s: float,
                max_rate_hz: float, max_age_s: float,
                stdin: TextIO | None = None) -> FrameSource:
    """The source ``spec`` names: ``session`` (replay ``hands``), else a line stream."""
    if spec == "session":
        return SessionReplay(hands, speed)
    return LineStream(spec, speed=speed, idle_timeout_s=idle_timeout_s,
                      max_rate_hz=max_rate_hz, max_age_s=max_age_s, stdin=stdin)


def empty_hand_frame() -> tuple[NDArray[np.float32], NDArray[np.uint8], NDArray[np.float32]]:
    """Position, flags and orientation of a frame with no hand tracked, of the frames'
    array types (for warming the solver's compiled kernels)."""
    return (np.full((2, 26, 3), np.nan, np.float32), np.zeros((2, 26), np.uint8),
            np.full((2, 26, 4), np.nan, np.float32))
