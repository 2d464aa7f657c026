"""The headset page's wire format: one binary message per XR frame, JSON for the rest.

A **frame** (binary WebSocket message, little-endian, docs/live.md has the table)::

    u8  kind = 1            u8  mask (bit 0 left hand, bit 1 right hand)
    u16 joint count (25)    u32 seq (the page's frame counter)
    f64 t_ms                the XRFrame's predicted display time (DOMHighResTimeStamp)
    7 × f32                 viewer pose px py pz qx qy qz qw
    per hand in the mask (left first): 25 × 8 f32, per joint px py pz qx qy qz qw radius

Joint poses are in the page's ``local-floor`` reference space (WebXR: right-handed, +y up,
metres), in the order the page declared in its ``hello`` message (XRHand's iteration
order, which the WebXR spec fixes; a page that declares another permutation is mapped by
name). Everything else is a JSON text message with a ``type`` (``hello``, ``seed``,
``register``, ``mesh``, ``end``; the server answers ``welcome``, ``command``, ``state``,
``registration``).

:class:`FrameDecoder` turns a frame into OpenXR 26-joint arrays in the session's world
frame through the same joint map (:mod:`hgcli.session.formats.joints`) and axis conversion
(:mod:`hgcli.frames`) as the WebXR importer, and counts and drops what is wrong: a wrong
length, a kind or joint count other than declared, a non-finite or absurd value, a
quaternion that is not unit, a time that is not after the last one, frames faster than the
rate limit.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hgcli.arrays import F32
from hgcli.frames import axes_to_rep103
from hgcli.live.web.frame_kernel import NOT_FINITE, OK, check_and_map
from hgcli.session.formats.joints import (
    MIDDLE_METACARPAL,
    MIDDLE_PROXIMAL,
    WEBXR_JOINTS,
    WEBXR_TO_OPENXR,
)
from hgcli.session.model import ALL_VALID, N_HAND_JOINTS

KIND_FRAME = 1
N_WEBXR = len(WEBXR_JOINTS)
HEADER = struct.Struct("<BBHId")
HEAD_FLOATS = 7
JOINT_FLOATS = 8
HAND_BYTES = N_WEBXR * JOINT_FLOATS * 4
MAX_FRAME_BYTES = HEADER.size + HEAD_FLOATS * 4 + 2 * HAND_BYTES
MAX_TEXT_BYTES = 8 << 20        # a mesh message (Quest rooms are a few 10k triangles)
MAX_ABS_M = 100.0               # a joint 100 m from the origin is not a hand
MAX_WARNINGS = 20
UNIT_TOL = 2e-2                 # |q|² within this of 1


def _to_world() -> F32:
    """The WebXR-to-world map of one joint row (px py pz qx qy qz qw radius), as one
    matrix: positions by the axis map of :func:`hgcli.frames.axes_to_rep103` ("yup_rh"),
    quaternion vectors by it too (a proper rotation), w and the radius unchanged, so a
    frame maps in one product (the importer maps whole recordings the same way)."""
    c = axes_to_rep103("yup_rh")
    m = np.zeros((JOINT_FLOATS, JOINT_FLOATS))
    m[:3, :3] = c
    m[3:6, 3:6] = np.linalg.det(c) * c
    m[6, 6] = m[7, 7] = 1.0
    return m.T.astype(np.float32)


_TO_WORLD_T = _to_world()


@dataclass(frozen=True)
class LiveFrame:
    """A decoded frame: ``t_ns`` (page clock), ``arrival_ns`` (``perf_counter_ns``),
    ``seq``; ``position`` (2, 26, 3) world m (NaN untracked), ``orientation`` (2, 26, 4)
    xyzw, ``radius`` (2, 26), ``flags`` (2, 26) OpenXR bits; ``head`` (7,) world pose
    (position, xyzw)."""

    t_ns: int
    arrival_ns: int
    seq: int
    position: F32
    orientation: F32
    radius: F32
    flags: NDArray[np.uint8]
    head: NDArray[np.float64]

    @property
    def line(self) -> int:
        """The frame's number in its stream (what the real-time report calls a line)."""
        return self.seq


