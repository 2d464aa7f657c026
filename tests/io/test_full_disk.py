"""A full disk, for real: the CLI runs in a child process whose files may grow only to a
few hundred kB (RLIMIT_FSIZE, with SIGXFSZ ignored so a write fails with EFBIG as it
would with ENOSPC). Every writer must then say so in one line, with what to do, exit 1,
and leave nothing behind: no temporary, no half file, the previous output untouched.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.io.scenario import make_session

LIMIT = 200_000          # bytes: more than any small file the commands write, less than an output
LIMITED = ("import os, resource, signal, sys; signal.signal(signal.SIGXFSZ, signal.SIG_IGN); "
           f"resource.setrlimit(resource.RLIMIT_FSIZE, ({LIMIT}, {LIMIT})); "
           "os.execv(sys.executable, [sys.executable, '-m', 'hgcli', *sys.argv[1:]])")


def hgcli_on_a_full_disk(*args: str) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k != "RUST_LOG"}
    return subprocess.run([sys.executable, "-c", LIMITED, *args], capture_output=True,
                          text=True, env=env, timeout=300, check=False)


def files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}


def one_clear_line(res: subprocess.CompletedProcess[str]) -> str:
    assert res.returncode == 1, (res.stdout, res.stderr)
    lines = (res.stdout + res.stderr).strip().splitlines()
    assert len(lines) == 1, lines
    line = lines[0]
    assert line.startswith("error: cannot write ") and "\x1b" not in line
    assert "internal error" not in line and "report it" not in line
    assert "--connect" not in line
    return line


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = make_session(tmp_path_factory.mktemp("full"))
    for args in (["replay", str(d)], ["export", str(d), "--format", "mcap"]):
        done = subprocess.run([sys.executable, "-m", "hgcli", *args], capture_output=True,
                              text=True, timeout=300, check=False)
        assert done.returncode == 0, done.stderr
    return d


@pytest.mark.parametrize("args", [
    ("--format", "rosbag2", "--storage", "sqlite3"),
    ("--format", "rosbag2", "--storage", "mcap"),
    ("--format", "rosbag1"),
    ("--format", "mcap"),
])
def test_export_on_a_full_disk(session: Path, args: tuple[str, ...]) -> None:
    before = files(session)
    line = one_clear_line(hgcli_on_a_full_disk("export", str(session), *args))
    assert str(session / "exports") in line and ".tmp" not in line
    assert "free some" in line and "nothing was kept" in line
    assert files(session) == before


def test_replay_on_a_full_disk(session: Path) -> None:
    before = files(session)
    line = one_clear_line(hgcli_on_a_full_disk("replay", str(session)))
    assert line.startswith(f"error: cannot write {session / 'replay.rrd'}: ")
    assert "disk may be full" in line and "free some space" in line
    assert files(session) == before
