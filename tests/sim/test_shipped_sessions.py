"""The sessions in sessions/ are exactly what their recorded command makes."""

from __future__ import annotations

import hashlib
import shlex
from pathlib import Path

import pytest
from typer.testing import CliRunner

from hgcli.cli import app
from hgcli.session.store import load_manifest, load_session
from hgcli.session.verify import SIDECAR

SESSIONS = Path(__file__).resolve().parents[2] / "sessions"
NAMES = ("kr5_push_a1", "kr5_tool_drag")


def _files(folder: Path) -> dict[str, bytes]:
    # verified.toml is a cache of stat stamps a stage writes when it reads the session
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file() and p.name != SIDECAR}


@pytest.mark.parametrize("name", NAMES)
def test_shipped_session_regenerates_byte_for_byte(tmp_path: Path, name: str) -> None:
    shipped = SESSIONS / name
    manifest = load_manifest(shipped)
    argv = shlex.split(manifest.created_by)
    assert argv[:3] == ["hgcli", "simulate", f"sessions/{name}"]
    out = tmp_path / name
    result = runner.invoke(app, ["simulate", str(out), *argv[3:]])
    assert result.exit_code == 0, result.output
    mine, theirs = _files(out), _files(shipped)
    assert sorted(mine) == sorted(theirs)
    for rel in mine:
        if rel == "session.toml":
            continue  # names the command, which names the output folder
        assert hashlib.sha256(mine[rel]).digest() == hashlib.sha256(theirs[rel]).digest(), rel
    # Both are small enough to ship and load with every checksum verified.
    assert sum(len(b) for b in theirs.values()) < 3_000_000
    assert len(load_session(shipped).hands) == 601


runner = CliRunner()
