"""Where a live stream's lines come from: stdin, UDP or a file, through a bounded queue.

A live source's queue is bounded and drops the oldest line when full, and a line older than
``max_age_s`` when taken is dropped too: a flood costs frames, never a backlog of stale hand
data (:class:`LineQueue`). The lines are parsed by :class:`hgcli.guidance.stream.StreamParser`.
"""

from __future__ import annotations

import queue
import socket
import sys
import threading
import time
from collections import deque
from pathlib import Path
from typing import TextIO

from hgcli.errors import GuidanceError
from hgcli.guidance.stream import MAX_TIME_JUMP_S, StreamParser, StreamStats

QUEUE_LINES = 64


Line = tuple[int, str]
END = (-1, "")


class LineQueue:
    """The lines between a reader thread and the frame worker, bounded.

    A live queue (``drop_oldest``) never blocks its reader: when full, the oldest line goes,
    and a line older than ``max_age_ns`` (perf-counter ns since it arrived) when taken is
    dropped as stale, so a flood can cost frames but never leaves the robot acting on hand
    data older than the watchdog time. The stream's leading comments and its first other
    line (the CSV header, or a JSON header or first frame) are kept whatever comes after
    them: without them no later line can be read. A file's queue blocks its reader instead
    (a captured stream is replayed whole). ``END`` is never dropped. ``get`` raises
    ``queue.Empty`` on a timeout, like ``queue.Queue``.
    """

    def __init__(self, maxlen: int = QUEUE_LINES, *, drop_oldest: bool = True,
                 max_age_ns: int = 0, stats: StreamStats | None = None) -> None:
        self.maxlen = maxlen
        self.drop_oldest = drop_oldest
        self.max_age_ns = max_age_ns
        self.stats = stats if stats is not None else StreamStats()
        self._head: deque[Line] = deque()    # the leading lines: never dropped
        self._items: deque[Line] = deque()
        self._leading = True
        self._cond = threading.Condition()
        self._closed = False

    def close(self) -> None:
        """Stop taking lines (a blocked reader returns)."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    def put(self, item: Line) -> None:
        with self._cond:
            if self._closed:
                return
            if self._leading and item is not END:
                text = item[1].strip().lstrip("\ufeff")
                self._leading = not text or text.startswith("#")
                self._head.append(item)
            elif self.drop_oldest:
                while len(self._items) >= self.maxlen:
                    self._items.popleft()
                    self.stats.queue_dropped += 1
                self._items.append(item)
            else:
                while len(self._items) >= self.maxlen and not self._closed:
                    self._cond.wait(0.05)
                self._items.append(item)
            self._cond.notify_all()

    def get(self, timeout: float | None = None) -> Line:
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._cond:
            while True:
                if self._head:
                    return self._head.popleft()
                if not self._items:
                    left = None if deadline is None else deadline - time.monotonic()
                    if left is not None and left <= 0:
                        raise queue.Empty
                    self._cond.wait(left)
                    continue
                item = self._items.popleft()
                self._cond.notify_all()
                if (self.max_age_ns and item[0] >= 0
                        and time.perf_counter_ns() - item[0] > self.max_age_ns):
                    self.stats.stale += 1
                    continue
                return item

    def qsize(self) -> int:
        return len(self._head) + len(self._items)


class LineSource:
    """A reader thread putting ``(arrival_ns, line)`` on :attr:`lines` (``END`` when done).

    ``spec``: ``stdin``, ``udp://HOST:PORT`` (bind and receive; a datagram may hold several
    lines), or a path of a file to read once (tests, replays of a captured stream).
    ``max_age_s``: live lines older than this when taken are dropped (the watchdog time;
    0 keeps them); ``stats``: where the queue counts what it dropped (the parser's).
    """

    def __init__(self, spec: str, *, stdin: TextIO | None = None, max_age_s: float = 0.0,
                 stats: StreamStats | None = None) -> None:
        self.spec = spec
        live = spec == "stdin" or spec.startswith("udp://")
        self.lines = LineQueue(drop_oldest=live, max_age_ns=round(max_age_s * 1e9) if live
                               else 0, stats=stats)
        self._stop = threading.Event()
        self._sock: socket.socket | None = None
        self.address: tuple[str, int] | None = None
        if spec == "stdin":
            self._stream = stdin or sys.stdin
            target = self._read_text
        elif spec.startswith("udp://"):
            host, port = parse_udp(spec)
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                sock.bind((host, port))
            except OSError as err:
                sock.close()
                raise GuidanceError(f"cannot listen on {spec}: {err.strerror or err}",
                                    hint="pick a free port, or another address") from None
            sock.settimeout(0.05)
            self._sock = sock
            self.address = sock.getsockname()
            target = self._read_udp
        else:
            path = Path(spec)
            if not path.is_file():
                raise GuidanceError(f"hand stream {spec!r}: not stdin, udp://HOST:PORT or a "
                                    "file")
            self._stream = path.open(encoding="utf-8", errors="replace")
            target = self._read_text
        self._thread = threading.Thread(target=target, name="hand-stream", daemon=True)

    def start(self) -> LineSource:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self.lines.close()
        if self._sock is not None:
            self._thread.join(timeout=1.0)
            self._sock.close()

    def _read_text(self) -> None:
        try:
            for line in self._stream:
                if self._stop.is_set():
                    break
                self.lines.put((time.perf_counter_ns(), line))
        except (OSError, ValueError):
            pass
        finally:
            self.lines.put(END)

    def _read_udp(self) -> None:
        assert self._sock is not None
        while not self._stop.is_set():
            try:
                data = self._sock.recv(65536)
            except TimeoutError:
                continue
            except OSError:
                break
            now = time.perf_counter_ns()
            for line in data.decode("utf-8", errors="replace").splitlines():
                self.lines.put((now, line))
        self.lines.put(END)


def parse_udp(spec: str) -> tuple[str, int]:
    """``udp://HOST:PORT`` → (host, port), or a GuidanceError saying what is wrong.

    Port 0 asks the system for a free port (tests; :attr:`LineSource.address` tells it)."""
    rest = spec[len("udp://"):]
    host, sep, port = rest.rpartition(":")
    if not sep or not port.isdigit() or not 0 <= int(port) < 65536:
        raise GuidanceError(f"hand stream {spec!r}: expected udp://HOST:PORT, e.g. "
                            "udp://127.0.0.1:9870")
    return host or "127.0.0.1", int(port)


def open_stream(spec: str, *, max_rate_hz: float, max_age_s: float,
                stdin: TextIO | None = None,
                paced: bool | None = None) -> tuple[StreamParser, LineSource, bool]:
    """The parser and source of a live stream, and whether it is a captured file.

    A file is replayed paced by its own time stamps: no flood limit. Its time jumps are
    judged by the one rule of live input, against the clock its lines are read on: the
    reader runs at most ``QUEUE_LINES`` lines ahead, so a pause in the file longer than
    ``MAX_TIME_JUMP_S`` is a jump, skipped and counted, never slept through. ``paced``
    overrides whether the input
    is one (stdin redirected from a file is). Live lines (stdin, UDP) older than half
    of ``max_age_s`` (the watchdog time) when taken from the queue or once parsed are
    dropped, so a frame handed on, with the solver's step on top, is never older than it.
    """
    paced_file = (spec != "stdin" and not spec.startswith("udp://")) if paced is None \
        else paced
    age = 0.0 if paced_file else 0.5 * max_age_s
    parser = StreamParser(max_rate_hz=0.0 if paced_file else max_rate_hz,
                          max_time_jump_s=MAX_TIME_JUMP_S, max_age_s=age)
    source = LineSource(spec, stdin=stdin, max_age_s=age, stats=parser.stats)
    return parser, source, paced_file


