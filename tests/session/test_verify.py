"""Verify once: stat stamps beside the verified hashes, and tampering still caught.

The oracle for "caught" is hashlib over the bytes on disk, independent of the stamps: a
file whose bytes no longer hash to the manifest's SHA-256 must be refused by a stage
whenever its stamp changed, and by ``hgcli check`` always.
"""

from __future__ import annotations

import hashlib
import os
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from hgcli.cli import app
from hgcli.errors import SessionError
from hgcli.session import verify
from hgcli.session.artifacts import (
    Registration,
    load_cleaned_cloud,
    save_registration,
)
from hgcli.session.check import check_session
from hgcli.session.store import load_session, save_session
from tests.session.factory import tiny_session

HANDS = "hands/position.npy"


def _fresh_process(monkeypatch: pytest.MonkeyPatch) -> None:
    """Forget what this process verified and loaded, as a new process would."""
    from hgcli.session import store

    monkeypatch.setattr(verify, "_known", {})
    monkeypatch.setattr(store, "_last_loaded", {})


def _flip_same_size_same_mtime(path: Path) -> None:
    st = path.stat()
    data = bytearray(path.read_bytes())
    data[-1] ^= 0xFF
    path.write_bytes(bytes(data))
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert path.stat().st_size == st.st_size
    assert path.stat().st_mtime_ns == st.st_mtime_ns


def test_second_load_hashes_nothing_and_a_new_process_trusts_the_sidecar(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    d = save_session(tiny_session(), tmp_path / "s")
    _fresh_process(monkeypatch)
    before = verify.verification_counts()["hashed"]
    first = load_session(d)
    assert verify.verification_counts()["hashed"] - before == 9  # mesh + 5 hand + 3 head
    sidecar = tomllib.loads((d / verify.SIDECAR).read_text())
    st = (d / HANDS).stat()
    entry = sidecar["files"][HANDS]
    assert entry["sha256"] == hashlib.sha256((d / HANDS).read_bytes()).hexdigest()
    assert (entry["size"], entry["mtime_ns"], entry["inode"]) == (st.st_size, st.st_mtime_ns,
                                                                  st.st_ino)
    assert load_session(d) is first  # loaded once in this process
    _fresh_process(monkeypatch)
    before = verify.verification_counts()["hashed"]
    load_session(d)
    assert verify.verification_counts()["hashed"] == before  # the sidecar's stamps held


def test_tamper_that_keeps_size_and_mtime_is_caught_by_a_stage_and_by_check(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    d = save_session(tiny_session(), tmp_path / "s")
    load_session(d)
    _flip_same_size_same_mtime(d / HANDS)
    # in this process (it verified the file before) and in a new one (sidecar)
    with pytest.raises(SessionError, match=r"position\.npy: file is corrupt"):
        load_session(d)
    _fresh_process(monkeypatch)
    with pytest.raises(SessionError, match=r"position\.npy: file is corrupt"):
        load_session(d)
    result = check_session(d)
    assert not result.ok
    assert [f.rel for _, f in result.files if not f.ok] == [HANDS]


def test_check_hashes_even_when_the_stamp_was_forged(tmp_path: Path,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    """A tamper no stamp can see (here: the sidecar rewritten to match) passes the stages'
    cheap check, which is what the stamp is for; ``hgcli check`` still refuses it."""
    d = save_session(tiny_session(), tmp_path / "s")
    load_session(d)
    _flip_same_size_same_mtime(d / HANDS)
    text = (d / verify.SIDECAR).read_text()
    doc = tomllib.loads(text)
    st = (d / HANDS).stat()
    doc["files"][HANDS].update(size=st.st_size, mtime_ns=st.st_mtime_ns,
                               ctime_ns=st.st_ctime_ns, inode=st.st_ino, device=st.st_dev)
    from hgcli.session.store import dumps_toml

    (d / verify.SIDECAR).write_text(dumps_toml(doc))
    _fresh_process(monkeypatch)
    load_session(d)  # trusted by its (forged) stamp
    res = CliRunner().invoke(app, ["check", str(d)])
    assert res.exit_code == 1
    assert "hands/position.npy" in res.output
    assert "corrupt" in res.output
    assert "NOT OK" in res.output


def test_check_passes_a_good_session_and_refreshes_its_stamps(tmp_path: Path) -> None:
    d = save_session(tiny_session(), tmp_path / "s")
    (d / verify.SIDECAR).unlink(missing_ok=True)
    res = CliRunner().invoke(app, ["check", str(d), "--json"])
    assert res.exit_code == 0, res.output
    assert '"ok": true' in res.output
    assert HANDS in tomllib.loads((d / verify.SIDECAR).read_text())["files"]


def test_full_mode_hashes_every_time(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    d = save_session(tiny_session(), tmp_path / "s")
    load_session(d)
    monkeypatch.setenv("HGCLI_VERIFY", "full")
    before = verify.verification_counts()["hashed"]
    load_session(d)
    assert verify.verification_counts()["hashed"] - before == 9


def test_cleaned_cloud_is_kept_with_its_hash_and_checked(tmp_path: Path,
                                                         monkeypatch: pytest.MonkeyPatch
                                                         ) -> None:
    d = save_session(tiny_session(), tmp_path / "s")
    cloud = np.random.default_rng(3).normal(size=(500, 3))
    reg = Registration(robot_base2world=np.eye(4), method="seeded", success=True,
                       cleaned_cloud=cloud)
    save_registration(d, reg)
    doc = tomllib.loads((d / "registration.toml").read_text())
    assert doc["cleaned_cloud"]["sha256"] == hashlib.sha256(
        (d / "cleaned_cloud.npy").read_bytes()).hexdigest()
    np.testing.assert_array_equal(load_cleaned_cloud(d), cloud)
    _flip_same_size_same_mtime(d / "cleaned_cloud.npy")
    _fresh_process(monkeypatch)
    with pytest.raises(SessionError, match=r"cleaned_cloud\.npy: file is corrupt"):
        load_cleaned_cloud(d)
    bad = [f.rel for _, f in check_session(d).files if not f.ok]
    assert bad == ["cleaned_cloud.npy"]
    # a registration without a cloud leaves none behind (no stale cloud for a new pose)
    save_registration(d, Registration(robot_base2world=np.eye(4), method="seeded",
                                      success=True))
    assert not (d / "cleaned_cloud.npy").exists()
    assert load_cleaned_cloud(d) is None


def test_a_stage_refuses_a_trajectory_rewritten_after_it_was_verified(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from hgcli.session.artifacts import load_trajectory, save_trajectory
    from tests.session.test_artifacts import _trajectory

    d = save_session(tiny_session(), tmp_path / "s")
    save_trajectory(d, _trajectory(""))
    load_trajectory(d)  # verified: its stamp is recorded
    before = verify.verification_counts()["hashed"]
    load_trajectory(d)
    assert verify.verification_counts()["hashed"] == before  # trusted, not hashed again
    data = str(tomllib.loads((d / "trajectory.toml").read_text())["data"]["path"])
    _flip_same_size_same_mtime(d / data)
    with pytest.raises(SessionError, match=rf"{re.escape(data)}: file is corrupt"):
        load_trajectory(d)
    _fresh_process(monkeypatch)
    with pytest.raises(SessionError, match=rf"{re.escape(data)}: file is corrupt"):
        load_trajectory(d)
    assert [f.rel for _, f in check_session(d).files if not f.ok] == [data]
