"""hgcli's plain CSV layout for hand joints and head pose (docs/session-format.md).

Wide: one row per time stamp, one column per value. Optional ``#`` comment lines before
the header say ``# units: m|cm|mm`` and ``# frame: rep103|yup_rh|unity``. The first column
is the time, named for its unit: ``t_s``, ``t_ms``, ``t_us`` or ``t_ns``. Then any of:

- ``head_x, head_y, head_z, head_qx, head_qy, head_qz, head_qw``;
- ``<hand>_<joint>_<field>`` with hand ``left``/``right``, joint an OpenXR name
  (``index_tip``), a WebXR name (``index-finger-tip``) or ``j<k>``, and field ``x y z``
  (required), ``qx qy qz qw`` (optional, all four), ``radius`` (optional);
- ``<hand>_tracked`` (optional, 0 or 1): 0 marks the whole hand untracked in that row.

A hand has all 26 OpenXR joints, or 25 without the palm (WebXR's set: the palm is
derived). An empty cell or ``nan`` is a value not known in that row: the joint is then not
valid, and a row with empty head cells has no head sample.

The body is streamed line by line into numpy's C reader (one call, the text is never held
whole); only on an error is the file scanned again to name the bad line.
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import NoReturn, TextIO

import numpy as np

from hgcli.frames import SourceFrame
from hgcli.session.formats.base import (
    Importer,
    Locator,
    RawHands,
    RawHead,
    ReadOptions,
    Recording,
    fail,
    read_text,
)
from hgcli.session.formats.joints import KNOWN_SETS, WEBXR_JOINTS, derive_palm, openxr_index
from hgcli.session.model import (
    N_HAND_JOINTS,
    ORIENTATION_TRACKED,
    ORIENTATION_VALID,
    PALM,
    POSITION_TRACKED,
    POSITION_VALID,
)

TIME_UNITS: dict[str, int] = {"t_s": 1_000_000_000, "t_ms": 1_000_000, "t_us": 1_000, "t_ns": 1}
UNITS: dict[str, float] = {"m": 1.0, "cm": 0.01, "mm": 0.001}
FRAMES: tuple[SourceFrame, ...] = ("rep103", "yup_rh", "unity")
HEAD_FIELDS = ("x", "y", "z", "qx", "qy", "qz", "qw")
JOINT_FIELDS = ("x", "y", "z", "qx", "qy", "qz", "qw", "radius")
SIDES = {"left": 0, "right": 1}
_HEADER = re.compile(rb"^(?:#[^\n]*\n|\s*\n)*t_(?:s|ms|us|ns)\s*,", re.M)
_META = re.compile(r"^#\s*([A-Za-z_-]+)\s*:\s*(\S+)")


def sniff(head: bytes, path: Path) -> bool:
    return bool(_HEADER.match(head.lstrip(b"\xef\xbb\xbf")))


class _Columns:
    """Where each value sits in a row: head fields, per hand the joints' fields."""

    def __init__(self, path: Path, names: list[str], line: int) -> None:
        self.head: dict[str, int] = {}
        self.tracked: dict[int, int] = {}
        self.joint: dict[tuple[int, str], dict[str, int]] = {}
        for col, raw in enumerate(names[1:], start=1):
            name = raw.strip()
            if name.startswith("head_") and name[5:] in HEAD_FIELDS:
                self.head[name[5:]] = col
                continue
            side, _, rest = name.partition("_")
            if side not in SIDES:
                raise fail(path, f"unknown column {name!r} (expected head_*, left_* or "
                           "right_*)", f"line {line}")
            if rest == "tracked":
                self.tracked[SIDES[side]] = col
                continue
            joint, _, field = rest.rpartition("_")
            if field not in JOINT_FIELDS or not joint:
                raise fail(path, f"column {name!r} has no known field (x, y, z, qx, qy, qz, "
                           "qw, radius)", f"line {line}")
            self.joint.setdefault((SIDES[side], joint), {})[field] = col
        if self.head and set(self.head) != set(HEAD_FIELDS):
            missing = sorted(set(HEAD_FIELDS) - set(self.head))
            raise fail(path, f"head columns lack {', '.join('head_' + m for m in missing)}",
                       f"line {line}")
        for (h, joint), fields in self.joint.items():
            label = f"{('left', 'right')[h]}_{joint}"
            if not {"x", "y", "z"} <= set(fields):
                raise fail(path, f"joint {label} needs x, y and z columns", f"line {line}")
            quat = {"qx", "qy", "qz", "qw"} & set(fields)
            if quat and len(quat) != 4:
                raise fail(path, f"joint {label} has only some of qx, qy, qz, qw",
                           f"line {line}")
        self.index = self._joint_indices(path, line)

    def _joint_indices(self, path: Path, line: int) -> dict[tuple[int, str], int]:
        """OpenXR index of every (hand, joint name) column group, checking the joint sets."""
        out: dict[tuple[int, str], int] = {}
        for h in (0, 1):
            names = [j for (hh, j) in self.joint if hh == h]
            if not names:
                continue
            side = ("left", "right")[h]
            numbered = [j for j in names if re.fullmatch(r"j\d+", j)]
            if numbered and len(numbered) != len(names):
                raise fail(path, f"{side} hand mixes numbered (j<k>) and named joints",
                           f"line {line}")
            if len(names) not in (N_HAND_JOINTS, N_HAND_JOINTS - 1):
                raise fail(path, f"{side} hand has {len(names)} joints, which fits no known "
                           f"set ({KNOWN_SETS})", f"line {line}")
            for j in names:
                if numbered:
                    k = int(j[1:])
                    idx = k if len(names) == N_HAND_JOINTS else k + 1
                    if k >= len(names):
                        raise fail(path, f"{side} joint {j} is beyond the {len(names)}-joint "
                                   "set", f"line {line}")
                else:
                    found = openxr_index(j)
                    if found is None:
                        raise fail(path, f"unknown {side} joint name {j!r} (OpenXR names "
                                   f"like index_tip, WebXR like {WEBXR_JOINTS[9]}, MRTK like "
                                   "IndexTip)", f"line {line}")
                    idx = found
                out[(h, j)] = idx
            got = sorted(out[(h, j)] for j in names)
            want = list(range(N_HAND_JOINTS)) if len(names) == N_HAND_JOINTS else list(
                range(1, N_HAND_JOINTS))
            if got != want:
                raise fail(path, f"{side} hand names a joint twice or lacks one (need all 26 "
                           "OpenXR joints, or all but the palm)", f"line {line}")
        return out

    def has_palm(self, h: int) -> bool:
        return any(self.index[key] == PALM for key in self.index if key[0] == h)


