"""The ``[register]`` config section: every step of registration, each optional.

All lengths are metres, angles degrees. The defaults are the measured best settings
(bench/register_table1.py, docs/benchmarks.md); the paper's own pipeline is reproduced by
``icp_method = "point_to_point"``, ``levels_m = [0.005]``, ``max_correspondence_m = 0.05``,
``yaw_starts_deg = [0]``, ``kernel = "none"`` (and ``mls = true``, the default here too).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from hgcli.errors import ConfigError

Method = Literal["seeded", "global", "auto"]
Density = Literal["big", "small"]
IcpMethod = Literal["point_to_plane", "gicp", "point_to_point"]
Backend = Literal["open3d", "small_gicp"]
Kernel = Literal["none", "tukey", "huber", "cauchy"]
MeshKind = Literal["visual", "collision"]
MlsOrder = Literal["plane", "quadric"]

#: The paper's two densities: samples drawn from one spatial mesh.
DENSITY_SAMPLES: dict[str, int] = {"big": 256_000, "small": 16_000}


@dataclass(frozen=True)
class RegisterConfig:
    """How ``hgcli register`` finds the robot base in the spatial mesh."""

    # what to do
    method: Method = "auto"
    # sampling the spatial mesh (the paper: big 256,000, small 16,000 samples per mesh)
    density: Density = "big"
    samples: int = 0  # explicit sample count; 0 means "from density"
    rng_seed: int = 0
    # the model cloud: the robot at the joints recorded at seed time
    model_kind: MeshKind = "visual"
    model_samples: int = 6000
    # down-facing faces stay in: where the scan has them (a coarse re-mesh closes the arm's
    # underside), a model without them is pulled down by 2 mm (small); where it has none,
    # the robust kernel and the visibility-aware fitness leave them out (docs/register.md)
    model_drop_down_facing: bool = False
    model_drop_hidden: bool = True
    # cleaning the scene
    crop: bool = True
    crop_radius_m: float = 0.0  # 0: the robot's extent at the seed joints + crop_margin_m
    crop_margin_m: float = 0.35
    voxel: bool = True
    voxel_size_m: float = 0.01
    outliers: bool = True
    outlier_neighbors: int = 12
    outlier_std_ratio: float = 2.5
    mls: bool = True  # measured: better pose and less time than PCA normals (benchmarks.md)
    mls_radius_m: float = 0.015
    mls_order: MlsOrder = "plane"
    mls_min_neighbors: int = 6
    normals_max_nn: int = 24
    remove_floor: bool = True
    floor_distance_m: float = 0.012
    # seeded registration: coarse-to-fine levels (voxel sizes) and multi-start over yaw
    icp_method: IcpMethod = "point_to_plane"
    icp_backend: Backend = "open3d"  # small_gicp has no robust kernels: kernel is ignored
    coarse_backend: Backend = "small_gicp"  # the first level's multi-start runs (many, cheap)
    kernel: Kernel = "tukey"
    kernel_scale: float = 1.0  # robust kernel width as a multiple of the level's gate
    levels_m: tuple[float, ...] = (0.04, 0.02, 0.01)
    max_correspondence_m: float = 0.0  # 0: 2.5 x each level's voxel size (first: 0.2 m)
    first_correspondence_m: float = 0.2
    max_iterations: int = 30
    # the 180 deg start is the flip check: a robot that looks alike turned round shows up in
    # the ambiguity instead of being missed
    yaw_starts_deg: tuple[float, ...] = (0.0, -40.0, 40.0, -80.0, 80.0, 180.0)
    keep_starts: int = 2
    keep_ratio: float = 0.9  # a start goes finer only with >= this share of the best fitness
    # global registration
    global_voxel_m: float = 0.025
    global_crop_margin_m: float = 1.0  # the crop grows by this much: the seed may be far off
    planes_max: int = 4
    plane_distance_m: float = 0.012
    plane_min_fraction: float = 0.08
    cluster_eps_m: float = 0.05
    cluster_min_points: int = 10
    global_yaw_steps: int = 8
    ransac_iterations: int = 60000
    ransac_hypotheses: int = 0  # FPFH + RANSAC runs per cluster (0: upright yaw grid only)
    ambiguity_ratio: float = 0.95
    distinct_translation_m: float = 0.05
    distinct_rotation_deg: float = 10.0
    # quality; the gates below were calibrated on the SDF scan model and are reported on
    # the held-out TSDF model (bench/register_table1.py)
    fitness_threshold_m: float = 0.02
    tight_threshold_m: float = 0.006
    coverage_radius_m: float = 0.03  # a model point is "seen" with a scene point this near
    min_coverage: float = 0.45
    min_visible_fitness: float = 0.85
    min_visible_tight_fitness: float = 0.3
    # the settled bias estimates how far the pose is from where the data put it, and the
    # model's uncertainty how far that may be from the truth: their sum is gated, and the
    # gates are not fitted but set halfway between a right pose (5 mm, 0.5 deg) and a
    # wrong one (10 mm, 1 deg)
    max_bias_m: float = 0.0075
    max_bias_deg: float = 0.75
    # a sparse (small, at most 32,000 samples) scan's fitness scatters more
    min_visible_fitness_small: float = 0.7
    min_visible_tight_fitness_small: float = 0.4
    max_bias_small_m: float = 0.0075
    max_bias_small_deg: float = 0.75
    mismatch_min_coverage: float = 0.5  # the robot is found: the model may be the problem
    # a sparse (small) scan's links scatter more with the right model: its own limits
    mismatch_spread_m: float = 0.05
    mismatch_spread_small_m: float = 0.08
    # the calibration's 0.65 (and 15 mm below) let a 4 cm offset model's pose 33 mm off
    # through on an sdf scan of 60,000 samples, between the calibrated densities
    mismatch_link_fitness: float = 0.7
    mismatch_link_fitness_small: float = 0.4
    # leaving one link out moves the pose this far: the model's links pull it apart
    mismatch_jackknife_m: float = 0.01
    mismatch_jackknife_small_m: float = 0.008
    mismatch_jackknife_deg: float = 1.0
    mismatch_jackknife_small_deg: float = 0.6
    max_link_spread_m: float = 0.008  # per-link offsets this far apart halve the confidence
    max_rms_m: float | None = None
    min_fitness: float | None = None

    @property
    def sample_count(self) -> int:
        """Points drawn from the spatial mesh."""
        return self.samples if self.samples > 0 else DENSITY_SAMPLES[self.density]

    def validate(self) -> None:
        """Reject values that make no sense, naming the key."""
        positive = {
            "voxel_size_m": self.voxel_size_m, "crop_margin_m": self.crop_margin_m,
            "mls_radius_m": self.mls_radius_m,
            "floor_distance_m": self.floor_distance_m, "kernel_scale": self.kernel_scale,
            "first_correspondence_m": self.first_correspondence_m,
            "global_voxel_m": self.global_voxel_m, "plane_distance_m": self.plane_distance_m,
            "cluster_eps_m": self.cluster_eps_m, "fitness_threshold_m": self.fitness_threshold_m,
            "tight_threshold_m": self.tight_threshold_m, "max_bias_m": self.max_bias_m,
            "max_bias_small_m": self.max_bias_small_m,
            "max_bias_small_deg": self.max_bias_small_deg,
            "max_link_spread_m": self.max_link_spread_m,
            "coverage_radius_m": self.coverage_radius_m, "max_bias_deg": self.max_bias_deg,
            "mismatch_spread_m": self.mismatch_spread_m,
            "mismatch_spread_small_m": self.mismatch_spread_small_m,
            "mismatch_jackknife_m": self.mismatch_jackknife_m,
            "mismatch_jackknife_small_m": self.mismatch_jackknife_small_m,
            "mismatch_jackknife_deg": self.mismatch_jackknife_deg,
            "mismatch_jackknife_small_deg": self.mismatch_jackknife_small_deg,
            "outlier_std_ratio": self.outlier_std_ratio,
        }
        for key, value in positive.items():
            if value <= 0:
                raise ConfigError(f"[register] {key} must be > 0, got {value}")
        for key, count in {"model_samples": self.model_samples,
                           "outlier_neighbors": self.outlier_neighbors,
                           "mls_min_neighbors": self.mls_min_neighbors,
                           "normals_max_nn": self.normals_max_nn,
                           "max_iterations": self.max_iterations,
                           "keep_starts": self.keep_starts,
                           "global_yaw_steps": self.global_yaw_steps,
                           "cluster_min_points": self.cluster_min_points}.items():
            if count < 1:
                raise ConfigError(f"[register] {key} must be at least 1, got {count}")
        if self.samples < 0 or self.crop_radius_m < 0 or self.max_correspondence_m < 0:
            raise ConfigError("[register] samples, crop_radius_m and max_correspondence_m "
                              "must be >= 0 (0 means automatic)")
        if not self.levels_m or any(v <= 0 for v in self.levels_m):
            raise ConfigError(f"[register] levels_m must be voxel sizes > 0, got "
                              f"{list(self.levels_m)}")
        if not self.yaw_starts_deg:
            raise ConfigError("[register] yaw_starts_deg needs at least one start (0)")
        if not 0 <= self.keep_ratio <= 1:
            raise ConfigError("[register] keep_ratio must be in [0, 1]")
        if not 0 < self.ambiguity_ratio <= 1:
            raise ConfigError("[register] ambiguity_ratio must be in (0, 1]")
        if not 0 <= self.plane_min_fraction < 1:
            raise ConfigError("[register] plane_min_fraction must be in [0, 1)")
        if self.max_rms_m is not None and self.max_rms_m <= 0:
            raise ConfigError("[register] max_rms_m must be > 0")
        for key, share in {"min_coverage": self.min_coverage,
                           "min_visible_fitness": self.min_visible_fitness,
                           "min_visible_tight_fitness": self.min_visible_tight_fitness,
                           "min_visible_fitness_small": self.min_visible_fitness_small,
                           "min_visible_tight_fitness_small":
                               self.min_visible_tight_fitness_small,
                           "mismatch_min_coverage": self.mismatch_min_coverage,
                           "mismatch_link_fitness": self.mismatch_link_fitness,
                           "mismatch_link_fitness_small":
                               self.mismatch_link_fitness_small}.items():
            if not 0 <= share <= 1:
                raise ConfigError(f"[register] {key} must be in [0, 1], got {share}")
        if self.min_fitness is not None and not 0 <= self.min_fitness <= 1:
            raise ConfigError("[register] min_fitness must be in [0, 1]")
