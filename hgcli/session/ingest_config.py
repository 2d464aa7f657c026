"""The ``[ingest]`` configuration section (docs/ingest.md lists every key)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from hgcli.errors import ConfigError

Units = Literal["", "m", "cm", "mm"]
UpAxis = Literal["", "y", "z"]
FrameName = Literal["", "rep103", "yup_rh", "unity"]
METRES_PER_UNIT = {"m": 1.0, "cm": 0.01, "mm": 0.001}


@dataclass(frozen=True)
class IngestConfig:
    """How ``hgcli ingest`` reads and checks recordings.

    ``seed`` is x, y, z (m, world) and yaw (degrees about world z) of the seed hologram;
    ``seed_file`` a TOML/JSON pose file instead. ``joints_at_seed`` are the robot's joint
    values at seed time (rad, m; degrees for revolute joints with ``joints_in_degrees``).
    ``format``, ``units``, ``up_axis`` and ``source_frame`` override what the files say
    ("" = as detected). Recoverable oddities up to ``max_duplicate_share`` of duplicate
    time stamps are dropped and reported; dropouts longer than ``long_dropout_s`` are
    reported as warnings; a pause between two samples longer than ``max_gap_s``, or a time
    stamp beyond ±2**62 ns, is refused.
    """

    robot: str = "kr5_arc"
    package_paths: tuple[str, ...] = ()
    joints_at_seed: tuple[float, ...] = ()
    joints_in_degrees: bool = False
    seed: tuple[float, ...] = ()
    seed_file: str = ""
    format: str = ""
    units: Units = ""
    up_axis: UpAxis = ""
    source_frame: FrameName = ""
    max_coordinate_m: float = 100.0
    max_duplicate_share: float = 0.01
    long_dropout_s: float = 0.5
    # A recording that stops for longer than this and goes on is refused: guiding through
    # the pause would command hours of standstill (and an absurd stamp is such a pause).
    max_gap_s: float = 5.0
    name: str = ""
    # Bounds on what one input may cost, checked before the memory is spent (defaults
    # keep the worst input well inside a 24 GB machine).
    max_file_mb: float = 2048.0        # any input file
    max_triangles: int = 10_000_000    # a spatial mesh (HoloLens 2 scans: well under 1 M)
    max_frames: int = 1_000_000        # hand or head frames of one recording (3 h at 90 Hz)
    max_json_depth: int = 64           # nesting of a JSON capture

    def validate(self) -> None:
        for key in ("max_file_mb", "max_triangles", "max_frames", "max_json_depth",
                    "max_gap_s"):
            if not getattr(self, key) > 0:
                raise ConfigError(f"[ingest] {key} must be positive")
        if self.seed and len(self.seed) != 4:
            raise ConfigError(f"[ingest] seed takes 4 values x, y, z, yaw_deg, got "
                              f"{len(self.seed)}")
        if self.seed and self.seed_file:
            raise ConfigError("[ingest] give seed or seed_file, not both")
        if not all(math.isfinite(v) for v in (*self.seed, *self.joints_at_seed)):
            raise ConfigError("[ingest] seed and joints_at_seed must be finite numbers")
        if not self.max_coordinate_m > 0:
            raise ConfigError("[ingest] max_coordinate_m must be positive")
        if not 0.0 <= self.max_duplicate_share <= 1.0:
            raise ConfigError("[ingest] max_duplicate_share must be between 0 and 1")
        if not self.long_dropout_s > 0:
            raise ConfigError("[ingest] long_dropout_s must be positive")
