"""Perturbed robot models have the surface deviation they claim (measured with trimesh)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hgcli.robot import RobotModel
from hgcli.robot.meshes import link_meshes
from hgcli.sim.perturb import Perturbation, perturbed_robot


def _trimesh_deviation(a: dict[str, Any], b: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """Symmetric per-link distances and area weights, by trimesh's closest points."""
    import trimesh

    dists, weights = [], []
    for name, mesh in a.items():
        for x, y in ((mesh, b[name]), (b[name], mesh)):
            pts, _ = trimesh.sample.sample_surface(x, 1500, seed=7)
            _, d, _ = trimesh.proximity.closest_point(y, pts)
            dists.append(d)
            weights.append(np.full(len(d), x.area / len(d)))
    return np.concatenate(dists), np.concatenate(weights)


def _weighted_pct(d: np.ndarray, w: np.ndarray, p: float) -> float:
    order = np.argsort(d)
    cdf = np.cumsum(w[order]) / w.sum()
    return float(d[order[min(int(np.searchsorted(cdf, p / 100)), len(d) - 1)]])


@pytest.mark.parametrize(("kind", "amount"), [("offset", 0.02), ("scale", 0.03), ("hull", 0.0),
                                              ("simplify", 0.05), ("missing", 0.2),
                                              ("extra", 0.08)])
def test_perturbed_model_has_the_deviation_it_claims(kr5: RobotModel, tmp_path: Path,
                                                     kind: Perturbation, amount: float) -> None:
    model = perturbed_robot(kr5, kind, amount, tmp_path, seed=3)
    assert model.urdf.is_file()
    assert model.robot.joint_names == kr5.joint_names
    d, w = _trimesh_deviation(link_meshes(kr5, "visual"), link_meshes(model.robot, "visual"))
    for key, p in (("median_m", 50), ("p90_m", 90)):
        measured = _weighted_pct(d, w, p)
        assert abs(measured - model.deviation[key]) < 0.001 + 0.1 * measured, key
    if kind == "offset":
        # a rigid shift moves no point farther than the shift, and some by nearly all of it
        assert d.max() <= amount + 1e-6
        assert np.quantile(d, 0.99) > 0.7 * amount
    elif kind == "extra":
        # the box's far side stands at least its edge off the arm, and it adds surface
        assert d.max() > 0.8 * amount
        assert model.robot is not kr5
    elif kind == "hull":
        assert model.deviation["p90_m"] > 0.005
    assert model.deviation["median_m"] <= model.deviation["p90_m"] <= model.deviation["p99_m"]


def test_offsets_grow_the_deviation(kr5: RobotModel, tmp_path: Path) -> None:
    p90 = [perturbed_robot(kr5, "offset", a, tmp_path, seed=1).deviation["p90_m"]
           for a in (0.0, 0.01, 0.03)]
    assert p90[0] < 1e-4 < p90[1] < p90[2] <= 0.03
