"""No crafted MCAP, manifest or link makes hgcli read or write outside the session.

Each case is an attack found by hand: a file named ``../`` in an MCAP attachment, a manifest
naming ``../outside`` or an absolute path (with matching SHA-256, so the checksum check
cannot catch it), and a symbolic link in the session leading to a file outside it.
"""

from __future__ import annotations

import hashlib
import tomllib
from pathlib import Path

import pytest
import tomli_w
from typer.testing import CliRunner, Result

from hgcli.cli import app
from hgcli.errors import SessionError
from hgcli.io.mcap_export import session_attachments, write_mcap
from hgcli.session.store import load_session, save_session
from tests.io.scenario import make_session
from tests.session.factory import tiny_session

runner = CliRunner()


def _session(root: Path, name: str = "s") -> Path:
    return save_session(tiny_session(n=6, seed=1), root / name)


def _evil_mcap(root: Path, extra: list[tuple[str, bytes]]) -> Path:
    """An MCAP of a good session plus the attachments ``extra`` (relative names)."""
    atts = session_attachments(_session(root, "clean"))
    path = root / "evil.mcap"
    write_mcap([], path, attachments=[*atts, *extra])
    return path


def _one_error_line(res: Result) -> str:
    out = res.output
    lines = [ln for ln in out.splitlines() if ln.strip()]
    assert len(lines) == 1, out
    assert lines[0].startswith("error:"), out
    assert "Traceback" not in out
    return str(lines[0])


@pytest.mark.parametrize("name", [
    "ground_truth/../../../victim.txt",
    "../victim.txt",
    "ground_truth/../../victim.txt",
])
def test_ingest_refuses_an_attachment_that_climbs_out(tmp_path: Path, name: str) -> None:
    work = tmp_path / "work"
    work.mkdir()
    mcap = _evil_mcap(work, [(name, b"owned\n")])
    out = work / "deep" / "s"
    res = runner.invoke(app, ["ingest", str(mcap), "--out", str(out)])
    assert res.exit_code == 1, res.output
    assert "not a plain relative path" in _one_error_line(res)
    assert not out.exists()
    assert list(tmp_path.rglob("victim.txt")) == []
    assert not list(work.glob("deep/.s.*")) and not list(work.glob(".s.*"))


def test_ingest_refuses_an_absolute_attachment(tmp_path: Path) -> None:
    target = tmp_path / "abs_victim.txt"
    mcap = _evil_mcap(tmp_path, [(f"ground_truth/{target}", b"x"), (str(target), b"x")])
    res = runner.invoke(app, ["ingest", str(mcap), "--out", str(tmp_path / "s")])
    assert res.exit_code == 1
    _one_error_line(res)
    assert not target.exists() and not (tmp_path / "s").exists()


def test_run_of_a_crafted_mcap_writes_nothing_outside(tmp_path: Path) -> None:
    mcap = _evil_mcap(tmp_path, [("ground_truth/../../../../victim.txt", b"owned")])
    res = runner.invoke(app, ["run", str(mcap), "--out", str(tmp_path / "runs"),
                              "--no-replay", "--json"])
    assert res.exit_code == 1
    assert list(tmp_path.parent.rglob("victim.txt")) == []


def _rewrite_files(session: Path, role: str, new_path: str) -> None:
    doc = tomllib.loads((session / "session.toml").read_text())
    doc["files"][role]["path"] = new_path
    (session / "session.toml").write_text(tomli_w.dumps(doc))


@pytest.mark.parametrize("kind", ["dotdot", "absolute"])
def test_manifest_paths_outside_are_refused_by_every_reader(tmp_path: Path, kind: str) -> None:
    s = _session(tmp_path)
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "t_ns.npy").write_bytes((s / "hands" / "t_ns.npy").read_bytes())
    digest = hashlib.sha256((outside / "t_ns.npy").read_bytes()).hexdigest()
    assert digest == hashlib.sha256((s / "hands/t_ns.npy").read_bytes()).hexdigest()
    name = "../outside/t_ns.npy" if kind == "dotdot" else str(outside / "t_ns.npy")
    _rewrite_files(s, "hands_t_ns", name)
    with pytest.raises(SessionError, match="not a plain relative path"):
        load_session(s)
    guided = make_session(tmp_path, "guided", duration_s=0.5)
    (outside / "m.ply").write_bytes((guided / "spatial_mesh.ply").read_bytes())
    _rewrite_files(guided, "spatial_mesh", "../outside/m.ply" if kind == "dotdot"
                   else str(outside / "m.ply"))
    for args in (["export", str(guided), "--out", str(tmp_path / "x.mcap")],
                 ["register", str(guided)], ["guide", str(guided)]):
        res = runner.invoke(app, args)
        assert res.exit_code == 1, (args, res.output)
        assert "not a plain relative path" in _one_error_line(res)
    assert not (tmp_path / "x.mcap").exists()


def test_a_manifest_path_through_a_link_out_is_refused(tmp_path: Path) -> None:
    s = _session(tmp_path)
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "t_ns.npy").write_bytes((s / "hands" / "t_ns.npy").read_bytes())
    (s / "elsewhere").symlink_to(outside)
    _rewrite_files(s, "hands_t_ns", "elsewhere/t_ns.npy")
    with pytest.raises(SessionError, match="leads outside the session"):
        load_session(s)


def test_export_embeds_no_link_leading_out(tmp_path: Path) -> None:
    s = make_session(tmp_path, "s", duration_s=0.5)
    secret = tmp_path / "secret.npy"
    secret.write_bytes(b"\x93NUMPY secret data that must not leave")
    (s / "ground_truth").mkdir()
    (s / "ground_truth.toml").write_text('schema_version = 1\n[arrays]\n')
    (s / "ground_truth" / "leak.npy").symlink_to(secret)
    out = tmp_path / "out.mcap"
    res = runner.invoke(app, ["export", str(s), "--out", str(out)])
    assert res.exit_code == 1
    line = _one_error_line(res)
    assert "leak.npy" in line and "outside the session" in line
    assert not out.exists()


def test_a_link_inside_the_session_is_fine(tmp_path: Path) -> None:
    """Containment is about where a path leads, not about links as such."""
    s = _session(tmp_path)
    (s / "hands" / "t_ns.npy").rename(s / "t_real.npy")
    (s / "hands" / "t_ns.npy").symlink_to(s / "t_real.npy")
    assert len(load_session(s).hands) == 6
