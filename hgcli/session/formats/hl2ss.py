"""hl2ss spatial-input recordings (HoloLens 2 Sensor Streaming's ``.bin`` stream files).

Layout (little-endian; reference: headset-formats.md): a header of magic ``HL2SSV23``
(older ``V02HL2SS``, ``X38HL2SS``), u16 port, u32 user-data length and the user data;
then packets of u64 timestamp (100 ns ticks), u32 payload size and the payload. A
spatial-input payload is 1936 bytes: u32 validity mask (1 head, 2 eye, 4 left hand,
8 right hand), head position, forward and up (9 float32), eye ray origin and direction
(6 float32), then 2 x 26 joints of orientation xyzw, position xyz, radius (float32) and
accuracy (int32: 0 high, 1 approximate). Frame: the app's stationary frame, right-handed,
+y up, metres.

Every packet has the same size, so the whole body is read with one structured
``np.frombuffer`` after checking the size fields (no per-packet Python loop).
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from hgcli.frames import matrix_to_quat_xyzw
from hgcli.session.formats.base import (
    Importer,
    Locator,
    RawHands,
    RawHead,
    ReadOptions,
    Recording,
    fail,
    read_bytes,
)
from hgcli.session.model import ALL_VALID, ORIENTATION_VALID, POSITION_VALID

MAGICS: dict[bytes, str] = {b"HL2SSV23": "V23", b"V02HL2SS": "V02", b"X38HL2SS": "X38"}
SPATIAL_INPUT_PORT = 3812
HEADER = struct.Struct("<8sHI")

HEAD_VALID, EYE_VALID, LEFT_VALID, RIGHT_VALID = 0x1, 0x2, 0x4, 0x8
ACCURACY_HIGH, ACCURACY_APPROXIMATE = 0, 1

JOINT_DTYPE = np.dtype([
    ("orientation", "<f4", (4,)),
    ("position", "<f4", (3,)),
    ("radius", "<f4"),
    ("accuracy", "<i4"),
])
PAYLOAD_DTYPE = np.dtype([
    ("valid", "<u4"),
    ("head_position", "<f4", (3,)),
    ("head_forward", "<f4", (3,)),
    ("head_up", "<f4", (3,)),
    ("eye_origin", "<f4", (3,)),
    ("eye_direction", "<f4", (3,)),
    ("hands", JOINT_DTYPE, (2, 26)),
])
PACKET_DTYPE = np.dtype([("timestamp", "<u8"), ("size", "<u4"), ("payload", PAYLOAD_DTYPE)])
PAYLOAD_SIZE = PAYLOAD_DTYPE.itemsize  # 1936
PACKET_SIZE = PACKET_DTYPE.itemsize  # 1948
# Ticks beyond this overflow int64 nanoseconds.
MAX_TICKS = (2**63 - 1) // 100


def sniff(head: bytes, path: Path) -> bool:
    return head[:8] in MAGICS


def read(path: Path, options: ReadOptions) -> Recording:
    data = read_bytes(path)
    if len(data) < HEADER.size:
        raise fail(path, f"truncated hl2ss header ({len(data)} bytes, need {HEADER.size})",
                   "byte 0")
    magic, port, user_len = HEADER.unpack_from(data, 0)
    if magic not in MAGICS:
        raise fail(path, f"wrong magic {magic!r} for an hl2ss recording (expected "
                   f"{' or '.join(repr(m) for m in MAGICS)})", "byte 0")
    body_at = HEADER.size + user_len
    if body_at > len(data):
        raise fail(path, f"truncated: the header announces {user_len} bytes of user data, "
                   f"only {len(data) - HEADER.size} follow", f"byte {HEADER.size - 4}")
    warnings: list[str] = []
    if port != SPATIAL_INPUT_PORT:
        warnings.append(f"{path}: header names port {port}, not spatial input "
                        f"({SPATIAL_INPUT_PORT}); read as spatial input since the packets fit")
    body = memoryview(data)[body_at:]
    n, rest = divmod(len(body), PACKET_SIZE)
    packets = np.frombuffer(body, dtype=PACKET_DTYPE, count=n)
    bad = np.flatnonzero(packets["size"] != PAYLOAD_SIZE)
    if len(bad):
        k = int(bad[0])
        raise fail(path, f"packet {k} declares a payload of {int(packets['size'][k])} bytes; "
                   f"spatial-input payloads have {PAYLOAD_SIZE} (corrupt file, or not a "
                   f"spatial-input stream: port {port})",
                   f"byte {body_at + k * PACKET_SIZE + 8}")
    if rest:
        raise fail(path, f"truncated: the last packet has {rest} of {PACKET_SIZE} bytes",
                   f"byte {body_at + n * PACKET_SIZE}")
    if n == 0:
        raise fail(path, "holds no packets (an empty recording)", f"byte {body_at}")
    offsets = body_at + np.arange(n, dtype=np.int64) * PACKET_SIZE
    ticks = packets["timestamp"]
    too_big = np.flatnonzero(ticks > MAX_TICKS)
    if len(too_big):
        k = int(too_big[0])
        raise fail(path, f"timestamp {int(ticks[k])} of packet {k} is out of range",
                   f"byte {int(offsets[k])}")
    t_ns = ticks.astype(np.int64) * 100
    p = packets["payload"]
    valid = p["valid"]
    unknown = int(np.count_nonzero(valid & ~np.uint32(0xF)))
    if unknown:
        warnings.append(f"{path}: {unknown} packets set unknown validity bits (ignored)")
    hands = _hands(path, p, valid, t_ns, offsets)
    head = _head(path, p, valid, t_ns, offsets)
    details: dict[str, object] = {
        "version": MAGICS[magic], "port": int(port), "packets": n,
        "eye_valid_packets": int(np.count_nonzero(valid & EYE_VALID)),
    }
    return Recording(source_frame="yup_rh", units_m=1.0, hands=hands, head=head,
                     warnings=tuple(warnings), details=details)


def _hands(path: Path, p: np.ndarray, valid: np.ndarray, t_ns: np.ndarray,
           offsets: np.ndarray) -> RawHands:
    joints = p["hands"]  # (N, 2, 26)
    accuracy = joints["accuracy"]
    hand_valid = np.stack([(valid & LEFT_VALID) != 0, (valid & RIGHT_VALID) != 0], axis=1)
    odd = hand_valid[:, :, None] & (accuracy != ACCURACY_HIGH) & (accuracy != ACCURACY_APPROXIMATE)
    if odd.any():
        k, h, j = (int(v) for v in np.argwhere(odd)[0])
        raise fail(path, f"packet {k}: {('left', 'right')[h]} hand joint {j} has accuracy "
                   f"{int(accuracy[k, h, j])} (expected 0 high or 1 approximate)",
                   f"byte {int(offsets[k])}")
    flags = np.zeros(accuracy.shape, np.uint8)
    flags[hand_valid[:, :, None] & (accuracy == ACCURACY_HIGH)] = ALL_VALID
    flags[hand_valid[:, :, None] & (accuracy == ACCURACY_APPROXIMATE)] = (
        POSITION_VALID | ORIENTATION_VALID)
    off = flags == 0
    position = joints["position"].astype(np.float32)
    orientation = joints["orientation"].astype(np.float32)
    radius = joints["radius"].astype(np.float32)
    position[off] = np.nan
    orientation[off] = np.nan
    radius[off] = 0.0
    return RawHands(t_ns=t_ns, position=position, orientation=orientation, radius=radius,
                    flags=flags, where=Locator("byte", offsets))


def _head(path: Path, p: np.ndarray, valid: np.ndarray, t_ns: np.ndarray,
          offsets: np.ndarray) -> RawHead:
    keep = (valid & HEAD_VALID) != 0
    pos = p["head_position"][keep].astype(np.float64)
    fwd = p["head_forward"][keep].astype(np.float64)
    up = p["head_up"][keep].astype(np.float64)
    where = offsets[keep]
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        fn = np.linalg.norm(fwd, axis=1, keepdims=True)
        f = fwd / fn
        u = up - np.sum(up * f, axis=1, keepdims=True) * f
        un = np.linalg.norm(u, axis=1, keepdims=True)
        u = u / un
    bad = ~(np.isfinite(fn[:, 0]) & np.isfinite(un[:, 0]) & (fn[:, 0] > 1e-6) &
            (un[:, 0] > 1e-6) & np.all(np.isfinite(pos), axis=1))
    if bad.any():
        k = int(np.argmax(bad))
        raise fail(path, "head pose is not finite or its forward and up vectors are "
                   "degenerate (zero or parallel)", f"byte {int(where[k])}")
    # Head frame: x right, y up, z back (the view looks along -z), right = up x back.
    back = -f
    right = np.cross(u, back)
    rot = np.stack([right, u, back], axis=-1)
    quat = matrix_to_quat_xyzw(rot) if len(rot) else np.zeros((0, 4))
    return RawHead(t_ns=t_ns[keep], position=pos, orientation=quat,
                   where=Locator("byte", where))


IMPORTER = Importer(
    name="hl2ss",
    description="hl2ss spatial-input recording (HoloLens 2: head, eye ray, 2 x 26 hand joints)",
    provides=frozenset({"hands", "head"}),
    suffixes=(".bin",),
    sniff=sniff,
    read=read,
)
