"""``hgcli run``, batches in processes and on Dask, and ``hgcli demo``, on simulated sessions."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from hgcli.batch import RunConfig, RunOptions, run_batch
from hgcli.cli import app

DURATION_S = 0.0  # the scenario's own length
LOOSE = ("--max-tracking-error-m", "1.0")


@pytest.fixture(scope="module")
def sim_session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from hgcli.sim import simulate
    from hgcli.sim.config import SimulateConfig

    out = tmp_path_factory.mktemp("sim") / "cell_a"
    return simulate(SimulateConfig(duration_s=DURATION_S, seed_rng=3), out)


def _tree_digest(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def _run(*args: str) -> Any:
    return CliRunner().invoke(app, list(args))


def test_run_one_session_every_stage_and_output(sim_session: Path, tmp_path: Path) -> None:
    before = _tree_digest(sim_session)
    # the tracking gate is the guide stage's business; here it is wide open
    res = _run("run", str(sim_session), "--out", str(tmp_path / "out"), "--json",
               *LOOSE)
    assert res.exit_code == 0, res.output
    report = json.loads(res.stdout)
    assert report["ok"] and report["passed"] == 1 and report["jobs"] == 1
    s = report["sessions"][0]
    assert {k for k, v in s["stages"].items() if v["ok"]} == {
        "ingest", "register", "guide", "export", "replay"}
    assert all(v["seconds"] >= 0 for v in s["stages"].values())
    gates = {g["name"]: g for g in s["gates"]}
    assert gates["registration_rms_m"]["ok"] and gates["registration_rms_m"]["value"] < 0.01
    assert gates["limit_violations"]["value"] == 0
    assert 0.0 < gates["tracking_error_p95_m"]["value"] < 1.0  # the session has ground truth
    work = Path(s["session"])
    assert work.parent == (tmp_path / "out").resolve()
    outputs = s["stages"]["export"]["result"]["outputs"]
    assert {o["format"] for o in outputs} == {"mcap", "rosbag2", "rosbag1"}
    assert all(Path(o["path"]).exists() for o in outputs)
    assert Path(s["stages"]["replay"]["result"]["path"]).is_file()
    assert (work / "registration.toml").is_file() and (work / "trajectory.toml").is_file()
    assert _tree_digest(sim_session) == before  # the input is never changed


def test_parallel_batch_isolates_failures(sim_session: Path, tmp_path: Path) -> None:
    broken = tmp_path / "broken"
    shutil.copytree(sim_session, broken)
    (broken / "session.toml").write_text("schema_version = 1\nthis is not toml = = =\n")
    missing = tmp_path / "missing"
    res = _run("run", str(sim_session), str(broken), str(missing), "--jobs", "2",
               "--no-replay", "--out", str(tmp_path / "out"), "--json", *LOOSE)
    assert res.exit_code == 1
    report = json.loads(res.stdout)
    assert report["jobs"] == 2 and (report["passed"], report["failed"]) == (1, 2)
    by_name = {s["name"]: s for s in report["sessions"]}
    assert [s["name"] for s in report["sessions"]] == ["cell_a", "broken", "missing"]
    assert by_name["cell_a"]["ok"]
    assert "replay" not in by_name["cell_a"]["stages"]
    reg = by_name["broken"]["stages"]["register"]
    assert not reg["ok"] and "not valid TOML" in reg["error"]
    assert "no such file or folder" in by_name["missing"]["stages"]["ingest"]["error"]


def test_quality_gate_fails_the_run(sim_session: Path, tmp_path: Path) -> None:
    res = _run("run", str(sim_session), "--out", str(tmp_path), "--no-replay",
               "--max-rms-m", "0.000001")
    assert res.exit_code == 1
    assert "registration_rms_m" in res.output and "FAIL" in res.output


def test_dask_local_cluster_gives_the_same_report(sim_session: Path, tmp_path: Path) -> None:
    from distributed import LocalCluster

    run_cfg = RunConfig(replay=False, max_tracking_error_m=1.0)
    options = RunOptions(None, run_cfg, str(tmp_path / "dask"))
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                      dashboard_address=None) as cluster:
        report = run_batch([str(sim_session)], options, scheduler=cluster.scheduler_address)
    local = run_batch([str(sim_session)], RunOptions(None, run_cfg, str(tmp_path / "local")))
    assert report["scheduler"] == cluster.scheduler_address and report["ok"]
    got, want = report["sessions"][0], local["sessions"][0]
    assert [g["name"] for g in got["gates"]] == [g["name"] for g in want["gates"]]
    assert [g["ok"] for g in got["gates"]] == [g["ok"] for g in want["gates"]]
    # open3d's threaded steps are not bit-reproducible run to run: the same within 2 %
    assert got["gates"][0]["value"] == pytest.approx(want["gates"][0]["value"], rel=0.02)
    assert got["stages"].keys() == want["stages"].keys()


def test_unreachable_scheduler_is_one_line(sim_session: Path) -> None:
    res = _run("run", str(sim_session), "--scheduler", "tcp://127.0.0.1:1")
    assert res.exit_code == 1 and "cannot reach the Dask scheduler" in res.output


def _write_raw_recording(session: Path, folder: Path) -> dict[str, Any]:
    """The simulated session as raw files: its PLY mesh and an hgcli CSV of the hands."""
    from hgcli.session.model import HAND_JOINTS
    from hgcli.session.store import load_session

    s = load_session(session)
    folder.mkdir()
    shutil.copy(session / "spatial_mesh.ply", folder / "scan.ply")
    cols = ["t_ns"]
    values = [s.hands.t_ns[:, None].astype(np.float64)]
    for h, side in enumerate(("left", "right")):
        for j, joint in enumerate(HAND_JOINTS):
            cols += [f"{side}_{joint}_{a}" for a in "xyz"]
            values.append(s.hands.position[:, h, j].astype(np.float64))
        cols.append(f"{side}_tracked")
        values.append(s.hands.tracked[:, h, None].astype(np.float64))
    table = np.concatenate(values, axis=1)
    lines = ["# units: m", "# frame: rep103", ",".join(cols)]
    lines += [",".join("" if not np.isfinite(v) else (str(int(v)) if k == 0 else f"{v:.6f}")
                       for k, v in enumerate(row)) for row in table]
    (folder / "hands.csv").write_text("\n".join(lines) + "\n")
    seed = s.manifest.seed_base2world
    yaw = float(np.degrees(np.arctan2(seed[1, 0], seed[0, 0])))
    return {"seed": [*map(float, seed[:3, 3]), yaw],
            "joints_at_seed": list(s.manifest.joints_at_seed)}


def test_raw_recording_is_ingested_first(sim_session: Path, tmp_path: Path) -> None:
    ingest_cfg = _write_raw_recording(sim_session, tmp_path / "recording")
    cfg = tmp_path / "hgcli.toml"
    cfg.write_text("[ingest]\n" + "\n".join(f"{k} = {v}" for k, v in ingest_cfg.items()) + "\n")
    res = _run("run", str(tmp_path / "recording"), "--no-replay", "--json")
    assert res.exit_code == 1 and "needs --out" in res.output
    res = _run("run", str(tmp_path / "recording"), "--out", str(tmp_path / "out"),
               "--config", str(cfg), "--no-replay", "--json")
    report = json.loads(res.stdout)
    s = report["sessions"][0]
    assert s["stages"]["ingest"]["ok"] and not s["stages"]["ingest"]["skipped"], s["stages"]
    assert s["stages"]["register"]["ok"] and s["stages"]["export"]["ok"], s["stages"]
    assert (tmp_path / "out" / "recording" / "session.toml").is_file()


def test_demo_runs_on_a_copy_of_the_shipped_session(tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    from hgcli.batch import example_session

    try:
        shipped = example_session()
    except Exception:
        pytest.fail("no example session in sessions/ (the simulate stage ships one)")
    before = _tree_digest(shipped)
    monkeypatch.chdir(tmp_path)
    res = _run("demo")
    assert res.exit_code == 0, res.output
    assert "rerun " in res.output and "ros2 bag play" in res.output
    assert "rosbag play" in res.output
    outs = list(tmp_path.glob("hgcli-demo-*"))
    assert len(outs) == 1 and any(outs[0].rglob("*.rrd")) and any(outs[0].rglob("*.bag"))
    assert _tree_digest(shipped) == before


def test_progress_reaches_the_parent_from_worker_processes(sim_session: Path,
                                                           tmp_path: Path) -> None:
    """Workers report each stage through a queue; two broken copies fail fast at register."""
    items = []
    for name in ("b1", "b2"):
        shutil.copytree(sim_session, tmp_path / name)
        (tmp_path / name / "spatial_mesh.ply").write_bytes(b"ply\nbroken")
        items.append(str(tmp_path / name))
    events: list[tuple[str, str, str]] = []
    report = run_batch(items, RunOptions(None, RunConfig(replay=False), None), jobs=2,
                       progress=lambda *e: events.append(e))
    assert report["failed"] == 2 and report["jobs"] == 2
    assert sorted(events) == sorted([(n, s, st) for n in ("b1", "b2") for s, st in (
        ("ingest", "done"), ("register", "running"), ("register", "failed"))])
    err = report["sessions"][0]["stages"]["register"]["error"]
    assert "spatial_mesh.ply" in err


def test_run_out_folder_not_writable(sim_session: Path, tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    res = _run("run", str(sim_session), "--out", str(blocker / "runs"))
    assert res.exit_code == 1 and "cannot create" in res.output
    assert "Traceback" not in res.output


def test_a_stage_error_keeps_its_config_section_on_screen() -> None:
    """Errors quote config sections in [brackets], which rich would take for markup."""
    from rich.console import Console

    from hgcli.io.tables import run_errors

    report = {"sessions": [{"name": "s1", "gates": [], "stages": {"guide": {
        "ok": False, "error": "[guide] has no key 'base_pose' (known: gain)"}}}]}
    console = Console(record=True, width=200)
    for line in run_errors(report):
        console.print(line)
    assert "s1 guide: [guide] has no key 'base_pose'" in console.export_text()


def test_a_rejected_registration_fails_its_stage_and_base_pose_guides(
        sim_session: Path, tmp_path: Path) -> None:
    """A registration whose verdict failed is a failed stage (not "ok"); the stages it
    stops are listed as not run; ``--base-pose`` guides from a known pose anyway."""
    from hgcli.session.artifacts import load_ground_truth

    strict = tmp_path / "strict.toml"
    strict.write_text("[register]\nmin_fitness = 0.99999\n")
    res = _run("run", str(sim_session), "--out", str(tmp_path / "a"), "--json", "-c",
               str(strict), "--no-replay", *LOOSE)
    assert res.exit_code == 1, res.output
    stages = json.loads(res.stdout)["sessions"][0]["stages"]
    assert not stages["register"]["ok"] and "registration failed" in stages["register"]["error"]
    assert stages["guide"]["skipped"] and stages["export"]["skipped"]
    assert "replay" not in stages
    gt = load_ground_truth(sim_session)
    assert gt is not None
    b2w = gt.robot_base2world
    yaw = float(np.degrees(np.arctan2(b2w[1, 0], b2w[0, 0])))
    pose = ",".join(f"{v:.6f}" for v in (*b2w[:3, 3], yaw))
    res = _run("run", str(sim_session), "--out", str(tmp_path / "b"), "--json", "-c",
               str(strict), "--no-replay", "--base-pose", pose, *LOOSE)
    stages = json.loads(res.stdout)["sessions"][0]["stages"]
    assert not stages["register"]["ok"]
    assert stages["guide"]["ok"] and stages["export"]["ok"], stages
