"""The session directory: round trips, readers other than hgcli, and corruption detection."""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import numpy as np
import pytest

from hgcli.errors import SessionError
from hgcli.session.store import load_session, save_session
from tests.session.factory import tiny_session


def test_round_trip_keeps_everything(tmp_path: Path) -> None:
    s = tiny_session()
    out = save_session(s, tmp_path / "s")
    back = load_session(out)
    m, b = s.manifest, back.manifest
    assert (b.name, b.robot, b.joint_names, b.sources, b.warnings) == (
        m.name, m.robot, m.joint_names, m.sources, m.warnings)
    np.testing.assert_allclose(b.joints_at_seed, m.joints_at_seed)
    np.testing.assert_allclose(b.seed_base2world, m.seed_base2world, atol=1e-12)
    for key in ("t_ns", "position", "orientation", "radius", "flags"):
        np.testing.assert_array_equal(getattr(back.hands, key), getattr(s.hands, key))
    np.testing.assert_allclose(back.mesh.vertices, s.mesh.vertices, atol=1e-6)
    np.testing.assert_array_equal(back.mesh.faces, s.mesh.faces)
    assert back.hands.tracked[6].tolist() == [True, False]
    assert [p.name for p in tmp_path.iterdir()] == ["s"]  # no temporary left behind


def test_readable_without_hgcli(tmp_path: Path) -> None:
    """docs/session-format.md promises numpy, tomllib and any PLY reader suffice."""
    import trimesh

    s = tiny_session()
    out = save_session(s, tmp_path / "s")
    manifest = tomllib.loads((out / "session.toml").read_text())
    assert manifest["schema_version"] == 1
    assert manifest["robot"]["joint_names"][0] == "joint_a1"
    pos = np.load(out / manifest["files"]["hands_position"]["path"])
    assert pos.shape == (30, 2, 26, 3) and pos.dtype == np.float32
    assert np.isnan(pos[5, 1]).all() and not np.isnan(pos[5, 0]).any()
    mesh = trimesh.load(out / "spatial_mesh.ply", process=False)
    np.testing.assert_allclose(mesh.vertices, s.mesh.vertices, atol=1e-6)


def test_existing_target_is_kept_unless_overwrite(tmp_path: Path) -> None:
    out = save_session(tiny_session(seed=1), tmp_path / "s")
    with pytest.raises(Exception, match="already exists"):
        save_session(tiny_session(seed=2), out)
    save_session(tiny_session(seed=2), out, overwrite=True)
    again = load_session(out)
    np.testing.assert_array_equal(again.hands.position, tiny_session(seed=2).hands.position)


def test_invalid_tracks_write_nothing(tmp_path: Path) -> None:
    s = tiny_session()
    t = s.hands.t_ns.copy()
    t[10] = t[9]
    bad = dataclasses.replace(s, hands=dataclasses.replace(s.hands, t_ns=t))
    with pytest.raises(SessionError, match="time does not increase at sample 10"):
        save_session(bad, tmp_path / "s")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(("damage", "message"), [
    ("flip_hands", "corrupt"),
    ("delete_head", "missing"),
    ("truncate_mesh", "corrupt"),
    ("bad_manifest", "not valid TOML"),
    ("drop_key", "lacks the key 'robot'"),
    ("future_schema", "schema version 99"),
])
def test_damaged_sessions_are_refused_with_a_reason(tmp_path: Path, damage: str,
                                                   message: str) -> None:
    out = save_session(tiny_session(), tmp_path / "s")
    manifest = out / "session.toml"
    if damage == "flip_hands":
        p = out / "hands" / "position.npy"
        data = bytearray(p.read_bytes())
        data[-5] ^= 0xFF
        p.write_bytes(bytes(data))
    elif damage == "delete_head":
        (out / "head" / "t_ns.npy").unlink()
    elif damage == "truncate_mesh":
        p = out / "spatial_mesh.ply"
        p.write_bytes(p.read_bytes()[:-20])
    elif damage == "bad_manifest":
        manifest.write_text(manifest.read_text() + "\n[[[ nope\n")
    elif damage == "drop_key":
        text = manifest.read_text().replace("[robot]", "[robo]")
        manifest.write_text(text)
    elif damage == "future_schema":
        manifest.write_text(manifest.read_text().replace("schema_version = 1",
                                                         "schema_version = 99"))
    with pytest.raises(SessionError, match=message):
        load_session(out)
    # Without the checksum, a truncated mesh is still caught by the PLY reader.
    if damage == "truncate_mesh":
        with pytest.raises(SessionError, match="corrupt PLY"):
            load_session(out, verify=False)


def test_written_files_get_ordinary_permissions(tmp_path: Path) -> None:
    import os
    import stat

    from hgcli.atomic import write_text

    mask = os.umask(0o022)
    try:
        out = save_session(tiny_session(), tmp_path / "s")
        write_text(tmp_path / "note.txt", "x")
    finally:
        os.umask(mask)
    assert stat.S_IMODE(out.stat().st_mode) == 0o755
    assert stat.S_IMODE((tmp_path / "note.txt").stat().st_mode) == 0o644


def test_config_section_names_survive_in_error_lines(tmp_path: Path) -> None:
    import subprocess
    import sys

    from hgcli.errors import ConfigError

    code = ("import sys\nfrom hgcli.cli import fail\nfrom hgcli.errors import ConfigError\n"
            "try:\n    fail(ConfigError(\"[guide] has no key 'gian'\"))\n"
            "except BaseException as exit_:\n    sys.exit(getattr(exit_, 'exit_code', 99))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=False)
    assert out.returncode == 1
    assert "error: [guide] has no key 'gian'" in out.stderr and "Traceback" not in out.stderr
    assert ConfigError.exit_code == 1


def test_output_under_a_file_names_the_file(tmp_path: Path) -> None:
    from hgcli.atomic import write_text
    from hgcli.errors import HgcliError

    (tmp_path / "plain").write_text("x")
    with pytest.raises(HgcliError, match="plain is a file, not a folder"):
        write_text(tmp_path / "plain" / "sub" / "out.txt", "y")
    with pytest.raises(HgcliError, match="plain is a file, not a folder"):
        save_session(tiny_session(), tmp_path / "plain" / "s")
