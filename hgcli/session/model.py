"""The canonical session: what a headset recorded of a robot cell, in the world frame.

Everything is in ``world`` (REP-103: right-handed, z up, metres); time is int64 nanoseconds
from the first sample. The on-disk layout is documented in docs/session-format.md.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from hgcli.arrays import F32, F64, I64

SCHEMA_VERSION = 1
#: Time stamps beyond ±2**62 ns (146 years) are refused everywhere: every sum and
#: difference of two of them stays inside int64.
MAX_ABS_T_NS = 1 << 62

#: OpenXR XR_EXT_hand_tracking joint order (26 joints).
HAND_JOINTS: tuple[str, ...] = (
    "palm", "wrist",
    "thumb_metacarpal", "thumb_proximal", "thumb_distal", "thumb_tip",
    "index_metacarpal", "index_proximal", "index_intermediate", "index_distal", "index_tip",
    "middle_metacarpal", "middle_proximal", "middle_intermediate", "middle_distal", "middle_tip",
    "ring_metacarpal", "ring_proximal", "ring_intermediate", "ring_distal", "ring_tip",
    "little_metacarpal", "little_proximal", "little_intermediate", "little_distal", "little_tip",
)
N_HAND_JOINTS = len(HAND_JOINTS)
HANDS: tuple[str, str] = ("left", "right")
LEFT, RIGHT = 0, 1
PALM, WRIST, THUMB_TIP, INDEX_TIP = 0, 1, 5, 10

# OpenXR XrSpaceLocationFlags, per joint.
ORIENTATION_VALID = 0x1
POSITION_VALID = 0x2
ORIENTATION_TRACKED = 0x4
POSITION_TRACKED = 0x8
ALL_VALID = ORIENTATION_VALID | POSITION_VALID | ORIENTATION_TRACKED | POSITION_TRACKED


@dataclass(frozen=True)
class HandTrack:
    """Both hands over time, OpenXR 26 joints each (hand 0 left, 1 right).

    t_ns (N,) int64, strictly increasing; position (N, 2, 26, 3) and orientation
    (N, 2, 26, 4, x y z w) float32, NaN where the flags say not valid; radius (N, 2, 26)
    float32; flags (N, 2, 26) uint8 (OpenXR location flags).
    """

    t_ns: I64
    position: F32
    orientation: F32
    radius: F32
    flags: NDArray[np.uint8]

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])

    @property
    def tracked(self) -> NDArray[np.bool_]:
        """(N, 2): a hand is tracked in a frame when its palm position is valid."""
        out: NDArray[np.bool_] = (self.flags[:, :, PALM] & POSITION_VALID) != 0
        return out

    @property
    def duration_s(self) -> float:
        return float(self.t_ns[-1] - self.t_ns[0]) / 1e9 if len(self) > 1 else 0.0

    @staticmethod
    def empty(n: int) -> HandTrack:
        """``n`` frames with both hands untracked (positions NaN, flags 0)."""
        return HandTrack(
            t_ns=np.zeros(n, np.int64),
            position=np.full((n, 2, N_HAND_JOINTS, 3), np.nan, np.float32),
            orientation=np.full((n, 2, N_HAND_JOINTS, 4), np.nan, np.float32),
            radius=np.zeros((n, 2, N_HAND_JOINTS), np.float32),
            flags=np.zeros((n, 2, N_HAND_JOINTS), np.uint8),
        )


@dataclass(frozen=True)
class HeadTrack:
    """Head pose over time: t_ns (M,) int64, position (M, 3), orientation (M, 4) float32."""

    t_ns: I64
    position: F32
    orientation: F32

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])


@dataclass(frozen=True)
class SpatialMesh:
    """The headset's spatial-mapping mesh: vertices (V, 3) float64, faces (F, 3) int64."""

    vertices: F64
    faces: NDArray[np.int64]

    @property
    def bounds(self) -> F64:
        """(2, 3): minimum and maximum corner."""
        out: F64 = np.stack([self.vertices.min(axis=0), self.vertices.max(axis=0)])
        return out


@dataclass(frozen=True)
class SourceFile:
    """A file the session was made from, with its SHA-256 and the importer that read it."""

    path: str
    sha256: str
    format: str


@dataclass(frozen=True)
class Manifest:
    """What ``session.toml`` holds.

    ``seed_base2world`` is the pose of the seed hologram the user placed at the robot base
    (4x4); ``joints_at_seed`` the robot's joint values (rad or m) at that moment.
    ``clock_origin_ns`` is the wall-clock time (ns since the Unix epoch) of the session's
    t = 0 when the recording's clock was a wall clock, else None.
    """

    name: str
    robot: str
    joint_names: tuple[str, ...]
    joints_at_seed: tuple[float, ...]
    seed_base2world: F64
    hand_rate_hz: float
    head_rate_hz: float
    created_by: str = ""
    hgcli_version: str = ""
    sources: tuple[SourceFile, ...] = ()
    warnings: tuple[str, ...] = ()
    schema_version: int = SCHEMA_VERSION
    clock_origin_ns: int | None = None


@dataclass(frozen=True)
class Session:
    """A loaded session: manifest, spatial mesh, hands and head."""

    manifest: Manifest
    mesh: SpatialMesh
    hands: HandTrack
    head: HeadTrack
    extras: dict[str, object] = field(default_factory=dict)


def longest_gap(t_ns: NDArray[np.int64]) -> tuple[int, int]:
    """The longest pause of increasing times ``t_ns`` (N,): ``(i, gap_ns)`` with the gap
    between samples ``i - 1`` and ``i``; ``(0, 0)`` for fewer than two samples. Found in
    float64 and measured in Python integers, so no stamp can overflow it."""
    if len(t_ns) < 2:
        return 0, 0
    i = int(np.argmax(np.diff(np.asarray(t_ns, np.float64)))) + 1
    return i, int(t_ns[i]) - int(t_ns[i - 1])
