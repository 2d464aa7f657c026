"""The ``[guide]`` configuration: how hands become joint targets and joint commands.

Units are SI unless a name says otherwise (``_hz``, ``_s``). Every field can be set in the
``[guide]`` table of a config file; the CLI overrides a few (``--gain``, ``--control-point``,
``--engage``, ``--rate``). :meth:`GuideConfig.validate` rejects non-finite and
out-of-range values with one line naming the key.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Literal

from hgcli.errors import ConfigError
from hgcli.guidance.collision import CollisionConfig
from hgcli.guidance.ee_drag import EeDragConfig
from hgcli.guidance.scaling import ScalingConfig

ControlPoint = Literal["palm", "index_tip", "pinch"]
Engage = Literal["touch", "pinch"]
TwoHands = Literal["first", "average"]
Mode = Literal["joint", "ee", "auto"]


@dataclass(frozen=True)
class GuideConfig:
    """Parameters of ``hgcli guide`` (docs/guide.md explains each step).

    Hand → control point → glitch gate → One Euro filter → dead band → zones and
    engagement → the joint decomposition (``gain`` times the hand's displacement) → raw
    targets → ruckig at ``rate_hz`` with the robot's limits and the Cartesian speed limit.
    """

    # ---- which point of the hand, and when it holds a link --------------------------------
    control_point: ControlPoint = "palm"   # palm, index_tip, or pinch (thumb/index tips' mean)
    engage: Engage = "touch"               # touch: inside a zone; pinch: inside and pinching
    pinch_on_m: float = 0.02               # m; thumb–index tip distance that starts a pinch
    pinch_off_m: float = 0.035             # m; distance that ends it (hysteresis)
    zone_margin_m: float = 0.04            # m; link hulls are inflated by this to make zones
    release_margin_m: float = 0.03         # m; extra margin an engaged hand may drift out
    two_hands: TwoHands = "first"          # both hands on one link: first engaged, or average
    engage_speed_m_s: float = 0.1          # m/s; a hand engages once it moves slower than this
    release_speed_m_s: float = 0.3         # m/s; a hand moving faster lets go
    # ---- sensitivity ------------------------------------------------------------------------
    gain: float = 1.0                      # robot motion per hand motion
    dead_band_m: float = 0.001             # m; hand motion smaller than this is tremor
    filter_min_cutoff_hz: float = 1.0      # One Euro: cutoff at rest (Hz)
    filter_beta: float = 40.0              # One Euro: cutoff increase per m/s of hand speed
    filter_d_cutoff_hz: float = 1.0        # One Euro: cutoff of the speed estimate (Hz)
    # ---- the decomposition --------------------------------------------------------------
    passes: int = 4                        # sweeps down the chain per frame (the paper: 1)
    # ---- tracking faults ----------------------------------------------------------------
    glitch_speed_m_s: float = 3.0          # m/s; faster hand motion between frames is a glitch
    watchdog_s: float = 0.1                # s; no valid engaged hand this long: controlled stop
    resume: bool = True                    # a hand lost holding a link takes it back (at any
    #                                        speed) if it returns near it within watchdog_s
    # ---- the controller -----------------------------------------------------------------
    rate_hz: float = 250.0                 # Hz; controller rate (KUKA RSI 4 ms; 83.33 = 12 ms)
    cartesian_speed_limit_m_s: float = 0.25  # m/s; on the tool and every point of every link
    speed_margin: float = 0.9              # plan for this share of the Cartesian limit
    lead_bound_m: float = 0.02             # m; how far the target may lead the commanded
    #                                        robot at the grasped point (the grasp slides on)
    velocity_scale: float = 1.0            # share of the robot's joint speed limits used
    acceleration_scale: float = 1.0        # share of the robot's acceleration limits used
    jerk_scale: float = 1.0                # share of the robot's jerk limits used
    # ---- hooks for guidance beyond the paper (issue 7) ------------------------------------
    mode: Mode = "joint"                   # joint; ee: always end-effector drag; auto: on tool
    # ---- guidance beyond the paper (issue 7; docs/realtime.md) ----------------------------
    ee: EeDragConfig = field(default_factory=EeDragConfig)              # [guide.ee]
    scaling: ScalingConfig = field(default_factory=ScalingConfig)       # [guide.scaling]
    collision: CollisionConfig = field(default_factory=CollisionConfig)  # [guide.collision]

    def validate(self) -> None:
        """Raise ConfigError naming the first value that is not finite or out of range."""
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, float) and not math.isfinite(value):
                raise ConfigError(f"[guide] {f.name}: expected a finite number, got {value!r}")
        positive = ("pinch_on_m", "pinch_off_m", "engage_speed_m_s", "release_speed_m_s",
                    "glitch_speed_m_s", "watchdog_s", "rate_hz", "cartesian_speed_limit_m_s",
                    "lead_bound_m",
                    "filter_min_cutoff_hz", "filter_d_cutoff_hz")
        for name in positive:
            if not getattr(self, name) > 0.0:
                raise ConfigError(f"[guide] {name}: must be greater than 0, "
                                  f"got {getattr(self, name)!r}")
        non_negative = ("zone_margin_m", "release_margin_m", "dead_band_m", "filter_beta")
        for name in non_negative:
            if getattr(self, name) < 0.0:
                raise ConfigError(f"[guide] {name}: must be 0 or more, "
                                  f"got {getattr(self, name)!r}")
        if not 0.0 <= self.gain <= 10.0:
            raise ConfigError(f"[guide] gain: must be between 0 and 10, got {self.gain!r}")
        if self.pinch_off_m < self.pinch_on_m:
            raise ConfigError(f"[guide] pinch_off_m ({self.pinch_off_m}) must not be smaller "
                              f"than pinch_on_m ({self.pinch_on_m}): the hysteresis needs it")
        if not 1 <= self.passes <= 50:
            raise ConfigError(f"[guide] passes: must be 1 to 50, got {self.passes!r}")
        if not 10.0 <= self.rate_hz <= 2000.0:
            raise ConfigError(f"[guide] rate_hz: must be 10 to 2000 Hz, got {self.rate_hz!r}")
        for name in ("speed_margin", "velocity_scale", "acceleration_scale", "jerk_scale"):
            if not 0.0 < getattr(self, name) <= 1.0:
                raise ConfigError(f"[guide] {name}: must be in (0, 1], "
                                  f"got {getattr(self, name)!r}")
        self.ee.validate()
        self.scaling.validate()
        self.collision.validate()

    @property
    def cycle_ns(self) -> int:
        """The controller cycle in ns, snapped to 0.1 ms (83.33 Hz gives exactly 12 ms)."""
        return round(1e9 / self.rate_hz / 1e5) * 100_000
