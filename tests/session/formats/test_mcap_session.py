"""The session MCAP hgcli exports round-trips through ingest, and bad MCAPs fail cleanly."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from hgcli.cli import app
from hgcli.errors import IngestError
from hgcli.io.export import export_session
from hgcli.session.artifacts import GroundTruth, ground_truth_files, load_ground_truth
from hgcli.session.formats import detect
from hgcli.session.ingest import IngestConfig, ingest
from hgcli.session.store import load_session, read_toml
from tests.io.scenario import BASE2WORLD, make_session

runner = CliRunner()
ARRAYS = ("hands/t_ns", "hands/position", "hands/orientation", "hands/radius", "hands/flags",
          "head/t_ns", "head/position", "head/orientation")


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A small guided session with a ground truth, and its exported MCAP."""
    root = tmp_path_factory.mktemp("mcap_session")
    d = make_session(root, "orig", duration_s=1.0)
    gt = GroundTruth(robot_base2world=BASE2WORLD, joint_t_ns=np.arange(5, dtype=np.int64),
                     joint_positions=np.random.default_rng(3).normal(size=(5, 6)),
                     target_hand=1, target_link="link_3", parameters={"scenario": "test"})
    for rel, data in ground_truth_files(gt).items():
        (d / rel).parent.mkdir(parents=True, exist_ok=True)
        (d / rel).write_bytes(data)
    mcap = root / "orig.mcap"
    export_session(d, ["mcap"], out=mcap)
    return d, mcap


def _attachments(mcap: Path) -> dict[str, bytes]:
    from mcap.reader import make_reader

    with mcap.open("rb") as fh:
        return {a.name: a.data for a in make_reader(fh).iter_attachments()}


def test_export_attaches_the_session_files(exported: tuple[Path, Path]) -> None:
    d, mcap = exported
    from mcap.reader import make_reader

    att = _attachments(mcap)
    expected = {"session.toml", "spatial_mesh.ply", "ground_truth.toml",
                "ground_truth/joint_t_ns.npy", "ground_truth/joint_positions.npy",
                *(f"{a}.npy" for a in ARRAYS)}
    assert set(att) == {f"hgcli-session/{rel}" for rel in expected}
    for rel in expected:  # each attachment is the session's file, byte for byte
        assert att[f"hgcli-session/{rel}"] == (d / rel).read_bytes(), rel
    with mcap.open("rb") as fh:
        meta = {m.name: m.metadata for m in make_reader(fh).iter_metadata()}
    assert meta["hgcli"]["session_schema_version"] == "1"
    assert meta["hgcli"]["hgcli_version"]


def test_round_trip_through_the_cli(exported: tuple[Path, Path], tmp_path: Path) -> None:
    d, mcap = exported
    assert detect(mcap).name == "mcap-session"
    out = tmp_path / "back"
    res = runner.invoke(app, ["ingest", str(mcap), "--out", str(out)])
    assert res.exit_code == 0, res.output
    for rel in ("spatial_mesh.ply", *(f"{a}.npy" for a in ARRAYS), "ground_truth.toml",
                "ground_truth/joint_t_ns.npy", "ground_truth/joint_positions.npy"):
        assert (out / rel).read_bytes() == (d / rel).read_bytes(), rel
    a, b = load_session(d, mmap=False), load_session(out, mmap=False)
    for group in ("hands", "head"):
        for key in vars(getattr(a, group)):
            x, y = getattr(getattr(a, group), key), getattr(getattr(b, group), key)
            assert x.dtype == y.dtype and x.tobytes() == y.tobytes(), (group, key)
    ma, mb = a.manifest, b.manifest
    for field in ("name", "robot", "joint_names", "joints_at_seed", "hand_rate_hz",
                  "head_rate_hz", "warnings", "schema_version"):
        assert getattr(ma, field) == getattr(mb, field), field
    # The seed is stored as position + quaternion: equal to the last bit or two.
    np.testing.assert_allclose(mb.seed_base2world, ma.seed_base2world, rtol=0, atol=1e-12)
    (src,) = mb.sources
    assert src.format == "mcap-session"
    assert src.sha256 == hashlib.sha256(mcap.read_bytes()).hexdigest()
    gt = load_ground_truth(out)
    assert gt is not None and gt.target_link == "link_3"
    assert read_toml(out / "ingest.toml", "config")["ingest"]["robot"] == "kr5_arc"


