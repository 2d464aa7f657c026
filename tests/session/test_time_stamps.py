"""Absurd time stamps and long pauses are refused with one line, before memory is spent.

A capture whose last stamp was int64 max (or 9.2e12 ms) used to pass ingest and end
``guide`` in "internal error: MemoryError: 101 TiB"; a +5 h pause passed silently and
``guide`` then wrote 4.5 M commands of standstill; ``simulate --duration-s 1e12`` asked for
146 TiB. Each case runs a real ``hgcli`` process: exit 1, one line on stderr naming the
file and the frame, and nothing written.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np

from hgcli.robot import load_robot
from tests.guidance.beyond_sessions import HOME, tool_push, track, write
from tests.session.formats.headset_writers import (
    iwer_frame,
    iwer_schema,
    write_csv,
    write_device_portal_obj,
    write_iwer,
)

HEAD = np.array([0.0, 1.6, 0.0, 0.0, 0.0, 0.0, 1.0])
RAY = np.array([0.2, 1.2, -0.5, 0.0, 0.0, 0.0, 1.0])
PERIOD_MS = 11.0
FRAMES = 200


def _hgcli(*args: str | Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "hgcli", *map(str, args)],
                          capture_output=True, text=True, timeout=300, check=False)


def _one_line(res: subprocess.CompletedProcess[str]) -> str:
    assert res.returncode == 1, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
    assert "internal error" not in res.stderr and "Traceback" not in res.stderr
    return lines[0]


def _room(tmp_path: Path) -> Path:
    path = tmp_path / "room.obj"
    verts = np.array([[-2, 0, -2], [2, 0, -2], [2, 0, 2], [-2, 0, 2.0]])
    write_device_portal_obj(path, [(verts, np.array([[0, 1, 2], [0, 2, 3]]))])
    return path


def _iwer(path: Path, t_ms: list[float]) -> Path:
    joints = np.zeros((25, 8))
    joints[:, 0] = np.linspace(0.0, 0.1, 25)
    joints[:, 6] = 1.0
    joints[:, 7] = 0.01
    write_iwer(path, iwer_schema(), [iwer_frame(t, HEAD, [(1, RAY, joints)]) for t in t_ms])
    return path


def _steady() -> list[float]:
    return [k * PERIOD_MS for k in range(FRAMES)]


# ---- ingest -------------------------------------------------------------------------------
def test_an_iwer_stamp_beyond_the_clock_is_one_line_naming_the_frame(tmp_path: Path) -> None:
    capture = _iwer(tmp_path / "capture.json", [*_steady(), 9.2e12])
    line = _one_line(_hgcli("ingest", _room(tmp_path), capture, "--out", tmp_path / "s"))
    assert "capture.json" in line and f"frame {FRAMES}" in line and "2^62" in line
    assert not (tmp_path / "s").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["capture.json", "room.obj"]


def test_a_csv_time_of_int64_max_is_one_line_naming_the_row(tmp_path: Path) -> None:
    n = 50
    hands = {"right": np.tile([0.2, 1.2, -0.5, 0.0, 0.0, 0.0, 1.0, 0.01], (n, 26, 1))}
    csv = tmp_path / "hands.csv"
    write_csv(csv, np.arange(n) / 90.0, None, hands, time_col="t_ns")
    rows = csv.read_text().splitlines()
    rows[-1] = str(np.iinfo(np.int64).max) + rows[-1][rows[-1].index(","):]
    csv.write_text("\n".join(rows) + "\n")
    line = _one_line(_hgcli("ingest", _room(tmp_path), csv, "--out", tmp_path / "s"))
    assert "hands.csv" in line and f"line {len(rows)}" in line
    assert str(np.iinfo(np.int64).max) in line
    assert not (tmp_path / "s").exists()


def test_a_five_hour_pause_is_refused_naming_the_frames_and_the_gap(tmp_path: Path) -> None:
    pause_ms = 5 * 3600e3
    capture = _iwer(tmp_path / "capture.json",
                    [*_steady(), *(pause_ms + t for t in _steady())])
    line = _one_line(_hgcli("ingest", _room(tmp_path), capture, "--out", tmp_path / "s"))
    gap_s = (pause_ms + 0.0 - (FRAMES - 1) * PERIOD_MS) / 1e3
    assert f"between frame {FRAMES - 1} and frame {FRAMES}" in line
    assert f"{gap_s:,.1f} s" in line and "max_gap_s" in line
    assert not (tmp_path / "s").exists()


def test_max_gap_s_lets_a_known_pause_through(tmp_path: Path) -> None:
    capture = _iwer(tmp_path / "capture.json",
                    [*_steady(), *(8_000.0 + t for t in _steady())])
    room = _room(tmp_path)
    _one_line(_hgcli("ingest", room, capture, "--out", tmp_path / "refused"))
    config = tmp_path / "ingest.toml"
    config.write_text("[ingest]\nmax_gap_s = 10.0\n")
    res = _hgcli("ingest", room, capture, "--out", tmp_path / "s", "-c", config, "--json")
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "s" / "session.toml").is_file()


# ---- guide and simulate -------------------------------------------------------------------
KR5 = load_robot("kr5_arc")


def _session_with_times(tmp_path: Path, last_t_ns: int) -> Path:
    t, right = tool_push(KR5, 0.5, np.array([0.0, 0.05, 0.0]), still_s=0.1)
    t = t.copy()
    t[-1] = last_t_ns
    return write(tmp_path / "s", KR5, track(t, right), HOME)


def test_guide_refuses_a_session_spanning_int64_max_in_one_line(tmp_path: Path) -> None:
    session = _session_with_times(tmp_path, int(np.iinfo(np.int64).max))
    line = _one_line(_hgcli("guide", session))
    assert "h (the longest pause" in line and "nothing was written" in line
    assert not list(session.glob("trajectory*"))


def test_guide_reports_a_long_pause_it_guides_through(tmp_path: Path) -> None:
    import json

    pause_s = 60.0
    t, right = tool_push(KR5, 0.5, np.array([0.0, 0.05, 0.0]), still_s=0.1)
    t = t.copy()
    t[len(t) // 2:] += int(pause_s * 1e9)
    session = write(tmp_path / "s", KR5, track(t, right), HOME)
    res = _hgcli("guide", session, "--json")
    assert res.returncode == 0, res.stderr
    warnings = json.loads(res.stdout)["warnings"]
    assert any(f"pause {pause_s + 1 / 60:,.1f} s before frame {len(t) // 2}" in w
               for w in warnings), warnings


def test_simulate_refuses_an_absurd_duration_before_allocating(tmp_path: Path) -> None:
    line = _one_line(_hgcli("simulate", tmp_path / "s", "--duration-s", "1e12"))
    assert "1,000,000" in line and "--duration-s" in line
    assert not (tmp_path / "s").exists()
