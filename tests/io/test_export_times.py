"""Export time stamps: the recording's own wall-clock start, else the time of the run, never 0
(ROS 1's player drops every message before (0 s, 1 ns)); --start-time over both."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from hgcli.io.export import export_session
from hgcli.session.ingest import IngestConfig, ingest
from hgcli.session.store import load_manifest
from tests.io.readback import read_rosbags
from tests.io.scenario import make_session
from tests.session.formats.conftest import cube
from tests.session.formats.headset_writers import (
    OPENXR_NAMES,
    write_csv,
    write_device_portal_obj,
)
from tests.session.formats.test_csv import hand_values

ORIGIN = 1_765_701_234_567_891_011  # 2025-12-14, a wall-clock start


def _first_log_time(path: Path) -> int:
    msgs, _ = read_rosbags(path)
    return min(t for m in msgs.values() for t, _ in m)


def test_without_a_clock_origin_the_run_time(tmp_path: Path) -> None:
    d = make_session(tmp_path)
    assert load_manifest(d).clock_origin_ns is None
    before = time.time_ns()
    path = export_session(d, ["rosbag1"]).results[0].path
    after = time.time_ns()
    assert before <= _first_log_time(path) <= after


def test_the_sessions_clock_origin(tmp_path: Path) -> None:
    """``clock_origin_ns`` in session.toml (docs/session-format.md) starts the export."""
    d = make_session(tmp_path)
    manifest = d / "session.toml"
    text = manifest.read_text()
    manifest.write_text(text.replace("schema_version = 1\n",
                                     f"schema_version = 1\nclock_origin_ns = {ORIGIN}\n", 1))
    assert load_manifest(d).clock_origin_ns == ORIGIN
    rep = export_session(d, ["rosbag1", "rosbag2"])
    for res in rep.results:
        assert _first_log_time(res.path) == ORIGIN
    explicit = export_session(d, ["rosbag1"], start_ns=ORIGIN + 5, out=tmp_path / "x.bag")
    assert _first_log_time(explicit.results[0].path) == ORIGIN + 5


def test_parallel_formats_share_one_start(tmp_path: Path) -> None:
    from hgcli.io.export import export_parallel

    d = make_session(tmp_path)
    rep = export_parallel(d, ["rosbag2", "rosbag1"], 2, out=tmp_path / "o")
    firsts = {_first_log_time(r.path) for r in rep.results}
    assert len(firsts) == 1 and firsts.pop() > 0


@pytest.mark.parametrize(("epoch", "expected"), [(True, True), (False, False)])
def test_ingest_keeps_a_wall_clock_origin(tmp_path: Path, epoch: bool,
                                          expected: bool) -> None:
    """A recording on a wall clock (Unix epoch ns) keeps its start in the manifest; one
    on a device clock (seconds since the page loaded) has none."""
    mesh_file = tmp_path / "cell.obj"
    write_device_portal_obj(mesh_file, [cube(1.0, (0.0, 1.0, -2.0))])
    n = 4
    t = (ORIGIN / 1e9 if epoch else 12.5) + np.arange(n) / 60.0
    src = tmp_path / "h.csv"
    write_csv(src, t, None, {"left": hand_values(n, 26)}, names=OPENXR_NAMES,
              time_col="t_ns" if epoch else "t_s", units="mm")
    res = ingest([src, mesh_file], IngestConfig(), tmp_path / "s")
    origin = load_manifest(res.session_dir).clock_origin_ns
    if expected:
        written = int(src.read_text().splitlines()[3].split(",")[0])
        assert origin == written
    else:
        assert origin is None


def test_run_passes_start_time_on(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import hgcli.batch
    from hgcli.cli import app

    seen: dict[str, Any] = {}

    def fake_run_batch(items: list[str], options: Any, **kw: Any) -> dict[str, Any]:
        seen["options"] = options
        return {"ok": True, "inputs": [], "passed": 0, "failed": 0, "seconds": 0.0,
                "jobs": 1, "scheduler": None}

    monkeypatch.setattr(hgcli.batch, "run_batch", fake_run_batch)
    res = CliRunner().invoke(app, ["run", str(tmp_path), "--json", "--start-time",
                                   "2025-12-14T08:20:34.567891Z"])
    assert res.exit_code == 0, res.output
    assert seen["options"].start_ns == 1_765_700_434_567_891_000
