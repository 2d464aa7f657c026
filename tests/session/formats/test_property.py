"""Property: a rigid motion applied in the headset frame equals the same motion, converted,
applied in the world frame, after the whole ingest (file writer -> importer -> session).

For headset poses P and a motion M (both in the source convention), the session holds
W0 = conv(P) and W1 = conv(M P); then W1 = M_world W0 with M_world = C M C^-1, for the
right-handed y-up frame (hl2ss) and the left-handed Unity frame (CSV) alike.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from hgcli.session.ingest import IngestConfig, ingest
from hgcli.session.store import load_session
from tests.session.formats.conftest import UNITY2WORLD, YUP2WORLD, cube
from tests.session.formats.headset_writers import (
    write_csv,
    write_device_portal_obj,
    write_hl2ss_si,
)

quaternions = st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(
    lambda q: np.linalg.norm(q) > 0.2)
translations = st.lists(st.floats(-1.5, 1.5), min_size=3, max_size=3)


def poses(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """26 joint poses per hand in the headset frame: rotations (2, 26, 3, 3), positions."""
    rng = np.random.default_rng(seed)
    r = Rotation.random(52, random_state=seed).as_matrix().reshape(2, 26, 3, 3)
    p = rng.uniform(-0.4, 0.4, (2, 26, 3)) + np.array([0.0, 1.3, -0.5])
    return r, p


def motion_in_world(m_r: np.ndarray, m_t: np.ndarray, c: np.ndarray) -> tuple[np.ndarray,
                                                                                np.ndarray]:
    """M_world = C M C^-1 for an axis map C (C^-1 = C^T, a signed permutation)."""
    return c @ m_r @ c.T, c @ m_t


def check(s_dir: Path, m_r: np.ndarray, m_t: np.ndarray, c: np.ndarray) -> None:
    hands = load_session(s_dir).hands
    w0_p, w1_p = hands.position[0].astype(float), hands.position[1].astype(float)
    w0_r = Rotation.from_quat(hands.orientation[0].reshape(-1, 4)).as_matrix()
    w1_r = Rotation.from_quat(hands.orientation[1].reshape(-1, 4)).as_matrix()
    mw_r, mw_t = motion_in_world(m_r, m_t, c)
    np.testing.assert_allclose(w1_p, w0_p @ mw_r.T + mw_t, atol=2e-5)
    np.testing.assert_allclose(w1_r, mw_r @ w0_r, atol=2e-5)


@settings(max_examples=25, deadline=None)
@given(q=quaternions, t=translations, seed=st.integers(0, 2**16))
def test_motion_commutes_with_conversion_hl2ss(q: list[float], t: list[float], seed: int) -> None:
    m_r = Rotation.from_quat(q).as_matrix()
    m_t = np.asarray(t)
    r, p = poses(seed)
    moved_r, moved_p = m_r @ r, p @ m_r.T + m_t
    joints = np.zeros((2, 2, 26, 8))
    joints[0, ..., 0:4] = Rotation.from_matrix(r.reshape(-1, 3, 3)).as_quat().reshape(2, 26, 4)
    joints[1, ..., 0:4] = Rotation.from_matrix(moved_r.reshape(-1, 3, 3)).as_quat().reshape(
        2, 26, 4)
    joints[0, ..., 4:7], joints[1, ..., 4:7] = p, moved_p
    joints[..., 7] = 0.01
    head = np.tile([0.0, 1.6, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0], (2, 1))
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        write_hl2ss_si(d / "si.bin", np.array([0, 166_667]), np.full(2, 0xF), head,
                       np.zeros((2, 6)), joints, np.zeros((2, 2, 26)))
        write_device_portal_obj(d / "m.obj", [cube()])
        check(ingest([d / "si.bin", d / "m.obj"], IngestConfig(), d / "s").session_dir,
              m_r, m_t, YUP2WORLD)


@settings(max_examples=25, deadline=None)
@given(q=quaternions, t=translations, seed=st.integers(0, 2**16))
def test_motion_commutes_with_conversion_unity_csv(q: list[float], t: list[float],
                                                  seed: int) -> None:
    # A Unity recording: the same numbers, read as a left-handed frame. A rotation is a
    # rotation in any frame; only its conversion differs (C has det -1).
    m_r = Rotation.from_quat(q).as_matrix()
    m_t = np.asarray(t)
    r, p = poses(seed)
    moved_r, moved_p = m_r @ r, p @ m_r.T + m_t
    values = {}
    for h, side in enumerate(("left", "right")):
        v = np.zeros((2, 26, 8))
        v[0, :, 0:3], v[1, :, 0:3] = p[h], moved_p[h]
        v[0, :, 3:7] = Rotation.from_matrix(r[h]).as_quat()
        v[1, :, 3:7] = Rotation.from_matrix(moved_r[h]).as_quat()
        v[..., 7] = 0.01
        values[side] = v
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        write_csv(d / "h.csv", np.array([0.0, 1 / 30]), None, values, frame="unity")
        write_device_portal_obj(d / "m.obj", [cube()])
        check(ingest([d / "h.csv", d / "m.obj"], IngestConfig(), d / "s").session_dir,
              m_r, m_t, UNITY2WORLD)
