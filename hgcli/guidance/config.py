"""The ``[guide]`` configuration: how hands become joint targets and joint commands.

Every guidance section lives here (``[guide]`` and its ``ee``, ``scaling`` and
``collision`` tables), with the choices as ``Literal`` s, so the feature modules import
their settings from the bottom of the package and never the other way round.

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
from hgcli.robot.model import HAND_GUIDING_SPEED_M_S

ControlPoint = Literal["palm", "index_tip", "pinch"]
Engage = Literal["touch", "pinch"]
TwoHands = Literal["first", "average"]
Mode = Literal["joint", "ee", "auto"]
Orientation = Literal["hold", "follow"]
GestureHand = Literal["left", "right"]


# ---- the sections of guidance beyond the paper: [guide.ee], [guide.scaling], [guide.collision]
@dataclass(frozen=True)
class EeDragConfig:
    """Settings of end-effector drag (the ``[guide.ee]`` keys; SI units).

    ``orientation``: ``hold`` keeps the tool orientation it had when the hand engaged;
    ``follow`` turns it with the hand's rotation (times the gain).
    ``max_error_m`` / ``max_error_rad``: how far the target may run ahead of the tool; beyond
    that the grasp "slips" (the target is pulled back), so an unreachable target never
    winds up an offset that would jump when it becomes reachable again.
    ``orientation_speed_share``: the orientation task may move no point of any link faster
    than this share of the Cartesian speed the commands are planned for (given to
    :class:`~hgcli.guidance.ee_drag.EeDrag` as ``speed_budget_m_s``), on top of what the
    position task needs.
    """

    orientation: Orientation = "hold"
    damping_max: float = 0.05
    sigma_damping: float = 0.08
    cond_slowdown: float = 20.0
    cond_stop: float = 60.0
    characteristic_length: float = 0.5
    iterations: int = 1
    max_error_m: float = 0.05
    max_error_rad: float = 0.3
    nullspace_gain: float = 0.5
    limit_margin_rad: float = 0.01
    orientation_speed_share: float = 0.8

    def validate(self) -> None:
        positive = {"damping_max": self.damping_max, "sigma_damping": self.sigma_damping,
                    "characteristic_length": self.characteristic_length,
                    "max_error_m": self.max_error_m, "max_error_rad": self.max_error_rad}
        for key, value in positive.items():
            if not value > 0:
                raise ConfigError(f"[guide] ee.{key} must be positive, got {value}")
        if not 1.0 <= self.cond_slowdown < self.cond_stop:
            raise ConfigError("[guide] ee.cond_slowdown must be at least 1 and below "
                              f"ee.cond_stop, got {self.cond_slowdown} and {self.cond_stop}")
        if self.iterations < 1:
            raise ConfigError(f"[guide] ee.iterations must be at least 1, got {self.iterations}")
        if not 0.0 <= self.orientation_speed_share <= 1.0:
            raise ConfigError("[guide] ee.orientation_speed_share must be in [0, 1], got "
                              f"{self.orientation_speed_share}")
        if self.nullspace_gain < 0 or self.limit_margin_rad < 0:
            raise ConfigError("[guide] ee.nullspace_gain and ee.limit_margin_rad must not be "
                              "negative")


@dataclass(frozen=True)
class ScalingConfig:
    """The ``[guide.scaling]`` keys. ``schedule``: ((t_s, gain), ...) in time order."""

    gesture: bool = False
    hand: GestureHand = "left"
    pinch_min_m: float = 0.015
    pinch_max_m: float = 0.12
    gain_min: float = 0.2
    gain_max: float = 2.0
    smoothing_s: float = 0.15
    hysteresis: float = 0.05
    schedule: tuple[tuple[float, float], ...] = ()

    def validate(self) -> None:
        if not 0.0 < self.pinch_min_m < self.pinch_max_m:
            raise ConfigError("[guide] scaling.pinch_min_m must be positive and below "
                              f"scaling.pinch_max_m, got {self.pinch_min_m} and "
                              f"{self.pinch_max_m}")
        if not 0.0 < self.gain_min <= self.gain_max <= 10.0:
            raise ConfigError("[guide] scaling.gain_min and gain_max must satisfy "
                              f"0 < gain_min <= gain_max <= 10, got {self.gain_min} and "
                              f"{self.gain_max}")
        if self.smoothing_s < 0 or not 0.0 <= self.hysteresis < 1.0:
            raise ConfigError("[guide] scaling.smoothing_s must not be negative and "
                              "scaling.hysteresis must be in [0, 1)")
        last = -math.inf
        for i, (t, g) in enumerate(self.schedule):
            if not (math.isfinite(t) and math.isfinite(g)) or not 0.0 <= g <= 10.0:
                raise ConfigError(f"[guide] scaling.schedule[{i}]: expected [seconds, gain] "
                                  f"with a gain from 0 to 10, got [{t}, {g}]")
            if t <= last:
                raise ConfigError(f"[guide] scaling.schedule[{i}]: times must increase "
                                  f"(got {t} s after {last} s)")
            last = t

    @property
    def active(self) -> bool:
        return self.gesture or bool(self.schedule)


@dataclass(frozen=True)
class CollisionConfig:
    """The ``[guide.collision]`` keys (metres); off unless ``enabled`` (``--collision``).

    ``margin_m``: the closest a link may come to the cell or another link;
    ``slowdown_m``: the band above the margin in which motion is slowed;
    ``robot_clearance_m``: mesh within this distance of the robot at the seed pose is the
    robot itself (with the cables on it); ``tool_clearance_m``: mesh within this distance
    of the tip at the seed pose is a tool the URDF lacks (a torch, a gripper) and is
    removed too (better: put the tool in the URDF);
    ``fragment_area_m2``: pieces of the mesh connected to nothing else and with less
    surface than this are the headset's floating noise, not obstacles, and are removed
    (0 keeps them; see :func:`~hgcli.guidance.collision.floating_fragments`);
    ``env_spacing_m``: sampling step of the spatial mesh;
    ``sphere_spacing_m``: spacing of the small spheres that cover each link's surface;
    ``field_spacing_m``: voxel size of the distance fields;
    ``env_from_segment``: links on chain segments below this are not checked against the
    environment (default 2: the base and the first link, the KR 5's turntable, which only
    turns in place above its own footprint).
    """

    enabled: bool = False
    margin_m: float = 0.05
    slowdown_m: float = 0.10
    robot_clearance_m: float = 0.12
    tool_clearance_m: float = 0.25
    fragment_area_m2: float = 0.01
    env_spacing_m: float = 0.02
    sphere_spacing_m: float = 0.03
    field_spacing_m: float = 0.02
    self_collision: bool = True
    env_from_segment: int = 2
    bisection_steps: int = 6

    def validate(self) -> None:
        for key in ("tool_clearance_m", "fragment_area_m2"):
            if getattr(self, key) < 0:
                raise ConfigError(f"[guide] collision.{key} must not be negative")
        for key in ("margin_m", "slowdown_m", "robot_clearance_m", "env_spacing_m",
                    "sphere_spacing_m", "field_spacing_m"):
            value = getattr(self, key)
            if not value > 0:
                raise ConfigError(f"[guide] collision.{key} must be positive, got {value}")
        if self.bisection_steps < 1:
            raise ConfigError("[guide] collision.bisection_steps must be at least 1")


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
    unsafe_speed: bool = False             # allow a limit above 0.25 m/s (loudly reported)
    speed_margin: float = 0.9              # plan for this share of the Cartesian limit
    lead_bound_m: float = 0.02             # m; how far the target may lead the commanded
    #                                        robot at the grasped point (the grasp slides on)
    velocity_scale: float = 1.0            # share of the robot's joint speed limits used
    acceleration_scale: float = 1.0        # share of the robot's acceleration limits used
    jerk_scale: float = 1.0                # share of the robot's jerk limits used
    # ---- guidance beyond the paper (docs/realtime.md) --------------------------------------
    mode: Mode = "joint"                   # joint; ee: always end-effector drag; auto: on tool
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
        if self.cartesian_speed_limit_m_s > HAND_GUIDING_SPEED_M_S and not self.unsafe_speed:
            raise ConfigError(
                f"[guide] cartesian_speed_limit_m_s: {self.cartesian_speed_limit_m_s:g} m/s is "
                f"above the {HAND_GUIDING_SPEED_M_S:g} m/s hand-guiding limit",
                hint="lower it; raising it needs 'hgcli guide --unsafe-speed', which is "
                     "recorded in the trajectory and refused by export unless --force")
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
