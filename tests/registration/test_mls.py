"""MLS resampling reduces noise on surfaces whose true shape is known."""

from __future__ import annotations

import numpy as np
import pytest

from hgcli.registration.mls import mls_resample
from hgcli.registration.sampling import Cloud


def _sphere(rng: np.random.Generator, n: int, r: float, noise: float) -> np.ndarray:
    u = rng.normal(size=(n, 3))
    return u / np.linalg.norm(u, axis=1, keepdims=True) * r + rng.normal(0, noise, (n, 3))


@pytest.mark.parametrize("order", ["plane", "quadric"])
def test_mls_reduces_noise_on_a_sphere(rng, order) -> None:
    pts = _sphere(rng, 30_000, 0.3, 0.004)
    out = mls_resample(Cloud(pts), 0.03, order=order)
    before = np.sqrt(np.mean((np.linalg.norm(pts, axis=1) - 0.3) ** 2))
    after = np.sqrt(np.mean((np.linalg.norm(out.points, axis=1) - 0.3) ** 2))
    assert before > 0.0035  # 4 mm per axis, of which the radial part counts
    assert after < 0.45 * before
    # normals are the sphere's radial direction (up to sign)
    radial = out.points / np.linalg.norm(out.points, axis=1, keepdims=True)
    assert np.median(np.abs(np.einsum("ij,ij->i", radial, out.normals))) > 0.98


def test_mls_flattens_a_noisy_plane_and_keeps_isolated_points(rng) -> None:
    p = rng.uniform(-0.5, 0.5, (20_000, 3))
    p[:, 2] = rng.normal(0, 0.003, len(p))
    far = np.array([[5.0, 5.0, 5.0]])
    out = mls_resample(Cloud(np.concatenate([p, far])), 0.02)
    assert np.std(out.points[:-1, 2]) < 0.3 * np.std(p[:, 2])
    np.testing.assert_array_equal(out.points[-1], far[0])  # too few neighbours: untouched


def test_neighbourhood_moments_are_the_sums_over_the_27_cells_around(rng) -> None:
    from hgcli.registration.mls import _neighbourhood_moments

    pts = rng.normal(size=(400, 3)) * 0.05
    cell = 0.02
    inverse, count, mean, cov = _neighbourhood_moments(pts, cell)
    ijk = np.floor(pts / cell).astype(np.int64)
    for i in rng.choice(len(pts), 40, replace=False):
        near = pts[np.all(np.abs(ijk - ijk[i]) <= 1, axis=1)]  # brute force, per point
        c = inverse[i]
        assert count[c] == len(near)
        assert np.allclose(mean[c], near.mean(axis=0), atol=1e-12)
        assert np.allclose(cov[c], np.cov(near.T, bias=True), atol=1e-12)


def test_plane_normals_are_lapacks_smallest_eigenvectors(rng) -> None:
    from hgcli.registration.mls import plane_normals

    n = 2000
    rot = np.linalg.qr(rng.normal(size=(n, 3, 3)))[0]
    ev = np.stack([rng.uniform(1e-8, 1e-5, n), rng.uniform(2e-5, 1e-4, n),
                   rng.uniform(1e-4, 1e-3, n)], axis=1)
    cov = np.einsum("cij,cj,ckj->cik", rot, ev, rot)
    cov[:20] = 0.0                                         # a lone point
    cov[20:40] = np.eye(3) * 1e-4                          # no plane at all
    line = rng.normal(size=(20, 3))
    cov[40:60] = np.einsum("ci,cj->cij", line, line) * 1e-4  # points along a line
    got = plane_normals(cov)
    want = np.linalg.eigh(cov)[1][:, :, 0]
    assert np.allclose(np.linalg.norm(got, axis=1), 1.0)
    assert np.abs(np.einsum("ij,ij->i", got, want)).min() > 1.0 - 1e-12
