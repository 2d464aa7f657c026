"""Live hand input: one line per frame, CSV or JSON lines, from stdin or UDP.

Two line formats (docs/realtime.md has examples):

- **CSV**: the hgcli CSV layout of docs/session-format.md, unchanged: optional ``#`` lines
  (``# units: m|cm|mm``, ``# frame: rep103|yup_rh|unity``), the header row (``t_s`` /
  ``t_ms`` / ``t_us`` / ``t_ns`` then ``<hand>_<joint>_<field>`` columns, 26 or 25 joints per
  hand, ``<hand>_tracked``), then one row per frame. Head columns are allowed and ignored.
- **JSON lines**: an optional header object ``{"format": "hgcli-hands", "version": 1,
  "units": "m", "frame": "yup_rh"}``, then one object per frame: ``{"t_ns": 123}`` (or
  ``"t_s"``) and per tracked hand ``"left"`` / ``"right"``: ``{"position": [[x, y, z] × 26],
  "orientation": [[qx, qy, qz, qw] × 26]}`` (orientation optional; a 25-joint WebXR list has
  no palm, which is derived; ``null`` entries are untracked joints). A hand that is absent
  or ``null`` is untracked in that frame.

The first non-empty, non-comment line decides: ``{`` means JSON lines. Coordinates go through
the same unit and axis conversion as ``hgcli ingest``, into the session's world frame.

What is wrong in a live stream never stops it: a malformed line (bad number, wrong column
count, bad JSON, wrong shape, a line longer than ``MAX_LINE_CHARS``, JSON nested deeper than
``MAX_JSON_DEPTH`` (checked before decoding, so no line can exhaust the stack), a coordinate
beyond ``MAX_COORDINATE_M`` or a time beyond ``MAX_ABS_T_NS``) is counted and skipped; a
frame whose time is not after the last accepted one (out of order or duplicate) is dropped
and counted; a frame whose time runs ahead of the receive clock by more than
``max_time_jump_s`` since the last accepted frame (a far-future stamp that would otherwise
make every later frame look out of order) is dropped and counted as a time jump, and so is
a first frame the second disagrees with by more than that, either way (the stream starts
again at the second: a far-future first stamp cannot hold every later frame back); frames
arriving faster than ``max_rate_hz`` (a token bucket with ``burst`` frames) are dropped and
counted as rate limited. The first few problems are kept as warnings with their line numbers.

Where the lines come from (stdin, UDP, a file), through a bounded queue, is
:mod:`hgcli.guidance.stream_input`.
"""

from __future__ import annotations

import json
import math
import re
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hgcli.arrays import F32, U8
from hgcli.errors import GuidanceError, HgcliError
from hgcli.frames import SourceFrame, convert_positions, convert_quaternions
from hgcli.session.model import (
    MAX_ABS_T_NS,
    N_HAND_JOINTS,
    ORIENTATION_TRACKED,
    ORIENTATION_VALID,
    POSITION_TRACKED,
    POSITION_VALID,
)

TIME_UNITS = {"t_s": 1_000_000_000, "t_ms": 1_000_000, "t_us": 1_000, "t_ns": 1}
UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}
FRAMES: tuple[SourceFrame, ...] = ("rep103", "yup_rh", "unity")
SIDES = ("left", "right")
MAX_WARNINGS = 20
MAX_LINE_CHARS = 1 << 18          # a 26-joint two-hand JSON frame is about 8 KB
MAX_JSON_DEPTH = 8                # a frame nests 4 deep (object, hand, list, joint)
MAX_COORDINATE_M = 1000.0         # far beyond any room; larger values are garbage
MAX_QUATERNION_COMPONENT = 10.0   # unit quaternions, with room for unnormalised senders
MAX_TIME_JUMP_S = 1.0             # how far a stream's clock may run from the receive clock


@dataclass(frozen=True)
class StreamFrame:
    """One parsed frame: ``t_ns`` on the sender's clock, ``arrival_ns`` on ours
    (``time.perf_counter_ns``), ``position`` (2, 26, 3) world m (NaN untracked),
    ``orientation`` (2, 26, 4) xyzw, ``flags`` (2, 26) OpenXR bits, ``line`` its number;
    ``first``: it (re)starts the stream, and no frame before it is kept: nothing has
    confirmed its clock yet (a consumer waits for the next frame before acting on it)."""

    t_ns: int
    arrival_ns: int
    position: F32
    orientation: F32
    flags: U8
    line: int
    first: bool = False


