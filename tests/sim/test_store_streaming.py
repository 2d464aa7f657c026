"""save_session(prewritten=...): track arrays written beforehand are moved in whole."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hgcli.session.model import HandTrack, Session
from hgcli.session.store import load_session, save_session
from tests.session.factory import tiny_session


def test_prewritten_arrays_are_moved_into_the_session(tmp_path: Path) -> None:
    s = tiny_session()
    pre = tmp_path / "scratch_position.npy"
    mm = np.lib.format.open_memmap(pre, mode="w+", dtype=np.float32,
                                   shape=s.hands.position.shape)
    mm[:] = s.hands.position
    mm.flush()
    hands = HandTrack(s.hands.t_ns, mm, s.hands.orientation, s.hands.radius, s.hands.flags)
    out = save_session(Session(s.manifest, s.mesh, hands, s.head), tmp_path / "s",
                       prewritten={"hands/position.npy": pre})
    assert not pre.exists()
    back = load_session(out)
    np.testing.assert_array_equal(back.hands.position, s.hands.position)
