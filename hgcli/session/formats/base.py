"""What every importer shares: the importer record, read options and what a file yields.

An importer reads one file into a :class:`Recording` in the file's own frame convention
and units (``source_frame``, ``units_m``) and on its own clock; ``hgcli.session.ingest``
does the normalisation (metres, REP-103, nanoseconds from the first sample). Hands are
already in the OpenXR 26-joint set (each importer maps its own joint set), with NaN where
a joint is not valid and the OpenXR location flags saying why.

Each track carries a :class:`Locator` so that a bad sample found later is reported with its
place in the file (byte offset, line, frame index).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from hgcli.arrays import F32, F64, I64
from hgcli.errors import IngestError
from hgcli.frames import SourceFrame
from hgcli.session.model import Manifest

Content = Literal["mesh", "hands", "head"]
#: How many bytes of a file the sniffers see.
SNIFF_BYTES = 65536


@dataclass(frozen=True)
class Locator:
    """Where sample ``i`` of a track sits in its file: ``f"{unit} {values[i]}"``.

    ``unit`` is e.g. ``"byte"``, ``"line"`` or ``"frame"``; ``values`` (N,) int64, or None
    when the sample index itself is the place.
    """

    unit: str
    values: I64 | None = None

    def where(self, i: int) -> str:
        if self.values is None or i >= len(self.values):
            return f"{self.unit} {i}"
        return f"{self.unit} {int(self.values[i])}"

    def take(self, keep: NDArray[np.bool_]) -> Locator:
        """The locator of a subset of the samples."""
        return self if self.values is None else Locator(self.unit, self.values[keep])


@dataclass(frozen=True)
class RawMesh:
    """A triangle mesh as read: vertices (V, 3) float64 in file units, faces (F, 3) int64.

    ``parts`` counts the surfaces merged into it (Device Portal objects, scene nodes).
    """

    vertices: F64
    faces: NDArray[np.int64]
    parts: int = 1
    where: Locator = field(default_factory=lambda: Locator("vertex"))


@dataclass(frozen=True)
class RawHands:
    """Both hands in OpenXR order on the file's clock.

    t_ns (N,) int64; position (N, 2, 26, 3), orientation (N, 2, 26, 4, xyzw) float32, NaN
    where not valid; radius (N, 2, 26) float32 (file units); flags (N, 2, 26) uint8.
    """

    t_ns: I64
    position: F32
    orientation: F32
    radius: F32
    flags: NDArray[np.uint8]
    where: Locator = field(default_factory=lambda: Locator("frame"))


@dataclass(frozen=True)
class RawHead:
    """Head pose samples: t_ns (M,) int64, position (M, 3), orientation (M, 4) float64."""

    t_ns: I64
    position: F64
    orientation: F64
    where: Locator = field(default_factory=lambda: Locator("frame"))


@dataclass(frozen=True)
class EmbeddedSession:
    """A canonical hgcli session carried inside a file (an exported MCAP).

    ``manifest`` is its ``session.toml``; ``extra_files`` (relative path -> bytes) are the
    files that go with it unlisted (the ground truth). Ingest takes its seed, robot, joints
    and rates unless the user gives them, and keeps its tracks bit for bit when no unit or
    frame conversion is asked.
    """

    manifest: Manifest
    extra_files: dict[str, bytes] = field(default_factory=dict)


@dataclass(frozen=True)
class Recording:
    """Everything one file holds, in its own frame convention and units.

    ``units_m`` is metres per file unit; ``warnings`` are recoverable oddities found while
    reading; ``details`` are facts for the summary (format version, object count, ...).
    """

    source_frame: SourceFrame
    units_m: float = 1.0
    mesh: RawMesh | None = None
    hands: RawHands | None = None
    head: RawHead | None = None
    warnings: tuple[str, ...] = ()
    details: dict[str, object] = field(default_factory=dict)
    embedded: EmbeddedSession | None = None


@dataclass(frozen=True)
class ReadOptions:
    """What the user told ingest about a file; None means "as the file says"."""

    units_m: float | None = None
    source_frame: SourceFrame | None = None
    max_triangles: int = 10_000_000
    max_frames: int = 1_000_000
    max_json_depth: int = 64


def too_many(path: Path, what: str, count: int, limit: int, key: str) -> IngestError:
    """The error for an input beyond a configured bound ([ingest] ``key``)."""
    return fail(path, f"has {count:,} {what}, more than the limit of {limit:,}",
                hint=f"raise [ingest] {key} in a --config file if this machine has the "
                     "memory, or reduce the input")


def json_outline(data: bytes, chunk: int = 1 << 24) -> tuple[int, int]:
    """(deepest nesting, lists opened at depth 3) of JSON bytes, without decoding them.

    Depth 3 is where a capture ``{"frames": [[...], ...]}`` keeps its frames.

    A scan of the brackets in chunks (numpy, bounded memory): cheap next to ``json.loads``,
    so a capture too deep or with too many frames is refused before it costs gigabytes.
    Brackets inside strings count too; the captures this is for have numbers only."""
    depth = 0
    deepest = 0
    third = 0
    buf = np.frombuffer(data, np.uint8)
    for start in range(0, len(buf), chunk):
        c = buf[start:start + chunk]
        opens_list = c == 91
        step = (opens_list | (c == 123)).astype(np.int32) - ((c == 93) | (c == 125))
        level = np.cumsum(step, dtype=np.int32) + depth
        if len(level):
            deepest = max(deepest, int(level.max()))
            third += int(np.count_nonzero(opens_list & (level == 3)))
            depth = int(level[-1])
    return deepest, third


Sniffer = Callable[[bytes, Path], bool]
Reader = Callable[[Path, ReadOptions], Recording]


@dataclass(frozen=True)
class Importer:
    """One input format: its name, what it yields, how to recognise it and how to read it.

    ``sniff(head, path)`` looks at the first :data:`SNIFF_BYTES` bytes (and may use the
    suffix only to break ties); ``read(path, options)`` returns a :class:`Recording` or
    raises :class:`IngestError` naming the file, the problem and where.
    """

    name: str
    description: str
    provides: frozenset[Content]
    suffixes: tuple[str, ...]
    sniff: Sniffer
    read: Reader


def fail(path: Path, what: str, where: str | None = None, *,
         hint: str | None = None) -> IngestError:
    """The one-line error for a bad input file: ``"<file>: <what> (at <where>)"``."""
    at = f" at {where}" if where else ""
    return IngestError(f"{path}: {what}{at}", hint=hint)


def read_bytes(path: Path) -> bytes:
    """The whole file, or an IngestError saying why it cannot be read."""
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise fail(path, "no such file") from None
    except IsADirectoryError:
        raise fail(path, "is a folder, not a file") from None
    except OSError as err:
        raise fail(path, f"cannot be read ({err.strerror or err})") from None


def read_text(path: Path) -> str:
    """The file as UTF-8 text (a BOM is dropped), or an IngestError naming the bad byte."""
    data = read_bytes(path)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise fail(path, "is not UTF-8 text", f"byte {err.start}") from None


def untracked_hands(n: int) -> tuple[F32, F32, F32, NDArray[np.uint8]]:
    """Position, orientation, radius and flags arrays for ``n`` frames of untracked hands.

    As in ``HandTrack.empty``: positions and orientations NaN, radii 0, flags 0.
    """
    return (
        np.full((n, 2, 26, 3), np.nan, np.float32),
        np.full((n, 2, 26, 4), np.nan, np.float32),
        np.zeros((n, 2, 26), np.float32),
        np.zeros((n, 2, 26), np.uint8),
    )