@dataclass
class StreamStats:
    """Counts of what the parser saw (all lines, including the header)."""

    lines: int = 0
    frames: int = 0
    malformed: int = 0
    out_of_order: int = 0
    duplicate: int = 0
    time_jumps: int = 0
    rate_limited: int = 0
    queue_dropped: int = 0
    stale: int = 0
    warnings: list[str] = field(default_factory=list)

    def warn(self, text: str) -> None:
        if len(self.warnings) < MAX_WARNINGS:
            self.warnings.append(text)

    def to_dict(self) -> dict[str, Any]:
        return {"lines": self.lines, "frames": self.frames, "malformed": self.malformed,
                "out_of_order": self.out_of_order, "duplicate": self.duplicate,
                "time_jumps": self.time_jumps, "rate_limited": self.rate_limited,
                "queue_dropped": self.queue_dropped, "stale": self.stale,
                "warnings": list(self.warnings)}


class _MalformedError(Exception):
    """A line that cannot be a frame (counted and skipped, never raised to the caller)."""


class StreamParser:
    """Lines in, :class:`StreamFrame` out; keeps the format, the clock and the counters.

    ``max_rate_hz`` / ``burst``: the token bucket against floods (0 turns it off);
    ``max_time_jump_s``: how far a frame's time may run ahead of the receive clock since
    the last accepted frame, and how far the stream's first two frames may disagree with
    it either way (0 turns both checks off); ``max_age_s``: a frame older than this
    (perf-counter time since ``arrival_ns``) once parsed is dropped as stale (0: off);
    ``source_frame`` / ``units``: override what the stream's header says.
    """

    def __init__(self, *, max_rate_hz: float = 240.0, burst: int = 8,
                 max_time_jump_s: float = MAX_TIME_JUMP_S, max_age_s: float = 0.0,
                 source_frame: SourceFrame | None = None, units: str | None = None) -> None:
        self.stats = StreamStats()
        self.max_time_jump_ns = round(max_time_jump_s * 1e9)
        self.max_age_ns = round(max_age_s * 1e9)
        self._last_arrival = 0
        self.max_rate_hz = max_rate_hz
        self.burst = float(burst)
        self._tokens = float(burst)
        self._refilled_ns: int | None = None
        self._frame_override = source_frame
        self._units_override = units
        self.source_frame: SourceFrame = source_frame or "yup_rh"
        self.units_m = UNITS[units] if units else 1.0
        self.kind: str | None = None       # "csv" or "jsonl" once decided
        self._csv: Any = None              # the CSV column map, once the header was read
        self._csv_width = 0
        self._time_scale = 1
        self._last_t: int | None = None
        self._confirmed = False            # a second frame agreed with the first one's clock
        self._json_started = False         # a JSON header is only read as the first line
        self._meta: dict[str, str] = {}

    # ---- lines ---------------------------------------------------------------------------
    def feed(self, line: str, arrival_ns: int | None = None) -> StreamFrame | None:
        """Parse one line; a frame, or None (header, comment, blank, or a dropped line)."""
        now = time.perf_counter_ns() if arrival_ns is None else arrival_ns
        self.stats.lines += 1
        number = self.stats.lines
        text = line.strip().lstrip("\ufeff")
        if not text:
            return None
        try:
            if len(text) > MAX_LINE_CHARS:
                raise _MalformedError(f"{len(text)} characters, more than the "
                                      f"{MAX_LINE_CHARS} a frame can need")
            if self.kind is None:
                if text.startswith("#"):
                    self._comment(text)
                    return None
                self.kind = "jsonl" if text.startswith("{") else "csv"
                self._apply_meta()
                if self.kind == "csv":
                    self._csv_header(text, number)
                    return None
            if self.kind == "csv":
                if text.startswith("#"):
                    return None
                t_ns, pos, ori, flags = self._csv_row(text)
            else:
                parsed = self._json_line(text)
                if parsed is None:
                    return None
                t_ns, pos, ori, flags = parsed
        except _MalformedError as err:
            self.stats.malformed += 1
            self.stats.warn(f"line {number}: {err}; skipped")
            return None
        if (self._last_t is not None and not self._confirmed and self.max_time_jump_ns > 0
                and abs((t_ns - self._last_t) - (now - self._last_arrival))
                > self.max_time_jump_ns):
            # The first frame and the second disagree beyond a jump: one of them is wrong,
            # and only the first can poison every later frame (all "out of order" behind a
            # far-future first stamp). It was held back unused: the stream starts again here.
            self.stats.time_jumps += 1
            self.stats.frames -= 1
            self.stats.warn(f"line {number}: time {t_ns} ns and the first frame's "
                            f"({self._last_t} ns) are {(t_ns - self._last_t) * 1e-9:.3g} s "
                            f"apart in {(now - self._last_arrival) * 1e-9:.3g} s of receive "
                            "time; the first frame is dropped and the stream starts here")
            self._last_t = None
        if self._last_t is not None and t_ns <= self._last_t:
            if t_ns == self._last_t:
                self.stats.duplicate += 1
                self.stats.warn(f"line {number}: time {t_ns} ns repeats the last frame's; "
                                "dropped")
            else:
                self.stats.out_of_order += 1
                self.stats.warn(f"line {number}: time {t_ns} ns is before the last frame's "
                                f"({self._last_t} ns); dropped")
            return None
        if self._last_t is not None and self.max_time_jump_ns > 0 and (
                (t_ns - self._last_t) - (now - self._last_arrival) > self.max_time_jump_ns):
            self.stats.time_jumps += 1
            self.stats.warn(f"line {number}: time {t_ns} ns jumps "
                            f"{(t_ns - self._last_t) * 1e-9:.3g} s ahead of the last frame "
                            f"in {(now - self._last_arrival) * 1e-9:.3g} s of receive time; "
                            "dropped")
            return None
        if self.max_age_ns and time.perf_counter_ns() - now > self.max_age_ns:
            self.stats.stale += 1
            return None
        if not self._take_token(now):
            self.stats.rate_limited += 1
            self.stats.warn(f"line {number}: frames arrive faster than {self.max_rate_hz:g} "
                            "Hz; dropped")
            return None
        first = self._last_t is None
        self._confirmed = self._confirmed or not first
        self._last_t = t_ns
        self._last_arrival = now
        self.stats.frames += 1
        return StreamFrame(t_ns, now, pos, ori, flags, number, first)

    def _take_token(self, now: int) -> bool:
        if self.max_rate_hz <= 0:
            return True
        if self._refilled_ns is not None:
            self._tokens = min(self.burst, self._tokens
                               + (now - self._refilled_ns) * 1e-9 * self.max_rate_hz)
        self._refilled_ns = now
        if self._tokens >= 1.0:
            self._tokens -= 1.0
            return True
        return False

    def _comment(self, text: str) -> None:
        body = text.lstrip("#").strip()
        key, sep, value = body.partition(":")
        if sep:
            self._meta[key.strip().lower()] = value.strip()

    def _apply_meta(self) -> None:
        units = self._units_override or self._meta.get("units", "m")
        frame = self._frame_override or self._meta.get("frame", "yup_rh")
        if units not in UNITS:
            raise GuidanceError(f"hand stream: '# units: {units}' is not one of m, cm, mm")
        if frame not in FRAMES:
            raise GuidanceError(f"hand stream: '# frame: {frame}' is not one of "
                                f"{', '.join(FRAMES)}")
        self.units_m = UNITS[units]
        self.source_frame = next(f for f in FRAMES if f == frame)

    # ---- CSV -----------------------------------------------------------------------------
    def _csv_header(self, text: str, number: int) -> None:
        from hgcli.session.formats.plain_csv import _Columns

        names = [n.strip() for n in text.split(",")]
        if names[0] not in TIME_UNITS:
            raise GuidanceError(f"hand stream line {number}: the CSV header must start with "
                                f"the time (t_s, t_ms, t_us or t_ns), got {names[0]!r}",
                                hint="see the CSV layout in docs/session-format.md")
        try:
            cols = _Columns(Path("hand stream"), names, number)
        except HgcliError as err:
            raise GuidanceError(str(err), hint="see docs/session-format.md") from None
        if not cols.joint:
            raise GuidanceError(f"hand stream line {number}: the CSV header names no hand "
                                "joint columns")
        self._time_scale = TIME_UNITS[names[0]]
        self._csv = cols
        self._csv_width = len(names)
        # Precomputed gathers: per (hand, joint) the value columns, for one vector op a row.
        entries = sorted(cols.joint.items(), key=lambda kv: (kv[0][0], cols.index[kv[0]]))
        self._csv_pos = [(h, cols.index[(h, j)], [f["x"], f["y"], f["z"]])
                         for (h, j), f in entries]
        self._csv_quat = [(h, cols.index[(h, j)], [f["qx"], f["qy"], f["qz"], f["qw"]])
                          for (h, j), f in entries if "qx" in f]
        self._csv_palm = [h for h in (0, 1) if any(k[0] == h for k in cols.index)
                          and not cols.has_palm(h)]

    def _csv_row(self, text: str) -> tuple[int, F32, F32, U8]:
        cells = text.split(",")
        if len(cells) != self._csv_width:
            raise _MalformedError(f"{len(cells)} values, the header has {self._csv_width}")
        try:
            if self._time_scale == 1:
                t_ns = int(cells[0])
            else:
                t = float(cells[0])
                if not math.isfinite(t):
                    raise ValueError(cells[0])
                t_ns = round(min(max(t, -1e200), 1e200) * self._time_scale)
            values = np.array([float(c) if c.strip() else np.nan for c in cells], np.float64)
        except ValueError as err:
            raise _MalformedError(f"not a number ({err})") from None
        _check_time(t_ns)
        pos = np.full((2, N_HAND_JOINTS, 3), np.nan)
        ori = np.full((2, N_HAND_JOINTS, 4), np.nan)
        for h, j, c in self._csv_pos:
            pos[h, j] = values[c]
        for h, j, c in self._csv_quat:
            ori[h, j] = values[c]
        for h, col in self._csv.tracked.items():
            if not values[col] > 0.5:
                pos[h] = np.nan
                ori[h] = np.nan
        return (t_ns, *self._finish(pos, ori, self._csv_palm))

    # ---- JSON lines ----------------------------------------------------------------------
    def _json_line(self, text: str) -> tuple[int, F32, F32, U8] | None:
        if not _nesting_within(text, MAX_JSON_DEPTH):
            raise _MalformedError(f"JSON nested deeper than {MAX_JSON_DEPTH} levels")
        try:
            obj = json.loads(text)
        except ValueError as err:
            raise _MalformedError(f"not JSON ({err})") from None
        if not isinstance(obj, dict):
            raise _MalformedError("a JSON line must be an object")
        first, self._json_started = not self._json_started, True
        if obj.get("format") == "hgcli-hands" and not first:
            # Units or axes switched under a moving robot would teleport the hand.
            raise _MalformedError("a header after the first line; ignored")
        if obj.get("format") == "hgcli-hands":
            for key in ("units", "frame"):
                if key in obj:
                    self._meta[key] = str(obj[key])
            self._apply_meta()
            return None
        if "t_ns" in obj and isinstance(obj["t_ns"], int) and not isinstance(obj["t_ns"], bool):
            t_ns = int(obj["t_ns"])
        elif ("t_s" in obj and isinstance(obj["t_s"], (int, float))
              and not isinstance(obj["t_s"], bool) and math.isfinite(obj["t_s"])):
            t_ns = round(min(max(float(obj["t_s"]), -1e200), 1e200) * 1e9)
        else:
            raise _MalformedError("no time (an integer t_ns or a number t_s)")
        _check_time(t_ns)
        pos = np.full((2, N_HAND_JOINTS, 3), np.nan)
        ori = np.full((2, N_HAND_JOINTS, 4), np.nan)
        palm: list[int] = []
        for h, side in enumerate(SIDES):
            hand = obj.get(side)
            if hand is None:
                continue
            if not isinstance(hand, dict) or "position" not in hand:
                raise _MalformedError(f"{side} must be an object with a position list")
            p = _joint_array(hand["position"], 3, f"{side}.position")
            offset = N_HAND_JOINTS - len(p)
            pos[h, offset:] = p
            if offset:
                palm.append(h)
            if hand.get("orientation") is not None:
                q = _joint_array(hand["orientation"], 4, f"{side}.orientation")
                if len(q) != len(p):
                    raise _MalformedError(f"{side}.orientation has {len(q)} joints, position "
                                     f"{len(p)}")
                ori[h, offset:] = q
        return (t_ns, *self._finish(pos, ori, palm))

    # ---- both ----------------------------------------------------------------------------
    def _finish(self, pos: NDArray[np.float64], ori: NDArray[np.float64], palm: list[int]
                ) -> tuple[F32, F32, U8]:
        from hgcli.session.formats.joints import derive_palm

        # Bounds before any arithmetic: a 1e308 would overflow in the conversion (and print
        # numpy's warning); no headset reports a joint a kilometre away.
        with np.errstate(invalid="ignore"):
            if np.any(np.abs(pos) * self.units_m > MAX_COORDINATE_M):
                raise _MalformedError(f"a coordinate beyond {MAX_COORDINATE_M:g} m")
            if np.any(np.abs(ori) > MAX_QUATERNION_COMPONENT):
                raise _MalformedError("an orientation that is not a quaternion")
        ok_p = np.all(np.isfinite(pos), axis=-1)
        ok_q = np.all(np.isfinite(ori), axis=-1) & ok_p
        flags = (np.where(ok_p, POSITION_VALID | POSITION_TRACKED, 0)
                 | np.where(ok_q, ORIENTATION_VALID | ORIENTATION_TRACKED, 0)).astype(np.uint8)
        world = convert_positions(pos, self.source_frame, self.units_m).astype(np.float32)
        quat = convert_quaternions(ori, self.source_frame).astype(np.float32)
        for h in palm:
            radius = np.zeros(N_HAND_JOINTS, np.float32)
            derive_palm(world[h], quat[h], radius, flags[h])
        valid_p = (flags & POSITION_VALID).astype(bool)
        valid_q = (flags & ORIENTATION_VALID).astype(bool)
        if not (np.all(np.isfinite(world[valid_p])) and np.all(np.isfinite(quat[valid_q]))):
            raise _MalformedError("values that are not finite after conversion")
        return world, quat, flags


