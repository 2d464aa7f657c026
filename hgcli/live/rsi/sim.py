"""``hgcli rsi-sim``: a simulated KR C4 on the robot's side of RSI, for dry runs and tests.

It behaves as the controller does under ``RSI_ON(#ABSOLUTE)``: every cycle it sends a
``<Rob>`` packet (AIPos, ASPos = the start pose, Delay, IPOC) to the PC and waits for the
``<Sen>`` answer with the same IPOC until the next cycle begins. The axes then move to
``ASPos + AK`` (within one cycle, or as a first-order lag of ``lag_cycles``), each within the
robot's own joint limits and speed. An answer missing at the next cycle is late: it counts in
Delay, the axes hold, and after ``timeout`` late answers RSI shuts down (counted over the
whole run, which is stricter than counting only late answers in a row). An AK outside the
AXISCORR window (``corr_limits_deg`` about the start) stops RSI as AXISCORRMON does.

Faults on demand: send jitter, dropped and duplicated packets, answers held up on the way
(a share of them arrive after their cycle: late, as a slow network makes them), an IPOC
jump, an empty first
frame (RSI 2.3 and older), a stuck axis (it stops following from a given cycle, for the
following-error monitor); their cycles, and the duration, count from the PC's first answer.
Before it the simulator keeps sending for at most ``connect_timeout_s`` without counting
late answers (a convenience: a dry run can be started in either order). Whether an answer
came in time is judged by its kernel arrival stamp, so a simulator held up by a loaded
machine does not count the PC late for its own delay. What it did is written to an npz
file (see :class:`SimResult`).
"""

from __future__ import annotations

import gc
import math
import random
import socket
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hgcli.errors import LiveError
from hgcli.live.rsi.protocol import (
    AXES,
    DEFAULT_SENTYPE,
    ProtocolError,
    build_rob,
    parse_sen,
)
from hgcli.scheduling import raise_priority

SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)
KRL_START_DEG = (0.0, -90.0, 90.0, 0.0, 90.0, 0.0)   # the PTP before RSI_ON in the examples
IPOC_START = 1_000_000


@dataclass(frozen=True)
class SimOptions:
    """How the simulated controller behaves (``hgcli rsi-sim --help`` lists them)."""

    target: tuple[str, int] = ("127.0.0.1", 49152)
    bind: tuple[str, int] = ("127.0.0.1", 0)
    robot: str = "kr5_arc"
    cycle_s: float = 0.004
    start_deg: tuple[float, ...] = KRL_START_DEG
    lag_cycles: float = 0.0
    jitter_s: float = 0.0
    drop: float = 0.0
    duplicate: float = 0.0
    late: float = 0.0
    ipoc_jump_at: int = -1
    timeout: int = 100
    stuck_axis: int = 0
    stuck_at: int = 0
    corr_limits_deg: float = 90.0
    duration_s: float = 0.0
    connect_timeout_s: float = 30.0
    empty_first: bool = False
    precision: int = 4
    sentype: str = DEFAULT_SENTYPE
    seed: int = 0
    priority: int = 0

    def validate(self) -> None:
        if len(self.start_deg) != AXES:
            raise LiveError(f"--start takes {AXES} angles, got {len(self.start_deg)}")
        for name in ("drop", "duplicate", "late"):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise LiveError(f"--{name} is a probability in [0, 1), got {getattr(self, name)}")
        if not 0.001 <= self.cycle_s <= 0.1:
            raise LiveError(f"--cycle-ms must be 1 to 100, got {self.cycle_s * 1e3:g}")
        if self.timeout < 1 or self.lag_cycles < 0 or self.jitter_s < 0:
            raise LiveError("--timeout must be 1 or more; --lag and --jitter 0 or more")
        if not 0 <= self.stuck_axis <= AXES:
            raise LiveError(f"--stuck-axis is 1..{AXES} (0: none), got {self.stuck_axis}")
        if not 0.0 < self.corr_limits_deg <= 360.0:
            raise LiveError(f"--corr-limits must be in (0, 360] degrees, got "
                            f"{self.corr_limits_deg}")


