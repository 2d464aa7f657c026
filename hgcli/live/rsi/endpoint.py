"""The PC's side of RSI: a UDP server that the robot's packets clock.

:class:`RsiEndpoint` binds the configured address, waits for the robot's first packet
(skipping the empty frame RSI 2.3 and older may open with), then hands out one packet per
call of :meth:`RsiEndpoint.receive` and sends each answer with :meth:`RsiEndpoint.answer`,
timing receive → send. It has no clock of its own: a packet is a cycle. What is not the
robot's packet is counted and skipped, never fatal: datagrams from another address (a second
sender), empty frames, oversize datagrams (the receive buffer is 64 KB + 1, so a 64 KB
datagram is seen whole and dropped), malformed XML, packets without IPOC or with bad axis
values, and packets whose IPOC does not move forward (a duplicate is answered again with
the same command; an older one is dropped). A gap of ``lost_cycles`` cycles with no packet
means the robot stopped sending (RSI off, a stop, the cable): :meth:`receive` returns None.
"""

from __future__ import annotations

import socket
import time
from dataclasses import dataclass, field

from hgcli.errors import LiveError
from hgcli.live.rsi.protocol import (
    DEFAULT_SENTYPE,
    ProtocolError,
    RobPacket,
    parse_rob,
    sen_template,
)

RECV_BUFFER = 65536 + 1


@dataclass(frozen=True)
class EndpointOptions:
    """``host``, ``port``: where to listen (the IP_NUMBER and PORT of the robot's
    ros_rsi_ethernet.xml); ``sentype`` its SENTYPE; ``cycle_s`` the RSI cycle;
    ``lost_cycles`` cycles without a packet that end the link; ``connect_timeout_s`` how
    long to wait for the first packet; ``robot_host`` accept packets only from this address
    (default: the first sender's)."""

    host: str = "0.0.0.0"
    port: int = 49152
    sentype: str = DEFAULT_SENTYPE
    cycle_s: float = 0.004
    lost_cycles: int = 25
    connect_timeout_s: float = 60.0
    robot_host: str | None = None


@dataclass
class LinkStats:
    """Counts of what the endpoint received and skipped."""

    packets: int = 0
    answers: int = 0
    foreign: int = 0
    empty: int = 0
    oversize: int = 0
    malformed: int = 0
    no_ipoc: int = 0
    bad_value: int = 0
    no_aipos: int = 0
    duplicate: int = 0
    ipoc_backwards: int = 0
    ipoc_jumps: int = 0
    stale: int = 0
    delay_max: int = 0
    warnings: list[str] = field(default_factory=list)

    def warn(self, line: str) -> None:
        if len(self.warnings) < 20:       # the counts keep counting; the lines are examples
            self.warnings.append(line)

    def to_dict(self) -> dict[str, object]:
        return dict(self.__dict__.items())


