"""The rotation helpers of hgcli.frames against scipy's Rotation, the independent reader.

Random rotations from a seeded generator, plus the edges each formula has a branch for:
the identity, angles of a micro-radian, angles within 1e-5 of π (where the rotation
vector's axis must come from the symmetric part), and quaternions given with w < 0 or
not normalised.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hgcli.frames import (
    matrix_from_quat,
    matrix_from_rotvec,
    matrix_to_quat_xyzw,
    quat_from_matrix,
    quat_xyzw_to_matrix,
    rotvec_from_matrix,
)

RNG = np.random.default_rng(7)
AXES = RNG.normal(size=(40, 3))
AXES /= np.linalg.norm(AXES, axis=1, keepdims=True)
ANGLES = np.concatenate([RNG.uniform(0.0, np.pi, 30), [1e-6, 1e-9, 0.0],
                         np.pi - np.array([1e-5, 1e-7, 0.0]), [np.pi / 2] * 4])
ROTVECS = AXES * ANGLES[:, None]
SCIPY = Rotation.from_rotvec(ROTVECS)


def _same_quat(a: np.ndarray, b: np.ndarray) -> None:
    """Quaternions equal up to sign (q and -q are one rotation)."""
    sign = np.where(np.sum(a * b, axis=-1) < 0, -1.0, 1.0)
    np.testing.assert_allclose(a * sign[..., None], b, atol=1e-9)


def test_quaternion_to_matrix_matches_scipy() -> None:
    q = SCIPY.as_quat()
    q[::3] *= -2.5                      # w < 0 and not unit: the same rotation
    np.testing.assert_allclose(quat_xyzw_to_matrix(q), SCIPY.as_matrix(), atol=1e-12)
    for qi, m in zip(q, SCIPY.as_matrix(), strict=True):
        np.testing.assert_allclose(matrix_from_quat(qi), m, atol=1e-12)


@pytest.mark.parametrize("to_quat", [matrix_to_quat_xyzw, quat_from_matrix])
def test_matrix_to_quaternion_matches_scipy(to_quat) -> None:  # type: ignore[no-untyped-def]
    q = to_quat(SCIPY.as_matrix())
    assert np.all(q[:, 3] >= 0.0)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    _same_quat(q, SCIPY.as_quat())


def test_rotation_vectors_match_scipy() -> None:
    for v, m in zip(ROTVECS, SCIPY.as_matrix(), strict=True):
        np.testing.assert_allclose(matrix_from_rotvec(v), m, atol=1e-12)
        got = rotvec_from_matrix(m)
        angle = np.linalg.norm(v)
        if angle > np.pi - 1e-4:
            # at π the axis has two signs: the rotation must be the same one
            np.testing.assert_allclose(Rotation.from_rotvec(got).as_matrix(), m, atol=1e-6)
            assert np.linalg.norm(got) == pytest.approx(angle, abs=1e-6)
        else:
            np.testing.assert_allclose(got, Rotation.from_matrix(m).as_rotvec(), atol=1e-9)
