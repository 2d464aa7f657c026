"""The ``[export]`` and ``[replay]`` configuration sections."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from hgcli.errors import ConfigError


def _check_positive(section: str, obj: object, names: tuple[str, ...]) -> None:
    for f in fields(obj):  # type: ignore[arg-type]
        value = getattr(obj, f.name)
        if isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(f"[{section}] {f.name}: expected a finite number, got {value!r}")
    for name in names:
        if not getattr(obj, name) > 0:
            raise ConfigError(f"[{section}] {name}: must be greater than 0, "
                              f"got {getattr(obj, name)!r}")


@dataclass(frozen=True)
class ExportConfig:
    """How a trajectory becomes bag topics (docs/outputs.md).

    Commands go out as JointTrajectory messages every ``command_chunk_s`` holding the next
    ``command_horizon_s``, stamped 0 so a JointTrajectoryController starts each as it
    arrives (``commands_on_receipt``; false: stamped with the recording's time); /tf is
    published at ``tf_rate_hz`` (joint states and forward
    commands always at the controller rate). The safety check allows a relative excess of
    ``limit_tolerance`` over the robot's limits (float rounding), no more.
    """

    command_chunk_s: float = 0.1
    command_horizon_s: float = 0.2
    commands_on_receipt: bool = True
    tf_rate_hz: float = 50.0
    hands: bool = True
    clouds: bool = True
    limit_tolerance: float = 1e-6

    def validate(self) -> None:
        _check_positive("export", self, ("command_chunk_s", "command_horizon_s",
                                         "tf_rate_hz"))
        if self.command_horizon_s < self.command_chunk_s:
            raise ConfigError("[export] command_horizon_s: must be at least command_chunk_s")
        if not 0.0 <= self.limit_tolerance <= 0.01:
            raise ConfigError("[export] limit_tolerance: must be between 0 and 0.01, got "
                              f"{self.limit_tolerance!r}")


@dataclass(frozen=True)
class ReplayConfig:
    """What goes into the rerun recording (docs/outputs.md).

    The robot and the zones are animated at most at ``robot_rate_hz`` (a viewer needs no
    more; joint plots keep the controller rate); residuals are drawn for at most
    ``max_residual_points`` scene points within ``crop_radius_m`` of the robot base.
    """

    robot_rate_hz: float = 60.0
    max_residual_points: int = 50_000
    crop_radius_m: float = 1.6
    mesh: bool = True
    hands: bool = True

    def validate(self) -> None:
        _check_positive("replay", self, ("robot_rate_hz", "max_residual_points",
                                         "crop_radius_m"))
