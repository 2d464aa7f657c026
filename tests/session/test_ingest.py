"""Ingest orchestration and the command: seed, robot and joints, duplicates and dropouts,
sources with their SHA-256, and bad input through the CLI (one line, exit code, nothing
written)."""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from hgcli.cli import app
from hgcli.errors import ConfigError, IngestError
from hgcli.session.ingest import IngestConfig, ingest
from hgcli.session.store import load_session, read_toml
from tests.session.formats.conftest import cube
from tests.session.formats.headset_writers import write_device_portal_obj, write_hl2ss_si

runner = CliRunner()


def hl2ss_file(path: Path, n: int = 30, ticks: np.ndarray | None = None,
               valid: np.ndarray | None = None) -> Path:
    joints = np.zeros((n, 2, 26, 8))
    joints[..., 3] = 1.0
    joints[..., 4:7] = np.array([0.2, 1.1, -0.5])
    joints[..., 7] = 0.01
    head = np.tile([0.0, 1.6, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0], (n, 1))
    write_hl2ss_si(path, np.arange(n) * 333_333 if ticks is None else ticks,
                   np.full(n, 0xF) if valid is None else valid, head, np.zeros((n, 6)),
                   joints, np.zeros((n, 2, 26)))
    return path


@pytest.fixture
def files(tmp_path: Path) -> list[Path]:
    mesh = tmp_path / "cell.obj"
    write_device_portal_obj(mesh, [cube(1.0, (0.0, 0.5, -2.0))])
    return [hl2ss_file(tmp_path / "si.bin"), mesh]


def test_seed_robot_joints_and_sources(tmp_path: Path, files: list[Path]) -> None:
    cfg = IngestConfig(seed=(1.0, 2.0, 0.1, 90.0), joints_at_seed=(0, -90, 90, 0, 45, 0),
                       joints_in_degrees=True)
    result = ingest(files, cfg, tmp_path / "s")
    m = load_session(result.session_dir).manifest
    want = np.array([[0.0, -1.0, 0.0, 1.0], [1.0, 0.0, 0.0, 2.0], [0.0, 0.0, 1.0, 0.1],
                     [0.0, 0.0, 0.0, 1.0]])
    np.testing.assert_allclose(m.seed_base2world, want, atol=1e-12)
    assert m.robot == "kr5_arc"
    assert m.joint_names == tuple(f"joint_a{i}" for i in range(1, 7))
    np.testing.assert_allclose(m.joints_at_seed, np.radians([0, -90, 90, 0, 45, 0]))
    for src, f in zip(m.sources, files, strict=True):
        assert src.sha256 == hashlib.sha256(f.read_bytes()).hexdigest()
    assert [s.format for s in m.sources] == ["hl2ss", "device-portal-obj"]
    written = read_toml(tmp_path / "s" / "ingest.toml", "config")["ingest"]
    assert written["seed"] == [1.0, 2.0, 0.1, 90.0]