@dataclass
class DecodeStats:
    """What the decoder saw; ``dropped`` sums every reason."""

    messages: int = 0
    frames: int = 0
    malformed: int = 0
    oversized: int = 0
    not_finite: int = 0
    bad_joint_order: int = 0
    out_of_order: int = 0
    duplicate: int = 0
    rate_limited: int = 0
    warnings: list[str] = field(default_factory=list)

    def warn(self, text: str) -> None:
        if len(self.warnings) < MAX_WARNINGS:
            self.warnings.append(text)

    @property
    def dropped(self) -> int:
        return (self.malformed + self.oversized + self.not_finite + self.bad_joint_order
                + self.out_of_order + self.duplicate + self.rate_limited)

    def to_dict(self) -> dict[str, Any]:
        return {"messages": self.messages, "frames": self.frames, "dropped": self.dropped,
                "malformed": self.malformed, "oversized": self.oversized,
                "not_finite": self.not_finite, "bad_joint_order": self.bad_joint_order,
                "out_of_order": self.out_of_order, "duplicate": self.duplicate,
                "rate_limited": self.rate_limited, "warnings": list(self.warnings)}


def joint_order(names: Any) -> NDArray[np.intp] | None:
    """OpenXR indices of the page's declared joint list, or None unless it names each of
    the 25 WebXR joints exactly once."""
    if (not isinstance(names, list) or len(names) != N_WEBXR
            or not all(isinstance(n, str) and n in WEBXR_TO_OPENXR for n in names)
            or len(set(names)) != N_WEBXR):
        return None
    return np.array([WEBXR_TO_OPENXR[n] for n in names], np.intp)


class FrameDecoder:
    """Binary frames in, :class:`LiveFrame` out (or None, counted); one per connection
    series, so the clock check spans reconnections.

    ``max_rate_hz``: the flood limit (0: off), as two token buckets: one on the frames'
    own times (``burst`` frames), so a page cannot send frames denser than that however
    they arrive, and one on arrival times with a burst of ``arrival_burst`` frames, so
    a page cannot send faster than that either, yet frames a busy server or network
    bunches up (a second's worth at 240 Hz) are not lost.
    """

    def __init__(self, *, max_rate_hz: float = 240.0, burst: int = 8,
                 arrival_burst: int = 240) -> None:
        self.stats = DecodeStats()
        self.max_rate_hz = max_rate_hz
        self._buckets = [_Bucket(max_rate_hz, burst), _Bucket(max_rate_hz, arrival_burst)]
        self._last_t: int | None = None
        self._order: NDArray[np.intp] = np.arange(1, N_HAND_JOINTS, dtype=np.intp)

    def declare(self, names: Any) -> bool:
        """Take the joint order from a ``hello``; False (and frames dropped until a good
        one) when the list is not the 25 WebXR joints."""
        order = joint_order(names)
        if order is None:
            self._order = np.zeros(0, np.intp)
            self.stats.warn("the page declared a joint list that is not the 25 WebXR "
                            "joints once each; its frames are dropped")
            return False
        self._order = order
        return True

    def decode(self, data: bytes, arrival_ns: int) -> LiveFrame | None:
        self.stats.messages += 1
        n = self.stats.messages
        if len(data) > MAX_FRAME_BYTES:
            self.stats.oversized += 1
            self.stats.warn(f"message {n}: {len(data)} bytes, a frame has at most "
                            f"{MAX_FRAME_BYTES}; dropped")
            return None
        if len(data) < HEADER.size:
            return self._drop_malformed(n, f"{len(data)} bytes is shorter than a frame header")
        kind, mask, joints, seq, t_ms = HEADER.unpack_from(data)
        hands = (mask & 1) + (mask >> 1 & 1)
        want = HEADER.size + HEAD_FLOATS * 4 + hands * HAND_BYTES
        if kind != KIND_FRAME or mask > 3 or joints != N_WEBXR or len(data) != want:
            return self._drop_malformed(n, f"kind {kind}, mask {mask}, {joints} joints, "
                                      f"{len(data)} bytes (expected kind 1, 25 joints, "
                                      f"{want} bytes)")
        if len(self._order) != N_WEBXR:
            self.stats.bad_joint_order += 1
            return None
        if not (math.isfinite(t_ms) and abs(t_ms) < 9.2e12):
            self.stats.not_finite += 1
            self.stats.warn(f"message {n}: the frame time is not finite; dropped")
            return None
        values = np.frombuffer(data, np.float32, offset=HEADER.size)
        present = _PRESENT[mask]
        position = np.empty((2, N_HAND_JOINTS, 3), np.float32)
        orientation = np.empty((2, N_HAND_JOINTS, 4), np.float32)
        radius = np.empty((2, N_HAND_JOINTS), np.float32)
        flags = np.empty((2, N_HAND_JOINTS), np.uint8)
        head = np.empty(HEAD_FLOATS)
        verdict = check_and_map(values, present, self._order, _TO_WORLD_T, MAX_ABS_M,
                                UNIT_TOL, _PALM_FROM, ALL_VALID, position, orientation,
                                radius, flags, head)
        if verdict == NOT_FINITE:
            self.stats.not_finite += 1
            self.stats.warn(f"message {n}: a pose value is not finite or beyond "
                            f"{MAX_ABS_M:g} m; dropped")
            return None
        if verdict != OK:
            return self._drop_malformed(n, "a quaternion is not of unit length")
        t_ns = round(t_ms * 1e6)
        if self._last_t is not None and t_ns <= self._last_t:
            if t_ns == self._last_t:
                self.stats.duplicate += 1
            else:
                self.stats.out_of_order += 1
            self.stats.warn(f"message {n}: time {t_ns} ns is not after the last frame's "
                            f"({self._last_t} ns); dropped")
            return None
        if self.max_rate_hz > 0 and not _take_both(self._buckets, (t_ns, arrival_ns)):
            self.stats.rate_limited += 1
            self.stats.warn(f"message {n}: frames arrive faster than "
                            f"{self.max_rate_hz:g} Hz; dropped")
            return None
        self._last_t = t_ns
        self.stats.frames += 1
        return LiveFrame(t_ns, arrival_ns, seq, position, orientation, radius, flags, head)

    def _drop_malformed(self, n: int, why: str) -> LiveFrame | None:
        """Count a malformed frame; None, for ``decode`` to return."""
        self.stats.malformed += 1
        self.stats.warn(f"message {n}: {why}; dropped")
        return None



