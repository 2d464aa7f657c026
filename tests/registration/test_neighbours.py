"""NearestTree against scipy's cKDTree, the reference it replaces in registration."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from hgcli.registration.neighbours import NearestTree


@pytest.mark.parametrize("bound", [np.inf, 0.05, 0.01])
def test_nearest_and_bounded_answers_are_cKDTrees(rng, bound: float) -> None:
    cloud = rng.uniform(-1, 1, (20_000, 3))
    queries = np.concatenate([rng.uniform(-1.2, 1.2, (5_000, 3)), cloud[:100]])
    dist, idx = NearestTree(cloud).query(queries, k=1, distance_upper_bound=bound)
    ref_dist, ref_idx = cKDTree(cloud).query(queries, k=1, distance_upper_bound=bound)
    np.testing.assert_array_equal(idx, ref_idx)  # n where nothing is within the bound
    np.testing.assert_allclose(dist, ref_dist, rtol=1e-12, atol=1e-15)
    assert np.isinf(dist).any() == np.isfinite(bound)  # some queries found nothing
    assert np.all(dist[-100:] == 0.0)  # a cloud point finds itself


def test_many_queries_against_a_small_cloud_skip_none_within_reach(rng) -> None:
    # the scene (many points) against the model (few): the cell pre-test must lose nothing
    cloud = rng.uniform(-0.3, 0.3, (2_000, 3))
    queries = rng.uniform(-1, 1, (40_000, 3))
    for bound in (0.02, 0.05, 0.3):
        dist, idx = NearestTree(cloud).query(queries, distance_upper_bound=bound)
        ref_dist, ref_idx = cKDTree(cloud).query(queries, distance_upper_bound=bound)
        np.testing.assert_array_equal(idx, ref_idx)
        np.testing.assert_allclose(dist, ref_dist, rtol=1e-12, atol=1e-15)
        assert 0 < np.isfinite(dist).sum() < len(queries)


def test_only_the_nearest_is_answered() -> None:
    with pytest.raises(ValueError, match="k=1"):
        NearestTree(np.zeros((3, 3))).query(np.zeros((1, 3)), k=2)
