"""The documented CSV layout: units and frame from the header comments, OpenXR or WebXR
joint names, empty cells as not-valid, joint sets checked, errors naming the line."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hgcli.errors import IngestError
from hgcli.frames import quat_xyzw_to_matrix
from hgcli.session.formats import detect
from hgcli.session.ingest import IngestConfig, ingest
from hgcli.session.model import HAND_JOINTS, POSITION_TRACKED, POSITION_VALID
from hgcli.session.store import load_session
from tests.session.formats.conftest import UNITY2WORLD, YUP2WORLD
from tests.session.formats.headset_writers import OPENXR_NAMES, WEBXR_NAMES, write_csv


def hand_values(n: int, joints: int, seed: int = 3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    out = np.zeros((n, joints, 8))
    out[..., 0:3] = rng.uniform(-300, 300, (n, joints, 3)).round(3)
    q = rng.normal(size=(n, joints, 4))
    out[..., 3:7] = q / np.linalg.norm(q, axis=-1, keepdims=True)
    out[..., 7] = rng.uniform(5, 20, (n, joints))
    return out


def test_openxr_names_mm_unity(tmp_path: Path, mesh_file: Path) -> None:
    n = 8
    left, right = hand_values(n, 26), hand_values(n, 26, seed=4)
    right[2:4] = np.nan  # right hand lost: empty cells
    left[5, 10, 0:3] = np.nan  # one joint lost
    head = np.zeros((n, 7))
    head[:, 0:3] = [100.0, 1600.0, 200.0]
    head[:, 6] = 1.0
    src = tmp_path / "hands.csv"
    write_csv(src, np.arange(n) / 30.0, head, {"left": left, "right": right}, units="mm",
              frame="unity")
    assert detect(src).name == "csv"
    s = load_session(ingest([src, mesh_file], IngestConfig(), tmp_path / "s").session_dir)
    ok = np.isfinite(left[..., 0])
    np.testing.assert_allclose(s.hands.position[:, 0][ok],
                               (left[..., 0:3][ok] * 1e-3) @ UNITY2WORLD.T, atol=1e-6)
    assert np.all(np.isnan(s.hands.position[5, 0, 10])) and s.hands.flags[5, 0, 10] == 0
    assert s.hands.flags[5, 0, 11] & (POSITION_VALID | POSITION_TRACKED)
    assert not s.hands.tracked[2:4, 1].any() and s.hands.tracked[4:, 1].all()
    # Unity is a mirror: the rotation maps as C R C^T (a proper rotation again).
    r_src = quat_xyzw_to_matrix(left[0, :, 3:7])
    np.testing.assert_allclose(quat_xyzw_to_matrix(s.hands.orientation[0, 0]),
                               UNITY2WORLD @ r_src @ UNITY2WORLD.T, atol=1e-6)
    np.testing.assert_allclose(s.hands.radius[0, 0], left[0, :, 7] * 1e-3, atol=1e-7)
    np.testing.assert_allclose(s.head.position, np.tile([0.2, -0.1, 1.6], (n, 1)), atol=1e-6)
    np.testing.assert_array_equal(s.hands.t_ns, np.rint(np.arange(n) / 30.0 * 1e9))


def test_webxr_names_derive_palm_and_ns_time(tmp_path: Path, mesh_file: Path) -> None:
    n = 4
    left = hand_values(n, 25)
    left[..., [0, 1, 2, 7]] *= 1e-3
    src = tmp_path / "webxr.csv"
    write_csv(src, 1.7e9 + np.arange(n) / 60.0, None, {"left": left}, names=WEBXR_NAMES,
              time_col="t_ns")
    s = load_session(ingest([src, mesh_file], IngestConfig(), tmp_path / "s").session_dir)
    mm, mp = HAND_JOINTS.index("middle_metacarpal"), HAND_JOINTS.index("middle_proximal")
    np.testing.assert_allclose(s.hands.position[:, 0, 1:], left[..., 0:3] @ YUP2WORLD.T,
                               atol=1e-6)
    np.testing.assert_allclose(s.hands.position[:, 0, 0],
                               0.5 * (s.hands.position[:, 0, mm] + s.hands.position[:, 0, mp]),
                               atol=1e-6)
    assert not s.hands.tracked[:, 1].any()  # no right-hand columns: never tracked
    # An epoch clock in ns (beyond float64's integers) is read exactly.
    written = np.array([int(r.split(",")[0]) for r in src.read_text().splitlines()[3:]])
    assert written[0] > 2**53
    np.testing.assert_array_equal(s.hands.t_ns, written - written[0])


def test_joint_count_fitting_no_set_names_line(tmp_path: Path, mesh_file: Path) -> None:
    src = tmp_path / "mp.csv"
    write_csv(src, np.arange(3) / 30.0, None, {"left": hand_values(3, 21)},
              names=tuple(f"j{k}" for k in range(21)))
    with pytest.raises(IngestError, match=r"mp\.csv: left hand has 21 joints, which fits no "
                                          r"known set .* at line 3"):
        ingest([src, mesh_file], IngestConfig(), tmp_path / "s")


def test_bad_cell_and_ragged_row_name_line(tmp_path: Path, mesh_file: Path) -> None:
    src = tmp_path / "h.csv"
    write_csv(src, np.arange(4) / 30.0, None, {"right": hand_values(4, 26)}, names=OPENXR_NAMES)
    lines = src.read_text().splitlines()
    bad = lines.copy()
    bad[5] = bad[5].replace(",", ",x", 1)
    src.write_text("\n".join(bad))
    with pytest.raises(IngestError, match=r"h\.csv: cell .* is not a number at line 6"):
        ingest([src, mesh_file], IngestConfig(), tmp_path / "s")
    bad = lines.copy()
    bad[4] = bad[4] + ",1.0"
    src.write_text("\n".join(bad))
    with pytest.raises(IngestError, match=r"row has 210 cells, the header 209 at line 5"):
        ingest([src, mesh_file], IngestConfig(), tmp_path / "s")


MRTK_NAMES = ("Palm", "Wrist", "ThumbMetacarpalJoint", "ThumbProximalJoint", "ThumbDistalJoint",
              "ThumbTip", *(f"{f}{p}" for f in ("Index", "Middle", "Ring", "Pinky")
                            for p in ("Metacarpal", "Knuckle", "MiddleJoint", "DistalJoint",
                                      "Tip")))


def test_mrtk_names_map_to_openxr(tmp_path: Path, mesh_file: Path) -> None:
    # MRTK_NAMES[k] is OpenXR joint k (Knuckle = proximal, MiddleJoint = intermediate);
    # the columns are written shuffled: joints are found by name, not by position.
    left = hand_values(3, 26)
    left[..., [0, 1, 2, 7]] *= 1e-3
    order = np.random.default_rng(8).permutation(26)
    src = tmp_path / "mrtk.csv"
    write_csv(src, np.arange(3) / 30.0, None, {"left": left[:, order]},
              names=tuple(MRTK_NAMES[k] for k in order), frame="unity")
    s = load_session(ingest([src, mesh_file], IngestConfig(), tmp_path / "s").session_dir)
    np.testing.assert_allclose(s.hands.position[:, 0], left[..., 0:3] @ UNITY2WORLD.T,
                               atol=1e-6)