@dataclass
class SimResult:
    """What the simulated controller did, per cycle k: ``t_ns`` (the cycle's start from the
    start), ``ipoc``, ``sent`` (False: dropped), ``answered`` (an answer with the IPOC came
    in time), ``ak_deg`` (6,) the AK in force, ``axes_rad`` (6,) the axes reported in packet
    k (full precision; the packet rounds them), ``send_ns`` (when the packet went out, from
    the cycle's start) and ``round_trip_ns`` (from then to the kernel's arrival stamp of the
    first answer with its IPOC; -1: none came within the cycle), why it ended, and
    ``start_ns``, the start on ``time.perf_counter_ns``'s clock (CLOCK_MONOTONIC, the same in
    every process), so other recordings of the run can be lined up with the cycles."""

    reason: str
    t_ns: np.ndarray
    ipoc: np.ndarray
    sent: np.ndarray
    answered: np.ndarray
    ak_deg: np.ndarray
    axes_rad: np.ndarray
    late: int
    events: list[str] = field(default_factory=list)
    send_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    round_trip_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    start_ns: int = 0

    def summary(self) -> dict[str, object]:
        return {"reason": self.reason, "cycles": len(self.t_ns), "late": self.late,
                "answered": int(self.answered.sum()), "dropped": int((~self.sent).sum()),
                "events": self.events}

    def save(self, path: Path | str) -> None:
        import io

        from hgcli.atomic import write_bytes

        buf = io.BytesIO()
        np.savez_compressed(buf, t_ns=self.t_ns, ipoc=self.ipoc, sent=self.sent,
                            answered=self.answered, ak_deg=self.ak_deg,
                            axes_rad=self.axes_rad, late=np.int64(self.late),
                            send_ns=self.send_ns, round_trip_ns=self.round_trip_ns,
                            start_ns=np.int64(self.start_ns), reason=np.str_(self.reason),
                            events=np.array(self.events, str))
        write_bytes(path, buf.getvalue())


def _euler_deg(r: np.ndarray) -> tuple[float, float, float]:
    """KUKA's A, B, C (Z, Y', X'' Euler angles) of a rotation matrix, degrees."""
    a = math.atan2(r[1, 0], r[0, 0])
    b = math.asin(max(-1.0, min(1.0, -r[2, 0])))
    c = math.atan2(r[2, 1], r[2, 2])
    return math.degrees(a), math.degrees(b), math.degrees(c)


_STAMP = struct.Struct("@qq")


def _receive(sock: socket.socket, timeout_s: float) -> tuple[bytes, int] | None:
    """The next datagram and its kernel arrival time (ns, CLOCK_REALTIME), waiting at most
    ``timeout_s`` (already queued ones are read even past it: whether an answer was in time
    is judged by its arrival, not by when this process got to read it)."""
    sock.settimeout(max(timeout_s, 0.0) or None)
    if timeout_s <= 0:
        sock.setblocking(False)
    try:
        data, anc, _, _ = sock.recvmsg(65536, 256)
    except (TimeoutError, BlockingIOError, ConnectionRefusedError, InterruptedError):
        return None
    for level, kind, raw in anc:
        if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS:
            sec, nsec = _STAMP.unpack(raw[:_STAMP.size])
            return data, sec * 1_000_000_000 + nsec
    return data, time.time_ns()


