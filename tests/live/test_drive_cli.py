"""``hgcli drive`` and ``hgcli rsi-sim`` as a user runs them: two processes over loopback."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from hgcli.session.artifacts import load_trajectory

from .conftest import free_port


def hgcli(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "hgcli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def test_drive_against_rsi_sim(moving_session: Path, tmp_path: Path) -> None:
    port = free_port()
    sim = hgcli("rsi-sim", "--target", f"127.0.0.1:{port}", "--out", str(tmp_path / "sim.npz"),
                "--priority", "20", "--json")
    drive = hgcli("drive", str(moving_session), "--rsi", f"127.0.0.1:{port}", "--yes",
                  "--priority", "10", "--json")
    out, err = drive.communicate(timeout=180)
    sim_out, _ = sim.communicate(timeout=60)
    assert drive.returncode == 0, err
    report = json.loads(out)
    assert report["reason"] == "the trajectory ended" and report["at_rest"]
    assert "listening on 127.0.0.1" in err and "moving" in err
    assert "RSI timeout" in json.loads(sim_out)["reason"]   # drive stopped answering at rest
    with np.load(tmp_path / "sim.npz") as npz:
        final = npz["axes_rad"][-1]
    assert float(np.max(np.abs(final - load_trajectory(moving_session).position[-1]))) <= 1e-6
    record = Path(report["record"])
    assert record.parent == moving_session and (moving_session / "drive.npz").is_file()


def test_bad_address_is_one_line(moving_session: Path) -> None:
    run = hgcli("drive", str(moving_session), "--rsi", "localhost", "--yes")
    _, err = run.communicate(timeout=60)
    assert run.returncode == 1
    assert err.strip().count("\n") == 0 and "HOST:PORT" in err


def test_no_robot_is_one_line(moving_session: Path) -> None:
    run = hgcli("drive", str(moving_session), "--rsi", f"127.0.0.1:{free_port()}", "--yes",
                "--connect-timeout", "0.5")
    _, err = run.communicate(timeout=60)
    assert run.returncode == 1 and "no RSI packet" in err and "Traceback" not in err