def parse_address(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (the port 1..65535)."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise LiveError(f"{text!r} is not HOST:PORT", hint="e.g. 192.168.1.67:49152")
    return host.strip("[]"), int(port)


class RsiEndpoint:
    """One robot's RSI link; use as a context manager (the socket is closed at the end)."""

    def __init__(self, opts: EndpointOptions) -> None:
        self.opts = opts
        self.stats = LinkStats()
        self._template = sen_template(opts.sentype)
        try:
            self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._sock.bind((opts.host, opts.port))
        except OSError as err:
            raise LiveError(f"cannot listen on {opts.host}:{opts.port}: {err.strerror}",
                            hint="use an address of this PC on the robot's RSI network, "
                                 "and a free port") from None
        self.address = self._sock.getsockname()
        self.robot: tuple[str, int] | None = None
        self.last_ipoc = -1
        self._last_answer = b""
        self.last_received_ns = 0

    def __enter__(self) -> RsiEndpoint:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()

    def close(self) -> None:
        self._sock.close()

    def connect(self) -> tuple[RobPacket, int]:
        """Wait for the robot's first usable packet; returns it and its arrival (ns)."""
        self._sock.settimeout(self.opts.connect_timeout_s)
        deadline = time.monotonic() + self.opts.connect_timeout_s
        while True:
            got = self._next(deadline)
            if got is None:
                raise LiveError(f"no RSI packet on {self.address[0]}:{self.address[1]} in "
                                f"{self.opts.connect_timeout_s:g} s",
                                hint="start the RSI program on the robot, and check its "
                                     "IP_NUMBER and PORT (docs/drive.md)")
            if got[0].aspos is not None and got[0].aipos is not None:
                self._sock.settimeout(self.opts.lost_cycles * self.opts.cycle_s)
                return got
            self.stats.no_aipos += 1
            self.stats.warn("a first packet without AIPos or ASPos: waiting for the next")

    def receive(self) -> tuple[RobPacket, int] | None:
        """The robot's next packet and its arrival (``time.perf_counter_ns``), or None when
        ``lost_cycles`` cycles passed without one."""
        return self._next(None)

    def _next(self, deadline: float | None) -> tuple[RobPacket, int] | None:
        stats = self.stats
        while True:
            try:
                data, sender = self._sock.recvfrom(RECV_BUFFER)
            except TimeoutError:
                if deadline is not None and time.monotonic() < deadline:
                    continue
                return None
            arrival = time.perf_counter_ns()
            if self.robot is not None and sender == self.robot:
                data, arrival = self._newest(data, arrival)
            if self.robot is None:
                if self.opts.robot_host is not None and sender[0] != self.opts.robot_host:
                    stats.foreign += 1
                    continue
            elif sender != self.robot:
                stats.foreign += 1
                if stats.foreign == 1:
                    stats.warn(f"packets from {sender[0]}:{sender[1]} ignored (the robot is "
                               f"{self.robot[0]}:{self.robot[1]})")
                continue
            try:
                packet = parse_rob(data)
            except ProtocolError as err:
                setattr(stats, err.kind, getattr(stats, err.kind) + 1)
                if err.kind != "empty":
                    stats.warn(f"skipped {err}")
                continue
            if self.robot is None:
                self.robot = (sender[0], sender[1])
            stats.packets += 1
            self.last_received_ns = arrival
            stats.delay_max = max(stats.delay_max, packet.delay)
            if packet.ipoc <= self.last_ipoc:
                if packet.ipoc == self.last_ipoc and self._last_answer:
                    stats.duplicate += 1          # the same cycle again: the same answer
                    self._send(self._last_answer)
                else:
                    stats.ipoc_backwards += 1
                    stats.warn(f"IPOC {packet.ipoc} after {self.last_ipoc}: dropped")
                continue
            if self.last_ipoc >= 0 and packet.ipoc - self.last_ipoc > 1000 * max(
                    1, round(self.opts.cycle_s * 1000)):
                stats.ipoc_jumps += 1
                stats.warn(f"IPOC jumped from {self.last_ipoc} to {packet.ipoc}")
            self.last_ipoc = packet.ipoc
            return packet, arrival

    def _newest(self, data: bytes, arrival: int) -> tuple[bytes, int]:
        """The newest of the robot's queued datagrams (after a stall, the older ones are
        past their cycle: answering them would only be late). Others are counted."""
        self._sock.setblocking(False)
        try:
            while True:
                try:
                    more, sender = self._sock.recvfrom(RECV_BUFFER)
                except (BlockingIOError, InterruptedError):
                    return data, arrival
                if sender != self.robot:
                    self.stats.foreign += 1
                    continue
                if more == data:
                    self.stats.duplicate += 1     # the same packet twice: answered once
                else:
                    self.stats.stale += 1
                data, arrival = more, time.perf_counter_ns()
        finally:
            self._sock.settimeout(self.opts.lost_cycles * self.opts.cycle_s)

    def answer(self, ak_deg: tuple[float, ...] | list[float], ipoc: int) -> int:
        """Send AK (6,) degrees for the packet stamped ``ipoc``; returns the send time (ns)."""
        data = self._template % (*ak_deg, ipoc)
        self._last_answer = data
        self._send(data)
        self.stats.answers += 1
        return time.perf_counter_ns()

    def _send(self, data: bytes) -> None:
        assert self.robot is not None
        try:
            self._sock.sendto(data, self.robot)
        except OSError as err:   # the robot's side gone (ICMP unreachable): the next
            self.stats.warn(f"send failed: {err.strerror}")   # receive times out