def run_sim(opts: SimOptions, *, stop: object = None) -> SimResult:
    """Run the simulated controller until RSI shuts down or ``duration_s`` passes.
    ``stop``: an object with ``is_set()`` (a threading.Event) that ends it early."""
    from hgcli.robot import load_robot

    opts.validate()
    robot = load_robot(opts.robot)
    if robot.dof != AXES:
        raise LiveError(f"rsi-sim simulates a 6-axis arm; {robot.name} has {robot.dof} axes")
    rng = random.Random(opts.seed)
    cycle_ns = round(opts.cycle_s * 1e9)
    ipoc_step = max(1, round(opts.cycle_s * 1e3))            # IPOC counts milliseconds
    start = np.asarray(opts.start_deg, np.float64)
    lo_deg, hi_deg = np.degrees(robot.lower), np.degrees(robot.upper)
    vstep_deg = np.degrees(robot.max_velocity) * opts.cycle_s
    if np.any(start < lo_deg) or np.any(start > hi_deg):
        raise LiveError(f"the start pose {start.tolist()} deg is outside {robot.name}'s limits")
    start_list = start.tolist()
    follow = 1.0 if opts.lag_cycles == 0 else 1.0 - math.exp(-1.0 / opts.lag_cycles)
    axes = start.copy()
    ak = np.zeros(AXES)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind(opts.bind)
    except OSError as err:
        raise LiveError(f"rsi-sim cannot bind {opts.bind[0]}:{opts.bind[1]}: "
                        f"{err.strerror}") from None
    sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
    raise_priority(opts.priority)
    rows: list[tuple[int, int, bool, bool, int, int]] = []
    ak_rows: list[np.ndarray] = []
    axes_rows: list[np.ndarray] = []
    events: list[str] = []
    late = 0
    connected = False
    k0 = 1 << 62              # the cycle of the first answer: fault cycles count from it
    reason = "duration reached"
    ipoc = IPOC_START
    k = 0
    t0 = time.perf_counter_ns()
    due = t0
    end_ns: int | None = None              # the duration counts from the first answer
    connect_end = t0 + round(opts.connect_timeout_s * 1e9)
    # The per-cycle rows would make the collector scan a growing heap now and then (a pause
    # of a controller that never pauses): collect once, then leave it off while running.
    gc.collect()
    gc.freeze()
    gc_was_enabled = gc.isenabled()
    gc.disable()
    if opts.empty_first:
        sock.sendto(b"<Rob TYPE=\"KUKA\"></Rob>", opts.target)
    try:
        while True:
            if stop is not None and stop.is_set():    # type: ignore[attr-defined]
                reason = "stopped"
                break
            if end_ns is not None and due >= end_ns:
                break
            if not connected and due > connect_end:
                reason = "no answer from the PC"
                break
            if k - k0 == opts.ipoc_jump_at:
                ipoc += 1_000_000
                events.append(f"cycle {k}: IPOC jumped by 1000000")
            send_at = due + (round(rng.uniform(0, opts.jitter_s) * 1e9) if opts.jitter_s else 0)
            reported = axes.copy()
            sent = rng.random() >= opts.drop
            sent_at = -1
            round_trip = -1
            if sent:       # built before the cycle starts, so it goes out on the cycle
                t = robot.fk(np.radians(reported))
                rist = (*(t[:3, 3] * 1e3), *_euler_deg(t[:3, :3]))
                packet = build_rob(reported.tolist(), start_list, late, ipoc, rist, opts.precision)
            while (now := time.perf_counter_ns()) < send_at:
                time.sleep(max(0.0, (send_at - now) * 1e-9 - 5e-5) if send_at - now > 10**5
                           else 0)
            if sent:
                # Kernel stamps are on the real-time clock, which NTP may slew against the
                # monotonic one during a long run: take the offset afresh each cycle.
                rt_offset = time.time_ns() - time.perf_counter_ns()
                sent_at = time.perf_counter_ns()
                sock.sendto(packet, opts.target)
                if rng.random() < opts.duplicate:
                    sock.sendto(packet, opts.target)
            answered = False
            deadline = due + cycle_ns
            while sent and not answered:
                got = _receive(sock, (deadline - time.perf_counter_ns()) * 1e-9)
                if got is None:
                    break
                data, stamp = got
                try:
                    _, values, got_ipoc = parse_sen(data)
                except ProtocolError as err:
                    events.append(f"cycle {k}: bad answer: {err}")
                    continue
                if got_ipoc == ipoc and round_trip < 0:
                    round_trip = stamp - rt_offset - sent_at
                if stamp - rt_offset > deadline:     # it came in after the cycle ended
                    continue
                if got_ipoc == ipoc:
                    if opts.late and connected and rng.random() < opts.late:
                        break                        # held up: it reaches us after the cycle
                    answered = True
                    ak = np.asarray(values, np.float64)
            rows.append((due - t0, ipoc, sent, answered,
                         sent_at - due if sent_at >= 0 else -1, round_trip))
            ak_rows.append(ak.copy())
            axes_rows.append(np.radians(reported))
            if answered:
                if not connected:
                    connected, k0 = True, k
                    if opts.duration_s > 0:
                        end_ns = due + round(opts.duration_s * 1e9)
            elif connected:
                late += 1
                if late >= opts.timeout:
                    reason = f"RSI timeout: {late} late answers"
                    break
            if np.any(np.abs(ak) > opts.corr_limits_deg + 1e-9):
                j = int(np.argmax(np.abs(ak)))
                reason = (f"AXISCORRMON: A{j + 1} correction {ak[j]:.3f} deg past "
                          f"{opts.corr_limits_deg:g}")
                break
            goal = np.clip(start + ak, lo_deg, hi_deg)
            move = np.clip((goal - axes) * follow, -vstep_deg, vstep_deg)
            if opts.stuck_axis and k - k0 >= opts.stuck_at:
                move[opts.stuck_axis - 1] = 0.0
            axes = axes + move
            k += 1
            ipoc += ipoc_step
            due += cycle_ns
            if time.perf_counter_ns() > due + cycle_ns:        # the simulator itself fell
                due = time.perf_counter_ns()                  # behind: resume the clock
    finally:
        sock.close()
        gc.unfreeze()
        if gc_was_enabled:
            gc.enable()
    n = len(rows)
    arr = np.array(rows, dtype=np.int64).reshape(n, 6)
    return SimResult(reason=reason, t_ns=arr[:, 0], ipoc=arr[:, 1], sent=arr[:, 2] > 0,
                     answered=arr[:, 3] > 0,
                     ak_deg=np.array(ak_rows).reshape(n, AXES),
                     axes_rad=np.array(axes_rows).reshape(n, AXES), late=late, events=events,
                     send_ns=arr[:, 4], round_trip_ns=arr[:, 5], start_ns=t0)