_JSON_STRING = re.compile(r'"(?:[^"\\]|\\.)*"')
_NOT_BRACKET = re.compile(r"[^\[\]{}]+")


def _nesting_within(text: str, limit: int) -> bool:
    """True when the JSON text nests at most ``limit`` deep (a scan, no recursion).

    Brackets inside strings do not count; the scan runs over the brackets alone, so it is
    cheap next to decoding, and it stops at the first level too deep."""
    if text.count("[") + text.count("{") <= limit:
        return True
    depth = 0
    for ch in _NOT_BRACKET.sub("", _JSON_STRING.sub("", text)):
        if ch in "[{":
            depth += 1
            if depth > limit:
                return False
        else:
            depth -= 1
    return True


def _check_time(t_ns: int) -> None:
    if not -MAX_ABS_T_NS < t_ns < MAX_ABS_T_NS:
        raise _MalformedError(f"time {t_ns} ns is out of range")


def _joint_array(value: Any, width: int, what: str) -> NDArray[np.float64]:
    if not isinstance(value, list) or len(value) not in (N_HAND_JOINTS, N_HAND_JOINTS - 1):
        raise _MalformedError(f"{what} must list 26 (or 25, no palm) joints")
    out = np.full((len(value), width), np.nan)
    for k, item in enumerate(value):
        if item is None:
            continue
        if not isinstance(item, list) or len(item) != width:
            raise _MalformedError(f"{what}[{k}] must be {width} numbers or null")
        try:
            out[k] = [float(v) for v in item]
        except (TypeError, ValueError, OverflowError):
            raise _MalformedError(f"{what}[{k}] must be {width} numbers or null") from None
    return out


def iter_frames(parser: StreamParser, lines: Iterator[str]) -> Iterator[StreamFrame]:
    """Frames of a finite sequence of lines (tests and offline use)."""
    for line in lines:
        frame = parser.feed(line)
        if frame is not None:
            yield frame
