"""The guidance package's shared vocabulary: frame results, status codes, event kinds and
the hook protocols.

It sits at the bottom of the package with :mod:`~hgcli.guidance.config`: the solver, the
drivers and every hook implementation import from here, never from each other, to agree on
what passes between them.

- Frame status (``ST_*``, :data:`FrameStatus`), per frame for the watchdog: idle (no hand
  holds a link), ok (a valid hand holds one), fault (the holding hand was lost: tracking
  lost or a glitch), released (the hand let go on purpose).
- Event kinds (:data:`EventKind`), the ``kind`` of every recorded ``Event``.
- Hooks: :class:`GainProvider` (online gain), :class:`EeHook` (end-effector drag, fed an
  :class:`EeRequest`), :class:`SpeedScaler` (collision speed scaling per cycle).
- Results: :class:`FrameResult` (one frame), :class:`FrameBatch` (a block of frames).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Final, Literal, Protocol

import numpy as np
from numpy.typing import NDArray

from hgcli.arrays import F32, I64, U8
from hgcli.robot.model import F64

if TYPE_CHECKING:
    from hgcli.session.artifacts import Event


FrameStatus = Literal[0, 1, 2, 3]
ST_IDLE: Final = 0
ST_OK: Final = 1
ST_FAULT: Final = 2
ST_RELEASED: Final = 3

EventKind = Literal[
    "engage", "release", "limit_reached", "tracking_lost", "glitch", "resume",  # solver
    "watchdog_stop", "release_stop", "reanchor",                                # drivers
    "speed_limited",                                                            # safety
    "collision_slowdown", "collision_stop",                                     # collision
]


class GainProvider(Protocol):
    """Per-frame gain (online scaling): t_ns (N,), world positions (N, 2, 26, 3),
    flags (N, 2, 26) → gain (N,) float64."""

    def __call__(self, t_ns: I64, position: F32, flags: U8) -> F64: ...


@dataclass(frozen=True)
class EeRequest:
    """One frame's end-effector motion for an :class:`EeHook` (base frame, m, rad).

    ``previous`` / ``current`` (3,) the hand's filtered control point last frame and now;
    ``grasp_local`` (3,) the grasped point in the engaged link's segment frame; ``position``
    (26, 3) and ``orientation`` (26, 4 xyzw, or None) the raw hand joints in world.
    """

    t_ns: int
    hand: int
    link: int
    engage_seq: int
    q: F64
    previous: F64
    current: F64
    grasp_local: F64
    gain: float
    position: F32
    orientation: F32 | None


class EeHook(Protocol):
    """End-effector drag: the new joint values (n,) for one frame's hand motion."""

    def __call__(self, request: EeRequest) -> tuple[F64, list[Event]]: ...


@dataclass(frozen=True)
class FrameResult:
    """One frame: ``target_q`` (n,), ``engaged_link`` (2,) zone index per hand (-1 none),
    ``status`` (ST_*), ``grasp_local`` (2, 3) per hand (NaN when not engaged), events."""

    t_ns: int
    target_q: F64
    engaged_link: NDArray[np.int16]
    status: int
    grasp_local: F64
    events: tuple[Event, ...]


@dataclass(frozen=True)
class FrameBatch:
    """Frames ``t_ns`` (F,): ``target`` (F, n), ``link`` (F, 2) int16, ``status`` (F,) int8,
    ``grasp_local`` (F, 2, 3), ``gain`` (F,), and the events in time order."""

    t_ns: I64
    target: F64
    link: NDArray[np.int16]
    status: NDArray[np.int8]
    grasp_local: F64
    gain: F64
    events: list[Event] = field(default_factory=list)


class SpeedScaler(Protocol):
    """Collision awareness: a factor in [0, 1] on the velocity limits for the
    next cycle, from the time and the current command (position, velocity, acceleration
    (n,)) and the generator's target (n,), where the driver has them."""

    def __call__(self, t_ns: int, q: F64, dq: F64, ddq: F64 | None = None,
                 target: F64 | None = None) -> float: ...
