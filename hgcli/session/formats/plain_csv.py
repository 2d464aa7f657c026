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

The body is parsed by numpy's C reader in one call; Python only scans lines to find the
place of an error.
"""

from __future__ import annotations

import re
from pathlib import Path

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
    untracked_hands,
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
                                   f"like index_tip, or WebXR names like {WEBXR_JOINTS[9]})",
                                   f"line {line}")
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


def _meta(path: Path, lines: list[str]) -> tuple[dict[str, str], int]:
    meta: dict[str, str] = {}
    k = 0
    while k < len(lines) and (lines[k].startswith("#") or not lines[k].strip()):
        m = _META.match(lines[k])
        if m:
            meta[m.group(1).lower()] = m.group(2)
        k += 1
    if k == len(lines):
        raise fail(path, "has no header row (t_s, ...)")
    return meta, k


def read(path: Path, options: ReadOptions) -> Recording:
    lines = read_text(path).splitlines()
    meta, header_at = _meta(path, lines)
    warnings: list[str] = []
    units = meta.get("units", "m")
    if units not in UNITS:
        raise fail(path, f"'# units: {units}' is not one of m, cm, mm")
    frame_name = meta.get("frame")
    if frame_name is not None and frame_name not in FRAMES:
        raise fail(path, f"'# frame: {frame_name}' is not one of {', '.join(FRAMES)}")
    if frame_name is None and options.source_frame is None:
        warnings.append(f"{path}: no '# frame:' line; taken as yup_rh (headset world, +y up)")
    frame: SourceFrame = next((f for f in FRAMES if f == frame_name), "yup_rh")
    names = lines[header_at].split(",")
    time_name = names[0].strip()
    if time_name not in TIME_UNITS:
        raise fail(path, f"the first column must be the time (t_s, t_ms, t_us or t_ns), got "
                   f"{time_name!r}", f"line {header_at + 1}")
    cols = _Columns(path, names, header_at + 1)
    row_at = [i for i in range(header_at + 1, len(lines))
              if lines[i].strip() and not lines[i].startswith("#")]
    if not row_at:
        raise fail(path, "has a header but no data rows")
    rows = [lines[i] for i in row_at]
    values = _parse(path, rows, row_at, len(names))
    t_ns = _time(path, rows, row_at, values[:, 0], TIME_UNITS[time_name])
    where = Locator("line", np.asarray(row_at, np.int64) + 1)
    hands = _hands(values, cols, t_ns, where) if cols.joint else None
    head = _head(values, cols, t_ns, where) if cols.head else None
    if hands is None and head is None:
        raise fail(path, "has no head or hand columns", f"line {header_at + 1}")
    return Recording(source_frame=frame, units_m=UNITS[units], hands=hands, head=head,
                     warnings=tuple(warnings), details={"rows": len(rows)})


def _parse(path: Path, rows: list[str], row_at: list[int], width: int) -> np.ndarray:
    body = "\n".join(rows)
    # Empty cells mean "not known": make them nan for numpy's C parser.
    body = body.replace(",,", ",nan,").replace(",,", ",nan,")
    body = body.replace("\n,", "\nnan,").replace(",\n", ",nan\n")
    if body.startswith(","):
        body = "nan" + body
    if body.endswith(","):
        body += "nan"
    try:
        values = np.loadtxt(body.splitlines(), delimiter=",", dtype=np.float64, ndmin=2,
                            comments=None)
    except ValueError:
        values = None
    if values is None or values.shape[1] != width:
        for k, row in enumerate(rows):
            cells = row.split(",")
            if len(cells) != width:
                raise fail(path, f"row has {len(cells)} cells, the header {width}",
                           f"line {row_at[k] + 1}") from None
            for cell in cells:
                try:
                    float(cell) if cell.strip() else 0.0
                except ValueError:
                    raise fail(path, f"cell {cell.strip()!r} is not a number",
                               f"line {row_at[k] + 1}") from None
        raise fail(path, "cannot be parsed as numbers")
    return values


def _time(path: Path, rows: list[str], row_at: list[int], t: np.ndarray,
          per_unit: int) -> np.ndarray:
    bad = ~np.isfinite(t)
    if bad.any():
        k = int(np.argmax(bad))
        raise fail(path, "time is missing or not a number", f"line {row_at[k] + 1}")
    if per_unit == 1:
        # Nanosecond clocks exceed float64's 53-bit integers: parse them as integers.
        try:
            return np.array([r.split(",", 1)[0] for r in rows], dtype=np.int64)
        except ValueError:
            k = next(i for i, r in enumerate(rows) if not r.split(",", 1)[0].strip().lstrip(
                "-").isdigit())
            raise fail(path, "t_ns must be a whole number", f"line {row_at[k] + 1}") from None
    if np.abs(t).max() * per_unit > 9.2e18:
        raise fail(path, "time is out of range", f"line {row_at[int(np.argmax(np.abs(t)))] + 1}")
    out: np.ndarray = np.rint(t * per_unit).astype(np.int64)
    return out


def _hands(values: np.ndarray, cols: _Columns, t_ns: np.ndarray, where: Locator) -> RawHands:
    n = len(values)
    position, orientation, radius, flags = untracked_hands(n)
    for (h, joint), fields in cols.joint.items():
        j = cols.index[(h, joint)]
        p = values[:, [fields["x"], fields["y"], fields["z"]]]
        ok_p = np.all(np.isfinite(p), axis=1)
        position[:, h, j] = np.where(ok_p[:, None], p, np.nan)
        f = np.where(ok_p, POSITION_VALID | POSITION_TRACKED, 0)
        if "qx" in fields:
            q = values[:, [fields["qx"], fields["qy"], fields["qz"], fields["qw"]]]
            ok_q = np.all(np.isfinite(q), axis=1) & ok_p
            orientation[:, h, j] = np.where(ok_q[:, None], q, np.nan)
            f = f | np.where(ok_q, ORIENTATION_VALID | ORIENTATION_TRACKED, 0)
        if "radius" in fields:
            r = values[:, fields["radius"]]
            radius[:, h, j] = np.where(ok_p & np.isfinite(r), r, 0.0)
        flags[:, h, j] = f
    for h, col in cols.tracked.items():
        off = ~(values[:, col] > 0.5)
        position[off, h] = np.nan
        orientation[off, h] = np.nan
        radius[off, h] = 0.0
        flags[off, h] = 0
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
