"""The ``[simulate]`` configuration: every knob of a synthetic cell, scan and recording.

Units are SI unless a name says otherwise (``_deg``, ``_ms``, ``_hz``, ``_per_min``). A
value of 0 (or an empty string / tuple) for a field marked "auto" means "use the preset or
the scenario's own value". The CLI (``hgcli simulate --help``) exposes every field as
``--field-name``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from hgcli.errors import ConfigError

Density = Literal["big", "small", "custom"]
ControlPoint = Literal["palm", "index_tip", "pinch"]
Approach = Literal["side", "push"]
#: How the spatial mesh is made: the union SDF re-meshed (``sdf``), or depth frames fused
#: in a TSDF volume as HoloLens spatial mapping does (``tsdf``, hgcli/sim/tsdf_scan.py).
ScanModel = Literal["sdf", "tsdf"]

#: The paper's two spatial-mesh densities: (triangles per m³, samples per mesh).
DENSITY_PRESETS: dict[str, tuple[float, int]] = {
    "big": (1_240_000.0, 256_000),
    "small": (1_000.0, 16_000),
}

SCENARIOS = ("push-a1", "push-a3-forearm", "drag-tool", "two-hands", "dropouts", "stress",
             "fast-push", "release-while-moving")


@dataclass(frozen=True)
class SimulateConfig:
    """Parameters of ``hgcli simulate`` (units in the comments)."""

    # ---- what happens -----------------------------------------------------------------
    robot: str = "kr5_arc"            # built-in robot name or URDF path
    scenario: str = "push-a1"         # built-in scenario (see SCENARIOS)
    script: str = ""                  # path of a TOML gesture script; overrides scenario
    duration_s: float = 0.0           # s; total length of the recording (0 = scenario's own)
    seed_rng: int = 0                 # seed of every random draw: same seed, same bytes
    # ---- the cell -----------------------------------------------------------------------
    base_pose: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)  # x m, y m, z m, yaw deg
    joints_deg: tuple[float, ...] = ()  # deg (m for prismatic); joint state at seed time (auto)
    seed_error: tuple[float, float] = (0.05, 10.0)  # m, deg: seed hologram offset and yaw error
    table: bool = True                # a table beside the robot
    table_distance_m: float = 0.30    # m; gap between the robot and the table's near edge
    table_size: tuple[float, float, float] = (1.2, 0.7, 0.75)  # m; length, depth, height
    walls: bool = True                # two walls (behind and to the right of the robot)
    wall_distance_m: float = 1.6      # m; from the robot base to each wall
    clutter: int = 3                  # count of boxes on the floor and the table
    tool: bool = True                 # a welding torch on the flange the model lacks
    cables: bool = True               # a cable bundle along the arm the model lacks
    # ---- the spatial mesh ---------------------------------------------------------------
    scan_model: ScanModel = "sdf"     # 'sdf' re-mesh or 'tsdf' fused depth frames
    tsdf_voxel_m: float = 0.01        # m; TSDF voxel of the 'tsdf' scan model
    density: Density = "small"        # paper preset 'big' / 'small', or 'custom'
    triangles_per_m3: float = 0.0     # triangles per m³ (HoloLens level of detail; auto)
    samples: int = 0                  # points per mesh for registration (auto: preset)
    voxel_m: float = 0.0              # m; re-meshing grid spacing (auto: from density)
    min_voxel_m: float = 0.01         # m; finest grid the headset resolves (clamps 'big')
    region_margin_m: float = 0.6      # m; meshed space beyond the robot's reach and table
    vertex_noise_m: float = 0.004     # m; standard deviation of vertex noise, per axis
    outlier_fraction: float = 0.01    # share of triangles added as floating outliers
    occlusion: bool = True            # holes where no scan viewpoint saw the surface
    scan_viewpoints: int = 12         # count of head positions the cell was scanned from
    scan_radius_m: float = 2.0        # m; distance of the scan path from the robot base
    scan_arc_deg: float = 220.0       # deg; arc of the scan path around the robot's front
    head_height_m: float = 1.65       # m; height of the headset above the floor
    depth_range_m: float = 3.5        # m; farthest surface the depth camera meshes
    # ---- the hands ----------------------------------------------------------------------
    hand_rate_hz: float = 30.0        # Hz; hand and head tracking rate (30 or 60)
    hands: int = 0                    # 1 or 2 tracked hands (auto: scenario's own)
    control_point: ControlPoint = "palm"  # hand point placed on the grasped surface
    pinch: bool = False               # pinch (thumb and index tips together) while in contact
    grasp_offset_m: float = 0.02      # m; control point's distance off the link surface
    zone_clearance_m: float = 0.07    # m; grasp this far outside hulls of links farther out
    approach: Approach = "side"       # side: surface across the motion; push: palm against it
    hand_noise_m: float = 0.005       # m; slow tracking error (drift), per axis std
    hand_jitter_m: float = 0.002      # m; frame-to-frame jitter, per axis std
    hand_noise_tau_s: float = 0.8     # s; correlation time of the slow error
    latency_ms: float = 40.0          # ms; recorded hand lags the true hand by this much
    time_jitter_ms: float = 0.0       # ms; frame time stamps move by up to ± this much
    dropout_rate_per_min: float = 2.0  # short dropouts per minute, far from the robot
    dropout_short_s: tuple[float, float] = (0.05, 0.25)  # s; range of short dropouts
    long_dropout_rate_per_min: float = 0.3  # long dropouts per minute
    dropout_long_s: tuple[float, float] = (0.5, 2.0)  # s; range of long dropouts
    near_robot_factor: float = 3.0    # dropout rate factor while a hand touches the robot
    dark_surface_factor: float = 3.0  # further factor on dark links (base, flange, tool)
    glitch_rate_per_min: float = 1.0  # frames per minute where a hand jumps
    glitch_size_m: float = 0.15       # m; typical size of a glitch jump
    invalid_joint_fraction: float = 0.002  # share of joints flagged invalid in tracked frames

    def validate(self) -> None:
        """Raise ConfigError naming the first value out of range."""
        checks: list[tuple[bool, str]] = [
            (self.scenario in SCENARIOS or bool(self.script),
             f"scenario {self.scenario!r} is not one of {', '.join(SCENARIOS)}"),
            (self.duration_s >= 0, "duration_s must be >= 0"),
            (self.hand_rate_hz in (30.0, 60.0) or 1.0 <= self.hand_rate_hz <= 240.0,
             "hand_rate_hz must be between 1 and 240 Hz"),
            (self.hands in (0, 1, 2), "hands must be 1 or 2 (0 = scenario's own)"),
            (self.seed_error[0] >= 0 and self.seed_error[1] >= 0,
             "seed_error must be >= 0 (metres, degrees)"),
            (self.table_distance_m >= 0, "table_distance_m must be >= 0"),
            (all(v > 0 for v in self.table_size), "table_size must be positive"),
            (self.clutter >= 0, "clutter must be >= 0"),
            (self.triangles_per_m3 >= 0, "triangles_per_m3 must be >= 0"),
            (self.samples >= 0, "samples must be >= 0"),
            (self.voxel_m == 0 or 0.002 <= self.voxel_m <= 0.2,
             "voxel_m must be between 0.002 and 0.2 m (or 0 for auto)"),
            (self.scan_model in ("sdf", "tsdf"), "scan_model must be 'sdf' or 'tsdf'"),
            (0.005 <= self.tsdf_voxel_m <= 0.05, "tsdf_voxel_m must be between 0.005 and 0.05 m"),
            (0.002 <= self.min_voxel_m <= 0.2, "min_voxel_m must be between 0.002 and 0.2 m"),
            (self.vertex_noise_m >= 0, "vertex_noise_m must be >= 0"),
            (0 <= self.outlier_fraction <= 0.5, "outlier_fraction must be within 0 … 0.5"),
            (self.scan_viewpoints >= 1, "scan_viewpoints must be >= 1"),
            (self.scan_radius_m > 0.5, "scan_radius_m must be > 0.5 m"),
            (0 < self.scan_arc_deg <= 360, "scan_arc_deg must be within 0 … 360"),
            (self.head_height_m > 0.5, "head_height_m must be > 0.5 m"),
            (self.depth_range_m > 0.5, "depth_range_m must be > 0.5 m"),
            (self.region_margin_m >= 0.1, "region_margin_m must be >= 0.1 m"),
            (self.grasp_offset_m >= 0, "grasp_offset_m must be >= 0"),
            (self.zone_clearance_m >= 0, "zone_clearance_m must be >= 0"),
            (self.hand_noise_m >= 0 and self.hand_jitter_m >= 0, "hand noise must be >= 0"),
            (self.hand_noise_tau_s > 0, "hand_noise_tau_s must be > 0"),
            (self.latency_ms >= 0, "latency_ms must be >= 0"),
            (0 <= self.time_jitter_ms < 450.0 / max(self.hand_rate_hz, 1e-9),
             "time_jitter_ms must be >= 0 and under 45 % of a frame period"),
            (self.dropout_rate_per_min >= 0 and self.long_dropout_rate_per_min >= 0,
             "dropout rates must be >= 0"),
            (0 < self.dropout_short_s[0] <= self.dropout_short_s[1],
             "dropout_short_s must be (min, max) with 0 < min <= max"),
            (0 < self.dropout_long_s[0] <= self.dropout_long_s[1],
             "dropout_long_s must be (min, max) with 0 < min <= max"),
            (self.near_robot_factor >= 0 and self.dark_surface_factor >= 0,
             "dropout factors must be >= 0"),
            (self.glitch_rate_per_min >= 0 and self.glitch_size_m >= 0,
             "glitch settings must be >= 0"),
            (0 <= self.invalid_joint_fraction < 0.5, "invalid_joint_fraction must be in 0 … 0.5"),
        ]
        for ok, message in checks:
            if not ok:
                raise ConfigError(f"simulate config: {message}")
        if self.density == "custom" and self.triangles_per_m3 == 0 and self.voxel_m == 0:
            raise ConfigError("simulate config: density 'custom' needs triangles_per_m3 or voxel_m")

    # ---- derived values -----------------------------------------------------------------
    @property
    def effective_triangles_per_m3(self) -> float:
        """Requested triangle density: the explicit value, else the preset's."""
        if self.triangles_per_m3 > 0:
            return self.triangles_per_m3
        return DENSITY_PRESETS.get(self.density, DENSITY_PRESETS["small"])[0]

    @property
    def effective_samples(self) -> int:
        """Points per mesh for registration: the explicit value, else the preset's."""
        if self.samples > 0:
            return self.samples
        return DENSITY_PRESETS.get(self.density, DENSITY_PRESETS["small"])[1]

    @property
    def effective_voxel_m(self) -> float:
        """Grid spacing (m) of the re-meshing.

        HoloLens' ``TrianglesPerCubicMeter`` asks for a triangle density; we read it as the
        triangles spent on a 1 m cube of space that a surface of about 1 m² crosses, so one
        triangle covers 1/ρ m². Marching cubes makes about two triangles per grid face that
        a surface crosses, hence h = sqrt(2/ρ): 4.5 cm for 'small'. 'big' (1.3 mm) is finer
        than a headset's depth camera resolves and than a grid of the cell can hold, so
        it is clamped at ``min_voxel_m`` (1 cm by default). docs/simulate.md explains this.
        """
        if self.voxel_m > 0:
            return self.voxel_m
        return max(self.min_voxel_m, math.sqrt(2.0 / self.effective_triangles_per_m3))
