"""HoloLens 2 hands live over hl2ss (``--stream hl2ss://HOST[:PORT]``, port 3812).

hl2ss's spatial-input stream: the client opens a TCP connection to the headset's port 3812
and sends nothing (spatial input takes no configuration, unlike the video streams); the
server then sends packets of u64 timestamp (100 ns ticks), u32 payload size and the
1936-byte payload, the same packets the recorded ``.bin`` files hold after their header
(:mod:`hgcli.session.formats.hl2ss` has the layout, which this reuses).

:class:`Hl2ssFeed` is a real-time frame feed (:class:`hgcli.guidance.realtime_sources.FrameFeed`):
a reader thread frames the byte stream into packets, maps each to OpenXR joints in world
as the importer does, and queues it. A packet whose size field is not a spatial-input
payload, with non-finite values or an unknown accuracy, or whose time is not after the
last one, is counted and dropped. A dropped connection is retried every half second
(the headset app restarting); the feed ends after ``idle_timeout_s`` without a packet
(0: never).
"""

from __future__ import annotations

import queue
import socket
import struct
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from hgcli.errors import GuidanceError, HgcliError
from hgcli.frames import convert_positions, convert_quaternions
from hgcli.guidance.stream import StreamFrame
from hgcli.session.formats import hl2ss as recorded

PACKET_HEADER = struct.Struct("<QI")
RETRY_S = 0.5


def parse_spec(spec: str) -> tuple[str, int]:
    """``hl2ss://HOST[:PORT]`` → (host, port), the port 3812 (spatial input) by default."""
    rest = spec.removeprefix("hl2ss://")
    host, sep, port_text = rest.rpartition(":") if ":" in rest else (rest, "", "")
    if not sep:
        host, port_text = rest, str(recorded.SPATIAL_INPUT_PORT)
    try:
        port = int(port_text)
    except ValueError:
        port = -1
    if not host or not 0 < port < 65536:
        raise GuidanceError(f"--stream {spec!r}: expected hl2ss://HOST or hl2ss://HOST:PORT")
    return host, port


class Hl2ssFeed:
    """Frames from a HoloLens 2 running hl2ss (or anything speaking its protocol)."""

    def __init__(self, spec: str, *, idle_timeout_s: float = 0.0,
                 connect_timeout_s: float = 5.0) -> None:
        self.host, self.port = parse_spec(spec)
        self.frames: queue.Queue[StreamFrame | None] = queue.Queue()
        self.idle_timeout_s = idle_timeout_s
        self.connect_timeout_s = connect_timeout_s
        self.counts = {"packets": 0, "frames": 0, "malformed": 0, "out_of_order": 0,
                       "duplicate": 0, "connections": 0}
        self.warnings: list[str] = []
        self._last_t: int | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="hl2ss", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)

    def stats(self) -> dict[str, Any]:
        return {**self.counts, "lines": self.counts["packets"], "rate_limited": 0,
                "warnings": list(self.warnings[:20])}

    # ---- the reader thread -----------------------------------------------------------
    def _run(self) -> None:
        last_data = time.monotonic()
        try:
            while not self._stop.is_set():
                try:
                    sock = socket.create_connection((self.host, self.port),
                                                    timeout=self.connect_timeout_s)
                except OSError as err:
                    if self.counts["connections"] == 0 and not self.warnings:
                        self.warnings.append(f"cannot connect to {self.host}:{self.port}: "
                                             f"{err.strerror or err}; retrying")
                    if self._idle(last_data):
                        return
                    self._stop.wait(RETRY_S)
                    continue
                self.counts["connections"] += 1
                with sock:
                    sock.settimeout(0.1)
                    last_data = self._read(sock, last_data)
                if self._idle(last_data):
                    return
        finally:
            self.frames.put(None)

    def _idle(self, last_data: float) -> bool:
        return self.idle_timeout_s > 0 and time.monotonic() - last_data > self.idle_timeout_s

    def _read(self, sock: socket.socket, last_data: float) -> float:
        buf = bytearray()
        want = PACKET_HEADER.size + recorded.PAYLOAD_SIZE
        while not self._stop.is_set():
            try:
                chunk = sock.recv(65536)
            except TimeoutError:
                if self._idle(last_data):
                    return last_data
                continue
            except OSError:
                return last_data
            if not chunk:
                return last_data
            last_data = time.monotonic()
            buf += chunk
            while len(buf) >= PACKET_HEADER.size:
                ticks, size = PACKET_HEADER.unpack_from(buf)
                if size != recorded.PAYLOAD_SIZE:
                    # The framing is lost: nothing after this can be trusted to line up.
                    self.counts["malformed"] += 1
                    self.warnings.append(f"packet with a {size}-byte payload (spatial input "
                                         f"has {recorded.PAYLOAD_SIZE}); reconnecting")
                    return last_data
                if len(buf) < want:
                    break
                self._packet(ticks, bytes(buf[PACKET_HEADER.size:want]),
                             time.perf_counter_ns())
                del buf[:want]
        return last_data

    def _packet(self, ticks: int, payload: bytes, arrival: int) -> None:
        self.counts["packets"] += 1
        number = self.counts["packets"]
        frame = self.decode(ticks, payload, arrival, number)
        if frame is None:
            return
        if self._last_t is not None and frame.t_ns <= self._last_t:
            key = "duplicate" if frame.t_ns == self._last_t else "out_of_order"
            self.counts[key] += 1
            return
        self._last_t = frame.t_ns
        self.counts["frames"] += 1
        self.frames.put(frame)

    def decode(self, ticks: int, payload: bytes, arrival: int, number: int
               ) -> StreamFrame | None:
        """One packet as a frame in world (the importer's flags and axis map), or None
        (counted as malformed)."""
        packet = np.zeros(1, recorded.PACKET_DTYPE)
        packet["timestamp"] = ticks
        packet["size"] = len(payload)
        packet["payload"] = np.frombuffer(payload, recorded.PAYLOAD_DTYPE, count=1)
        p = packet["payload"]
        where = Path(f"{self.host}:{self.port}")
        t_ns = np.array([ticks], np.int64) * 100
        try:
            if ticks > recorded.MAX_TICKS:
                raise GuidanceError("timestamp out of range")
            hands = recorded._hands(where, p, p["valid"], t_ns, np.zeros(1, np.int64))
        except HgcliError as err:
            self.counts["malformed"] += 1
            if len(self.warnings) < 20:
                self.warnings.append(f"packet {number}: {err}; dropped")
            return None
        pos, ori = hands.position[0], hands.orientation[0]
        tracked = hands.flags[0] != 0
        finite = np.isfinite(pos).all(axis=-1) & np.isfinite(ori).all(axis=-1)
        if not finite[tracked].all():
            self.counts["malformed"] += 1
            return None
        return StreamFrame(int(t_ns[0]), arrival,
                           convert_positions(pos, "yup_rh").astype(np.float32),
                           convert_quaternions(ori, "yup_rh").astype(np.float32),
                           hands.flags[0].copy(), number)