def _header(path: Path, fh: TextIO) -> tuple[dict[str, str], list[str], int]:
    """The ``# key: value`` comments, the header's column names and its line number."""
    meta: dict[str, str] = {}
    for number, line in enumerate(fh, start=1):
        if line.startswith("#") or not line.strip():
            m = _META.match(line)
            if m:
                meta[m.group(1).lower()] = m.group(2)
            continue
        return meta, line.rstrip("\r\n").split(","), number
    raise fail(path, "has no header row (t_s, ...)")


class _Rows:
    """The data rows, streamed to numpy (the text is never held whole); remembers each
    row's line number and, for ``t_ns``, its time cell."""

    def __init__(self, fh: TextIO, header_line: int, keep_time: bool) -> None:
        self.fh, self.header_line, self.keep_time = fh, header_line, keep_time
        self.lines: list[int] = []
        self.times: list[str] = []

    def __iter__(self) -> Iterator[str]:
        for number, raw in enumerate(self.fh, start=self.header_line + 1):
            line = raw.rstrip("\r\n")
            if not line.strip() or line.startswith("#"):
                continue
            self.lines.append(number)
            if self.keep_time:
                self.times.append(line.split(",", 1)[0])
            yield _filled(line)


def read(path: Path, options: ReadOptions) -> Recording:
    try:
        with path.open(encoding="utf-8-sig", newline="") as fh:
            meta, names, header_line = _header(path, fh)
            cols, time_name = _check_header(path, names, header_line)
            rows = _Rows(fh, header_line, keep_time=time_name == "t_ns")
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", UserWarning)  # "no data": handled below
                    values: np.ndarray | None = np.loadtxt(rows, delimiter=",", ndmin=2,
                                                           dtype=np.float64, comments=None)
            except ValueError:
                values = None
    except UnicodeDecodeError:
        read_text(path)  # raises the error with its byte offset
        raise
    except OSError as err:
        raise fail(path, f"cannot be read ({err.strerror or err})") from None
    if values is not None and len(values) == 0:
        raise fail(path, "has a header but no data rows")
    if values is None or values.shape[1] != len(names):
        _explain(path, header_line, len(names))
    notes: list[str] = []
    units = meta.get("units", "m")
    if units not in UNITS:
        raise fail(path, f"'# units: {units}' is not one of m, cm, mm")
    frame_name = meta.get("frame")
    if frame_name is not None and frame_name not in FRAMES:
        raise fail(path, f"'# frame: {frame_name}' is not one of {', '.join(FRAMES)}")
    if frame_name is None and options.source_frame is None:
        notes.append(f"{path}: no '# frame:' line; taken as yup_rh (headset world, +y up)")
    frame: SourceFrame = next((f for f in FRAMES if f == frame_name), "yup_rh")
    t_ns = _time(path, rows.times, rows.lines, values[:, 0], TIME_UNITS[time_name])
    where = Locator("line", np.asarray(rows.lines, np.int64))
    hands = _hands(values, cols, t_ns, where) if cols.joint else None
    head = _head(values, cols, t_ns, where) if cols.head else None
    if hands is None and head is None:
        raise fail(path, "has no head or hand columns", f"line {header_line}")
    return Recording(source_frame=frame, units_m=UNITS[units], hands=hands, head=head,
                     warnings=tuple(notes), details={"rows": len(values)})


