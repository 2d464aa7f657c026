"""hl2ss spatial input: a file written packet by packet from the published layout reads back
to the known poses, converted to REP-103, validity and accuracy turned into flags."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hgcli.errors import IngestError
from hgcli.frames import quat_xyzw_to_matrix
from hgcli.session.formats import detect
from hgcli.session.ingest import IngestConfig, ingest
from hgcli.session.model import ALL_VALID, ORIENTATION_VALID, POSITION_VALID
from hgcli.session.store import load_session
from tests.session.formats.conftest import YUP2WORLD
from tests.session.formats.headset_writers import write_hl2ss_si


def recording(n: int = 12, seed: int = 1) -> dict[str, np.ndarray]:
    """Known spatial-input packets in the headset frame (y up)."""
    rng = np.random.default_rng(seed)
    ticks = 133_000_000_000 + np.arange(n, dtype=np.int64) * 166_667  # 60 Hz in 100 ns
    valid = np.full(n, 0xF, np.int64)
    valid[3] = 0x1 | 0x8  # left hand lost
    valid[4] = 0x4 | 0x8  # head lost
    head = np.zeros((n, 9))
    head[:, 0:3] = rng.uniform(-1, 1, (n, 3)) + np.array([0.0, 1.6, 0.0])
    fwd = rng.normal(size=(n, 3))
    fwd /= np.linalg.norm(fwd, axis=1, keepdims=True)
    up = np.cross(fwd, rng.normal(size=(n, 3)))
    up /= np.linalg.norm(up, axis=1, keepdims=True)
    head[:, 3:6] = fwd
    head[:, 6:9] = up
    joints = np.zeros((n, 2, 26, 8))
    q = rng.normal(size=(n, 2, 26, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    joints[..., 0:4] = q
    joints[..., 4:7] = rng.uniform(-0.5, 0.5, (n, 2, 26, 3)) + np.array([0.0, 1.2, -0.4])
    joints[..., 7] = rng.uniform(0.005, 0.02, (n, 2, 26))
    accuracy = np.zeros((n, 2, 26), np.int64)
    accuracy[5, 1, 10] = 1  # right index tip approximate
    return {"ticks": ticks, "valid": valid, "head": head, "eye": rng.normal(size=(n, 6)),
            "joints": joints, "accuracy": accuracy}


def write(path: Path, rec: dict[str, np.ndarray], **kw: object) -> Path:
    write_hl2ss_si(path, rec["ticks"], rec["valid"], rec["head"], rec["eye"], rec["joints"],
                   rec["accuracy"], **kw)  # type: ignore[arg-type]
    return path


def test_known_poses_after_conversion(tmp_path: Path, mesh_file: Path) -> None:
    rec = recording()
    src = write(tmp_path / "si.bin", rec, user=b"user data the reader must skip")
    assert detect(src).name == "hl2ss"
    result = ingest([src, mesh_file], IngestConfig(), tmp_path / "s")
    s = load_session(result.session_dir)
    hands, head = s.hands, s.head
    assert np.array_equal(hands.t_ns, (rec["ticks"] - rec["ticks"][0]) * 100)
    valid = rec["valid"]
    for h, bit in ((0, 0x4), (1, 0x8)):
        on = (valid & bit) != 0
        want = rec["joints"][on, h, :, 4:7] @ YUP2WORLD.T
        np.testing.assert_allclose(hands.position[on, h], want, atol=1e-6)
        assert np.all(np.isnan(hands.position[~on, h]))
        assert np.all(hands.flags[~on, h] == 0)
        assert not hands.tracked[~on, h].any()
        # Orientation: the rotation C R C^T, compared as matrices (sign-free).
        r_src = quat_xyzw_to_matrix(rec["joints"][on, h, :, 0:4])
        r_want = YUP2WORLD @ r_src @ YUP2WORLD.T
        np.testing.assert_allclose(quat_xyzw_to_matrix(hands.orientation[on, h]), r_want,
                                   atol=1e-6)
        np.testing.assert_allclose(hands.radius[on, h], rec["joints"][on, h, :, 7], atol=1e-7)
    assert hands.flags[5, 1, 10] == POSITION_VALID | ORIENTATION_VALID
    assert hands.flags[5, 1, 9] == ALL_VALID
    # Head: sample 4 had no head pose; forward is the head's +x in REP-103, up its +z.
    keep = (valid & 0x1) != 0
    assert np.array_equal(head.t_ns, (rec["ticks"][keep] - rec["ticks"][0]) * 100)
    np.testing.assert_allclose(head.position, rec["head"][keep, 0:3] @ YUP2WORLD.T, atol=1e-6)
    r = quat_xyzw_to_matrix(head.orientation)
    np.testing.assert_allclose(r[:, :, 0], rec["head"][keep, 3:6] @ YUP2WORLD.T, atol=1e-6)
    np.testing.assert_allclose(r[:, :, 2], rec["head"][keep, 6:9] @ YUP2WORLD.T, atol=1e-6)
    assert result.summary["hands"]["rate_hz"] == pytest.approx(60.0, rel=1e-3)
    assert result.summary["hands"]["per_hand"][0]["dropout_share"] == pytest.approx(1 / 12)


@pytest.mark.parametrize("magic", [b"V02HL2SS", b"X38HL2SS"])
def test_older_magics_read(tmp_path: Path, mesh_file: Path, magic: bytes) -> None:
    rec = recording(6)
    src = write(tmp_path / "old.bin", rec, magic=magic)
    s = load_session(ingest([src, mesh_file], IngestConfig(), tmp_path / "s").session_dir)
    assert len(s.hands) == 6


def test_wrong_magic_names_file_and_offset(tmp_path: Path, mesh_file: Path) -> None:
    src = write(tmp_path / "bad.bin", recording(6), magic=b"HL2SSV99")
    with pytest.raises(IngestError, match=r"bad\.bin: wrong magic .* at byte 0"):
        ingest([src, mesh_file], IngestConfig(format="hl2ss"), tmp_path / "s")
    assert not (tmp_path / "s").exists()


def test_truncated_last_packet(tmp_path: Path, mesh_file: Path) -> None:
    src = write(tmp_path / "cut.bin", recording(6))
    data = src.read_bytes()
    src.write_bytes(data[:-100])
    with pytest.raises(IngestError, match=r"truncated: the last packet has 1848 of 1948 bytes "
                                          r"at byte 9754"):
        ingest([src, mesh_file], IngestConfig(), tmp_path / "s")


def test_backwards_time_names_packet_offset(tmp_path: Path, mesh_file: Path) -> None:
    rec = recording(6)
    rec["ticks"][3] = rec["ticks"][1]
    src = write(tmp_path / "back.bin", rec)
    with pytest.raises(IngestError, match=rf"time goes backwards .* at byte {14 + 3 * 1948}"):
        ingest([src, mesh_file], IngestConfig(), tmp_path / "s")


def test_absurd_coordinate_names_packet(tmp_path: Path, mesh_file: Path) -> None:
    rec = recording(6)
    rec["joints"][2, 0, 7, 4] = 250.0
    src = write(tmp_path / "far.bin", rec)
    with pytest.raises(IngestError, match=rf"250 m .* beyond 100 m, at byte {14 + 2 * 1948}"):
        ingest([src, mesh_file], IngestConfig(), tmp_path / "s")


def test_nan_in_valid_hand_is_an_error_but_not_in_invalid(tmp_path: Path,
                                                          mesh_file: Path) -> None:
    rec = recording(6)
    rec["joints"][3, 0, 2, 4] = np.nan  # left hand is invalid in packet 3: fine
    ingest([write(tmp_path / "ok.bin", rec), mesh_file], IngestConfig(), tmp_path / "a")
    rec["joints"][2, 0, 2, 4] = np.nan
    with pytest.raises(IngestError, match=rf"NaN or infinite at byte {14 + 2 * 1948}"):
        ingest([write(tmp_path / "nan.bin", rec), mesh_file], IngestConfig(), tmp_path / "b")


def test_error_place_beyond_the_first_chunk(tmp_path: Path, mesh_file: Path,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    # Normalisation works in chunks of frames: the place must still be the file's.
    import hgcli.session.normalise as normalise_module

    monkeypatch.setattr(normalise_module, "CHUNK_FRAMES", 16)
    rec = recording(60)
    rec["joints"][50, 1, 3, 5] = -1e5
    src = write(tmp_path / "long.bin", rec)
    with pytest.raises(IngestError, match=rf"beyond 100 m, at byte {14 + 50 * 1948}"):
        ingest([src, mesh_file], IngestConfig(), tmp_path / "s")
    rec["joints"][50, 1, 3, 5] = 0.0
    rec["joints"][40, 0, 3, 0:4] = 0.0
    src = write(tmp_path / "long.bin", rec)
    with pytest.raises(IngestError, match=rf"not a unit quaternion at byte {14 + 40 * 1948}"):
        ingest([src, mesh_file], IngestConfig(), tmp_path / "s")


def test_oddities_are_warnings(tmp_path: Path, mesh_file: Path) -> None:
    rec = recording(6)
    rec["valid"][2] |= 0x30  # bits this layout does not define
    src = write(tmp_path / "odd.bin", rec, port=3811)
    result = ingest([src, mesh_file], IngestConfig(), tmp_path / "s")
    warned = " | ".join(result.manifest.warnings)
    assert "1 packets set unknown validity bits" in warned
    assert "header names port 3811, not spatial input (3812)" in warned
    assert len(load_session(result.session_dir).hands) == 6