def test_user_seed_and_name_override_the_embedded(exported: tuple[Path, Path],
                                                  tmp_path: Path) -> None:
    _, mcap = exported
    cfg = IngestConfig(seed=(0.5, 0.25, 0.0, 90.0), name="renamed")
    m = ingest([mcap], cfg, tmp_path / "o").manifest
    assert m.name == "renamed"
    np.testing.assert_allclose(m.seed_base2world[:3, 3], [0.5, 0.25, 0.0])
    np.testing.assert_allclose(m.seed_base2world[:2, 0], [0.0, 1.0], atol=1e-12)


def _mcap_without_session(path: Path) -> None:
    from mcap.writer import Writer

    with path.open("wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="test")
        w.add_attachment(create_time=0, log_time=0, name="notes.txt", media_type="text/plain",
                         data=b"hello")
        w.finish()


def _tamper(mcap: Path, out: Path, rel: str) -> None:
    """Rewrite ``mcap`` with one byte of attachment ``rel`` flipped (valid MCAP CRCs)."""
    from mcap.writer import Writer

    with out.open("wb") as fh:
        w = Writer(fh)
        w.start(profile="ros2", library="test")
        for name, data in _attachments(mcap).items():
            body = data[:-1] + bytes([data[-1] ^ 0x01]) if name == f"hgcli-session/{rel}" else data
            w.add_attachment(create_time=0, log_time=0, name=name,
                             media_type="application/octet-stream", data=body)
        w.finish()


@pytest.mark.parametrize("case", ["no-session", "truncated", "checksum", "cut-header"])
def test_bad_mcaps_fail_with_one_line(exported: tuple[Path, Path], tmp_path: Path,
                                      case: str) -> None:
    _, mcap = exported
    bad = tmp_path / "bad.mcap"
    if case == "no-session":
        _mcap_without_session(bad)
        expect = "not an hgcli session MCAP: it has no hgcli-session attachments"
    elif case == "truncated":
        bad.write_bytes(mcap.read_bytes()[: mcap.stat().st_size * 2 // 3])
        expect = "truncated or corrupt MCAP"
    elif case == "cut-header":
        bad.write_bytes(mcap.read_bytes()[:20])
        expect = "truncated or corrupt MCAP"
    else:
        _tamper(mcap, bad, "hands/position.npy")
        expect = "attachment hgcli-session/hands/position.npy fails its checksum"
    out = tmp_path / "out"
    res = runner.invoke(app, ["ingest", str(bad), "--out", str(out)])
    assert res.exit_code == 1, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and expect in lines[0], res.output
    assert str(bad) in lines[0]
    assert not out.exists()
    with pytest.raises(IngestError):
        ingest([bad], IngestConfig(), tmp_path / "out2")
    assert not (tmp_path / "out2").exists()


def test_cuts_and_flips_never_escape(exported: tuple[Path, Path], tmp_path: Path) -> None:
    """Damaged copies either fail with an IngestError or give the session back intact."""
    d, mcap = exported
    data = mcap.read_bytes()
    rng = np.random.default_rng(11)
    variants = [data[:int(k)] for k in rng.integers(8, len(data), 8)]
    for pos in rng.integers(0, len(data), 8):
        flipped = bytearray(data)
        flipped[int(pos)] ^= 0x10
        variants.append(bytes(flipped))
    original = (d / "hands/position.npy").read_bytes()
    for k, v in enumerate(variants):
        src = tmp_path / f"v{k}.mcap"
        src.write_bytes(v)
        try:
            res = ingest([src], IngestConfig(), tmp_path / f"o{k}")
        except IngestError as err:
            assert "\n" not in str(err) and str(src) in str(err)
            assert not (tmp_path / f"o{k}").exists()
        else:
            assert (res.session_dir / "hands/position.npy").read_bytes() == original