_PRESENT = [np.array([h for h in (0, 1) if mask >> h & 1], np.intp) for mask in range(4)]
_PALM_FROM = np.array([MIDDLE_METACARPAL, MIDDLE_PROXIMAL], np.intp)


class _Bucket:
    """A token bucket: ``rate_hz`` tokens a second, at most ``burst`` saved up."""

    def __init__(self, rate_hz: float, burst: int) -> None:
        self.rate_hz = rate_hz
        self.burst = float(burst)
        self.tokens = float(burst)
        self.refilled_ns: int | None = None

    def refill(self, now_ns: int) -> bool:
        """Add the tokens earned since the last call; whether one is there to take."""
        if self.refilled_ns is not None:
            self.tokens = min(self.burst, self.tokens
                              + max(now_ns - self.refilled_ns, 0) * 1e-9 * self.rate_hz)
        self.refilled_ns = now_ns
        return self.tokens >= 1.0


def _take_both(buckets: list[_Bucket], now_ns: tuple[int, int]) -> bool:
    """A token from each bucket, or from none (a frame one bucket refuses costs the
    other nothing)."""
    ready = [b.refill(t) for b, t in zip(buckets, now_ns, strict=True)]
    if not all(ready):
        return False
    for b in buckets:
        b.tokens -= 1.0
    return True


def encode_frame(seq: int, t_ms: float, head: Any, hands: dict[int, Any],
                 joints: int = N_WEBXR) -> bytes:
    """A frame as the page sends it (for tests, benchmarks and replays): ``head`` 7
    numbers, ``hands`` maps 0 (left) / 1 (right) to (25, 8) arrays in the declared order."""
    mask = sum(1 << h for h in hands)
    parts = [HEADER.pack(KIND_FRAME, mask, joints, seq, t_ms),
             np.asarray(head, np.float32).tobytes()]
    parts += [np.asarray(hands[h], np.float32).tobytes() for h in sorted(hands)]
    return b"".join(parts)


def warm() -> None:
    """Compile (or load from the cache) the frame kernel before the first frame needs it,
    by decoding one frame as the server does: numba compiles a kernel per argument type,
    and a frame's values are a read-only view of the message, the axis map a transposed
    (Fortran-ordered) array, so a kernel warmed on arrays of its own would compile again on
    the first real frame (seconds, with the event loop held)."""
    hand = np.zeros((N_WEBXR, JOINT_FLOATS), np.float32)
    hand[:, 6] = 1.0
    FrameDecoder(max_rate_hz=0.0).decode(encode_frame(0, 0.0, [0, 0, 0, 0, 0, 0, 1],
                                                      {1: hand}), 0)