def _check_header(path: Path, names: list[str], line: int) -> tuple[_Columns, str]:
    time_name = names[0].strip()
    if time_name not in TIME_UNITS:
        raise fail(path, f"the first column must be the time (t_s, t_ms, t_us or t_ns), got "
                   f"{time_name!r}", f"line {line}")
    return _Columns(path, names, line), time_name


def _filled(row: str) -> str:
    """The row with empty cells ("not known") written as nan, for numpy's C parser."""
    if ",," in row:
        row = row.replace(",,", ",nan,").replace(",,", ",nan,")
    if row.startswith(","):
        row = "nan" + row
    if row.endswith(","):
        row += "nan"
    return row


def _explain(path: Path, header_line: int, width: int) -> NoReturn:
    """Find and name the row numpy could not parse (the slow path, only on error)."""
    lines = read_text(path).splitlines()
    for k in range(header_line, len(lines)):
        row = lines[k]
        if not row.strip() or row.startswith("#"):
            continue
        cells = row.split(",")
        if len(cells) != width:
            raise fail(path, f"row has {len(cells)} cells, the header {width}", f"line {k + 1}")
        for cell in cells:
            try:
                float(cell) if cell.strip() else 0.0
            except ValueError:
                raise fail(path, f"cell {cell.strip()!r} is not a number",
                           f"line {k + 1}") from None
    raise fail(path, "cannot be parsed as numbers")


def _time(path: Path, cells: list[str], line_of: list[int], t: np.ndarray,
          per_unit: int) -> np.ndarray:
    """int64 ns from the time column (``cells``: the raw t_ns cells, else unused)."""
    bad = ~np.isfinite(t)
    if bad.any():
        k = int(np.argmax(bad))
        raise fail(path, "time is missing or not a number", f"line {line_of[k]}")
    if per_unit == 1:
        # Nanosecond clocks exceed float64's 53-bit integers: parse them as integers.
        try:
            return np.array(cells, dtype=np.int64)
        except (ValueError, OverflowError):
            k = next(i for i, c in enumerate(cells) if not c.strip().lstrip("-").isdigit()
                     or abs(int(c)) >= 2**63)
            raise fail(path, "t_ns must be a whole number of 64 bits",
                       f"line {line_of[k]}") from None
    if np.abs(t).max() * per_unit > 9.2e18:
        raise fail(path, "time is out of range", f"line {line_of[int(np.argmax(np.abs(t)))]}")
    out: np.ndarray = np.rint(t * per_unit).astype(np.int64)
    return out


def _gather(values: np.ndarray, cols: _Columns, fields: tuple[str, ...]) -> np.ndarray:
    """(N, 2, 26, len(fields)) float64: the named fields of every joint, NaN where absent."""
    idx = np.full((2, N_HAND_JOINTS, len(fields)), -1, np.int64)
    for (h, joint), where in cols.joint.items():
        for k, name in enumerate(fields):
            idx[h, cols.index[(h, joint)], k] = where.get(name, -1)
    out: np.ndarray = values[:, np.maximum(idx, 0)]
    out[:, idx < 0] = np.nan
    return out


def _hands(values: np.ndarray, cols: _Columns, t_ns: np.ndarray, where: Locator) -> RawHands:
    p = _gather(values, cols, ("x", "y", "z"))
    ok_p = np.all(np.isfinite(p), axis=-1)
    q = _gather(values, cols, ("qx", "qy", "qz", "qw"))
    ok_q = np.all(np.isfinite(q), axis=-1) & ok_p
    r = _gather(values, cols, ("radius",))[..., 0]
    for h, col in cols.tracked.items():
        off = ~(values[:, col] > 0.5)
        ok_p[off, h] = False
        ok_q[off, h] = False
    position = np.where(ok_p[..., None], p, np.nan).astype(np.float32)
    orientation = np.where(ok_q[..., None], q, np.nan).astype(np.float32)
    radius = np.where(ok_p & np.isfinite(r), r, 0.0).astype(np.float32)
    flags = (np.where(ok_p, POSITION_VALID | POSITION_TRACKED, 0)
             | np.where(ok_q, ORIENTATION_VALID | ORIENTATION_TRACKED, 0)).astype(np.uint8)
    for h in (0, 1):
        if any(key[0] == h for key in cols.index) and not cols.has_palm(h):
            derive_palm(position[:, h], orientation[:, h], radius[:, h], flags[:, h])
    return RawHands(t_ns=t_ns, position=position, orientation=orientation, radius=radius,
                    flags=flags, where=where)


def _head(values: np.ndarray, cols: _Columns, t_ns: np.ndarray, where: Locator) -> RawHead:
    v = values[:, [cols.head[f] for f in HEAD_FIELDS]]
    keep = np.all(np.isfinite(v), axis=1)
    return RawHead(t_ns=t_ns[keep], position=v[keep, :3], orientation=v[keep, 3:],
                   where=where.take(keep))


IMPORTER = Importer(
    name="csv",
    description="hgcli plain CSV: one row per time, head and hand joint columns",
    provides=frozenset({"hands", "head"}),
    suffixes=(".csv",),
    sniff=sniff,
    read=read,
)
