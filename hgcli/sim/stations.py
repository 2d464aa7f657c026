"""What both scan simulations share: where the headset scans from, and the floating specks.

The ray-cast visibility scan (:mod:`hgcli.sim.scan`) and the TSDF scan
(:mod:`hgcli.sim.tsdf_scan`) walk the same arc of head stations and scatter the same kind
of outlier triangles; they live here so neither scan module imports the other.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from hgcli.arrays import F64
from hgcli.sim.cell import OUTLIER, Cell
from hgcli.sim.config import SimulateConfig


def scan_viewpoints(cfg: SimulateConfig, cell: Cell) -> F64:
    """(V, 3) head positions along an arc around the robot's front, inside the walls."""
    b2w = cell.robot_base2world
    n = cfg.scan_viewpoints
    half = np.radians(cfg.scan_arc_deg) / 2.0
    ang = np.linspace(-half, half, n) if n > 1 else np.zeros(1)
    local = np.stack([cfg.scan_radius_m * np.cos(ang), cfg.scan_radius_m * np.sin(ang),
                      np.zeros(n)], axis=1)
    if cfg.walls:
        local[:, :2] = np.maximum(local[:, :2], -cfg.wall_distance_m + 0.3)
    world = local @ b2w[:3, :3].T + b2w[:3, 3]
    world[:, 2] = cfg.head_height_m
    # A viewpoint that landed inside the table or clutter moves up above it.
    d, _ = cell.analytic_sdf(world)
    world[d < 0.2, 2] += 0.6
    out: F64 = world
    return out


def floating_outliers(verts: F64, faces: NDArray[np.int64], count: int, size: float,
              rng: np.random.Generator) -> tuple[F64, NDArray[np.int64]]:
    """``count`` small triangles floating 5 to 30 cm off random surface points."""
    pick = rng.integers(0, len(faces), count)
    tri = verts[faces[pick]]
    cen = tri.mean(axis=1)
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-15)
    centre = cen + nrm * rng.uniform(0.05, 0.3, (count, 1))
    corners = centre[:, None, :] + rng.normal(0.0, size, (count, 3, 3))
    v = corners.reshape(-1, 3)
    f = np.arange(3 * count, dtype=np.int64).reshape(-1, 3)
    return v, f


def add_floating_outliers(verts: F64, faces: NDArray[np.int64], labels: NDArray[np.uint8],
                          fraction: float, spacing: float, rng: np.random.Generator
                          ) -> tuple[F64, NDArray[np.int64], NDArray[np.uint8]]:
    """The scan with ``fraction`` of its face count added as :func:`floating_outliers`
    (sized by the scan's ``spacing``, at least 2 cm), labelled OUTLIER."""
    count = round(fraction * len(faces))
    if count <= 0:
        return verts, faces, labels
    ov, of = floating_outliers(verts, faces, count, max(spacing, 0.02) / 2.0, rng)
    return (np.concatenate([verts, ov]), np.concatenate([faces, of + len(verts)]),
            np.concatenate([labels, np.full(count, OUTLIER, np.uint8)]))
