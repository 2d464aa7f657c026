"""Every command that takes a session gives the same line for one that is not there.

``hgcli guide nonexist`` used to say "the session has no registration", ``drive`` "the
session has no trajectory", ``check`` "the session manifest is missing" (and an internal
error for a file). Each command runs as a real process, from a folder where the session
does not exist: exit 1, one line, "no such session: NAME", and nothing created.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

COMMANDS = {
    "register": ["register", "{s}"],
    "guide": ["guide", "{s}"],
    "guide --realtime": ["guide", "{s}", "--realtime"],
    "replay": ["replay", "{s}"],
    "export": ["export", "{s}"],
    "check": ["check", "{s}"],
    "drive": ["drive", "{s}", "--rsi", "127.0.0.1:1", "--yes"],
    "live --from": ["live", "out", "--from", "{s}"],
}


def _run(cwd: Path, args: list[str], name: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "hgcli",
                           *(a.format(s=name) for a in args)],
                          capture_output=True, text=True, timeout=120, check=False, cwd=cwd)


@pytest.mark.parametrize("command", list(COMMANDS))
def test_a_missing_session_is_one_line_naming_it(tmp_path: Path, command: str) -> None:
    res = _run(tmp_path, COMMANDS[command], "nonexist")
    assert res.returncode == 1, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: no such session: nonexist"), \
        res.stderr
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("command", ["guide", "check", "drive"])
def test_a_file_or_an_empty_folder_is_not_a_session(tmp_path: Path, command: str) -> None:
    (tmp_path / "afile").write_text("x")
    (tmp_path / "empty").mkdir()
    res = _run(tmp_path, COMMANDS[command], "afile")
    assert res.returncode == 1 and res.stderr.startswith("error: no such session: afile")
    res = _run(tmp_path, COMMANDS[command], "empty")
    assert res.returncode == 1, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(
        "error: not a session: empty (it has no session.toml)"), res.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "empty"]