def test_seed_file_in_headset_frame(tmp_path: Path, files: list[Path]) -> None:
    seed = tmp_path / "seed.toml"
    # Logged by a y-up app: 1 m ahead (-z) and 0.5 m left (-x), turned 90 deg about +y.
    seed.write_text('frame = "yup_rh"\nposition = [-0.5, 0.0, -1.0]\n'
                    f"orientation_xyzw = [0.0, {math.sin(math.pi / 4)}, 0.0, "
                    f"{math.cos(math.pi / 4)}]\n")
    m = ingest(files, IngestConfig(seed_file=str(seed)), tmp_path / "s").manifest
    np.testing.assert_allclose(m.seed_base2world[:3, 3], [1.0, 0.5, 0.0], atol=1e-12)
    # A turn about headset +y (up) is a turn about world +z (up), same sense.
    np.testing.assert_allclose(m.seed_base2world[:3, :3],
                               [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)


def test_few_duplicates_dropped_many_fatal(tmp_path: Path, files: list[Path]) -> None:
    ticks = np.arange(30) * 333_333
    ticks[10] = ticks[9]
    hl2ss_file(tmp_path / "dup.bin", ticks=ticks)
    result = ingest([tmp_path / "dup.bin", files[1]], IngestConfig(max_duplicate_share=0.05),
                    tmp_path / "s")
    assert result.summary["hands"]["duplicates_dropped"] == 1
    assert len(load_session(result.session_dir).hands) == 29
    assert any("repeated time stamp" in w for w in result.manifest.warnings)
    with pytest.raises(IngestError, match=r"1 of 30 hand samples repeat .*duplicate frames"):
        ingest([tmp_path / "dup.bin", files[1]], IngestConfig(max_duplicate_share=0.01),
               tmp_path / "t")
    assert not (tmp_path / "t").exists()


def test_dropouts_counted_and_long_ones_warned(tmp_path: Path, files: list[Path]) -> None:
    valid = np.full(30, 0xF)
    valid[5:7] = 0x1 | 0x8  # left lost for 2 frames (0.1 s)
    valid[12:25] = 0x1 | 0x4  # right lost for 13 frames: 14 intervals without it
    hl2ss_file(tmp_path / "drop.bin", valid=valid)
    result = ingest([tmp_path / "drop.bin", files[1]], IngestConfig(long_dropout_s=0.4),
                    tmp_path / "s")
    left, right = result.summary["hands"]["per_hand"]
    assert left["dropout_share"] == pytest.approx(2 / 30)
    assert left["dropouts"] == 1 and left["longest_dropout_s"] == pytest.approx(0.1, abs=1e-6)
    assert right["longest_dropout_s"] == pytest.approx(14 * 0.0333333, abs=1e-6)
    warned = [w for w in result.manifest.warnings if "dropout" in w]
    assert len(warned) == 1 and "right hand" in warned[0]


def test_two_hand_sources_and_existing_out(tmp_path: Path, files: list[Path]) -> None:
    other = hl2ss_file(tmp_path / "other.bin")
    with pytest.raises(IngestError, match="more than one input holds hands"):
        ingest([*files, other], IngestConfig(), tmp_path / "s")
    ingest(files, IngestConfig(), tmp_path / "s")
    with pytest.raises(IngestError, match="already exists"):
        ingest(files, IngestConfig(), tmp_path / "s")
    ingest(files, IngestConfig(seed=(0, 0, 0, 10)), tmp_path / "s", overwrite=True)
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_config_checks() -> None:
    with pytest.raises(ConfigError, match="seed takes 4 values"):
        IngestConfig(seed=(1.0, 2.0)).validate()


# ---- through the command line ---------------------------------------------------------
def test_cli_json_summary(tmp_path: Path, files: list[Path]) -> None:
    out = tmp_path / "s"
    res = runner.invoke(app, ["ingest", *map(str, files), "--out", str(out), "--seed",
                              "0.5,0,0,30", "--joints", "0,-1.57,1.57,0,0,0", "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.output)
    assert doc["hands"]["frames"] == 30
    assert doc["mesh"]["faces"] == 12 and doc["mesh"]["parts"] == 1
    assert doc["seed"]["yaw_deg"] == pytest.approx(30.0)
    assert doc["duration_s"] == pytest.approx(29 * 0.0333333, abs=1e-6)
    res = runner.invoke(app, ["ingest", *map(str, files), "--out", str(out)])
    assert res.exit_code == 1 and "already exists" in res.output
    res = runner.invoke(app, ["ingest", *map(str, files), "--out", str(out), "--force"])
    assert res.exit_code == 0 and "hand frames" in res.output


def test_cli_bad_inputs_one_line_exit_1(tmp_path: Path, files: list[Path]) -> None:
    bad = tmp_path / "bad.bin"
    bad.write_bytes(b"HL2SSX99" + files[0].read_bytes()[8:])
    out = tmp_path / "s"
    res = runner.invoke(app, ["ingest", str(bad), str(files[1]), "--out", str(out),
                              "--format", "bad.bin=hl2ss"])
    assert res.exit_code == 1
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and "wrong magic" in lines[0] and "at byte 0" in lines[0]
    assert "Traceback" not in res.output
    res = runner.invoke(app, ["ingest", *map(str, files), "--out", str(out), "--joints",
                              "0,0,0"])
    assert res.exit_code == 1
    assert "robot 'kr5_arc' has 6 joints" in res.output and "got 3 values" in res.output
    assert not out.exists()


def test_cli_usage_errors_and_formats(tmp_path: Path, files: list[Path]) -> None:
    res = runner.invoke(app, ["ingest", *map(str, files), "--out", str(tmp_path / "s"),
                              "--seed", "1,2,3"])
    assert res.exit_code == 2 and "--seed takes x,y,z,yaw" in res.output
    res = runner.invoke(app, ["ingest", str(files[0])])
    assert res.exit_code == 2
    res = runner.invoke(app, ["ingest", "--list-formats", "--json"])
    assert res.exit_code == 0
    names = [f["name"] for f in json.loads(res.output)]
    assert names == ["mcap-session", "hl2ss", "device-portal-obj", "webxr-iwer", "quest-room",
                     "csv", "mesh"]


def test_cli_per_file_units_and_frame(tmp_path: Path, files: list[Path]) -> None:
    # The mesh in centimetres and z up, the hands as recorded (m, y up).
    mesh = tmp_path / "cm.obj"
    write_device_portal_obj(mesh, [cube(100.0, (0.0, 0.0, 50.0))])
    out = tmp_path / "s"
    res = runner.invoke(app, ["ingest", str(files[0]), str(mesh), "--out", str(out),
                              "--units", "cm.obj=cm", "--up-axis", "cm.obj=z", "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.output)
    np.testing.assert_allclose(doc["mesh"]["bounds_min"], [-0.5, -0.5, 0.0], atol=1e-9)
    np.testing.assert_allclose(doc["mesh"]["bounds_max"], [0.5, 0.5, 1.0], atol=1e-9)
    hands = load_session(out).hands
    np.testing.assert_allclose(hands.position[0, 0, 0], [0.5, -0.2, 1.1], atol=1e-6)
    res = runner.invoke(app, ["ingest", str(files[0]), str(mesh), "--out", str(out),
                              "--units", "other.obj=cm"])
    assert res.exit_code == 2 and "is not one of the FILES" in res.output


def test_joint_limits_and_json_seed_file(tmp_path: Path, files: list[Path]) -> None:
    with pytest.raises(IngestError, match=r"joint_a2 = 3\.1 is outside its limits"):
        ingest(files, IngestConfig(joints_at_seed=(0, 3.1, 0, 0, 0, 0)), tmp_path / "s")
    seed = tmp_path / "seed.json"
    seed.write_text(json.dumps({"seed": {"matrix": [[0, -1, 0, 2], [1, 0, 0, 3], [0, 0, 1, 0],
                                                    [0, 0, 0, 1]]}}))
    m = ingest(files, IngestConfig(seed_file=str(seed)), tmp_path / "s").manifest
    np.testing.assert_allclose(m.seed_base2world[:2, 3], [2.0, 3.0])
    assert math.degrees(math.atan2(m.seed_base2world[1, 0], m.seed_base2world[0, 0])) == \
        pytest.approx(90.0)
    seed.write_text('{"position": [0, 0]}')
    with pytest.raises(IngestError, match=r"seed\.json: seed file is malformed"):
        ingest(files, IngestConfig(seed_file=str(seed)), tmp_path / "t")


def test_cli_config_section_and_override(tmp_path: Path, files: list[Path]) -> None:
    cfg = tmp_path / "hgcli.toml"
    cfg.write_text('[ingest]\nseed = [1.0, 0.0, 0.0, 45.0]\nname = "from-config"\n'
                   "long_dropout_s = 0.2\n")
    out = tmp_path / "s"
    res = runner.invoke(app, ["ingest", *map(str, files), "--out", str(out), "-c", str(cfg),
                              "--seed", "2,0,0,0", "--json"])
    assert res.exit_code == 0, res.output
    m = load_session(out).manifest
    assert m.name == "from-config"
    np.testing.assert_allclose(m.seed_base2world[:3, 3], [2.0, 0.0, 0.0])
    assert read_toml(out / "ingest.toml", "config")["ingest"]["long_dropout_s"] == 0.2
    cfg.write_text("[ingest]\nunknown_key = 1\n")
    res = runner.invoke(app, ["ingest", *map(str, files), "--out", str(tmp_path / "t"), "-c",
                              str(cfg)])
    # (the CLI prints through rich, which currently swallows the '[ingest]' prefix as markup)
    assert res.exit_code == 1 and "has no key 'unknown_key'" in res.output
