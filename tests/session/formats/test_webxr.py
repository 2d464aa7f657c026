"""IWER ActionRecorder captures: joints relative to the target ray come out in the world
(target ray * joint, then REP-103), mapped to OpenXR with the palm derived; frames missing
an input leave that hand untracked."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hgcli.errors import IngestError
from hgcli.session.formats import detect
from hgcli.session.ingest import IngestConfig, ingest
from hgcli.session.model import ALL_VALID, HAND_JOINTS
from hgcli.session.store import load_session
from tests.session.formats.conftest import YUP2WORLD
from tests.session.formats.headset_writers import iwer_frame, iwer_schema, write_iwer


def rounded_unit_quats(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    q = rng.normal(size=(*shape, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return np.round(q, 3)


def capture(n: int = 6, seed: int = 2) -> tuple[list, list, dict[str, np.ndarray]]:
    rng = np.random.default_rng(seed)
    t_ms = 1000.0 + np.arange(n) * 16.7
    head = np.concatenate([np.round(rng.uniform(-1, 1, (n, 3)), 3),
                           rounded_unit_quats(rng, (n,))], axis=1)
    rays = np.concatenate([np.round(rng.uniform(-1, 1, (n, 2, 3)), 3),
                           rounded_unit_quats(rng, (n, 2))], axis=-1)
    joints = np.zeros((n, 2, 25, 8))
    joints[..., 0:3] = np.round(rng.uniform(-0.1, 0.1, (n, 2, 25, 3)), 3)
    joints[..., 3:7] = rounded_unit_quats(rng, (n, 2, 25))
    joints[..., 7] = np.round(rng.uniform(0.005, 0.02, (n, 2, 25)), 3)
    present = np.ones((n, 2), bool)
    present[2, 1] = False  # right hand missing from frame 2
    frames = [iwer_frame(t_ms[k], head[k], [(h, rays[k, h], joints[k, h]) for h in range(2)
                                            if present[k, h]]) for k in range(n)]
    truth = {"t_ms": t_ms, "head": head, "rays": rays, "joints": joints, "present": present}
    return iwer_schema(), frames, truth


def expected_world(truth: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """World positions (n, 2, 25, 3) and rotation matrices of the joints, by scipy."""
    ray_r = Rotation.from_quat(truth["rays"][..., 3:7].reshape(-1, 4))
    joint_r = Rotation.from_quat(truth["joints"][..., 3:7].reshape(-1, 4))
    n = truth["rays"].shape[0]
    rr = np.repeat(ray_r.as_matrix().reshape(n, 2, 1, 3, 3), 25, axis=2)
    p = np.einsum("nhjab,nhjb->nhja", rr, truth["joints"][..., 0:3])
    p = p + truth["rays"][:, :, None, 0:3]
    r = rr @ joint_r.as_matrix().reshape(n, 2, 25, 3, 3)
    return p @ YUP2WORLD.T, YUP2WORLD @ r @ YUP2WORLD.T


@pytest.mark.parametrize("module", [False, True])
def test_known_poses(tmp_path: Path, mesh_file: Path, module: bool) -> None:
    schema, frames, truth = capture()
    src = tmp_path / ("capture.js" if module else "capture.json")
    write_iwer(src, schema, frames, module=module)
    assert detect(src).name == "webxr-iwer"
    s = load_session(ingest([src, mesh_file], IngestConfig(), tmp_path / "s").session_dir)
    hands = s.hands
    want_p, want_r = expected_world(truth)
    on = truth["present"]
    np.testing.assert_allclose(hands.position[:, :, 1:][on], want_p[on], atol=1e-6)
    got_r = Rotation.from_quat(hands.orientation[:, :, 1:][on].reshape(-1, 4)).as_matrix()
    np.testing.assert_allclose(got_r, want_r[on].reshape(-1, 3, 3), atol=1e-5)
    np.testing.assert_allclose(hands.radius[:, :, 1:][on], truth["joints"][..., 7][on],
                               atol=1e-7)
    mm, mp = HAND_JOINTS.index("middle_metacarpal"), HAND_JOINTS.index("middle_proximal")
    np.testing.assert_allclose(hands.position[:, :, 0],
                               0.5 * (hands.position[:, :, mm] + hands.position[:, :, mp]),
                               atol=1e-6)
    assert np.all(hands.flags[on] == ALL_VALID)
    assert not hands.tracked[2, 1] and np.all(np.isnan(hands.position[2, 1]))
    np.testing.assert_allclose(s.head.position, truth["head"][:, 0:3] @ YUP2WORLD.T, atol=1e-6)
    np.testing.assert_array_equal(s.head.t_ns, np.rint((truth["t_ms"] - 1000.0) * 1e6))


def test_joint_count_fitting_no_set(tmp_path: Path, mesh_file: Path) -> None:
    schema, frames, _ = capture(3)
    schema[0][1]["jointSequence"] = schema[0][1]["jointSequence"][:21]
    src = tmp_path / "c.json"
    write_iwer(src, schema, frames)
    with pytest.raises(IngestError, match=r"c\.json: hand input 0 has 21 joints, which fits no "
                                          r"known set .* at schema entry 0"):
        ingest([src, mesh_file], IngestConfig(), tmp_path / "s")


def test_bad_json_names_line(tmp_path: Path, mesh_file: Path) -> None:
    schema, frames, _ = capture(3)
    src = tmp_path / "c.json"
    write_iwer(src, schema, frames)
    text = src.read_text()
    src.write_text(text[: len(text) // 2])
    with pytest.raises(IngestError, match=r"c\.json: is not valid JSON.* at line 1 column"):
        ingest([src, mesh_file], IngestConfig(format="webxr-iwer"), tmp_path / "s")


def test_a_minified_one_line_module_reads_as_the_json(tmp_path: Path, mesh_file: Path) -> None:
    """What a minifier makes of ``export const capture = {...}``: one line, bare keys,
    ``!0``/``!1`` for true/false, ``.5`` for 0.5, ``1e3`` for 1000."""
    import json
    import re

    schema, frames, _ = capture()
    plain = tmp_path / "capture.json"
    write_iwer(plain, schema, frames)
    text = json.dumps({"schema": schema, "frames": frames}, separators=(",", ":"))
    text = re.sub(r'"(\w+)":', r"\1:", text)
    text = text.replace("true", "!0").replace("false", "!1").replace("1000.0", "1e3")
    text = re.sub(r"(?<![\d.])(-?)0\.(\d)", r"\1.\2", text)
    assert ".5" in text or "-." in text
    src = tmp_path / "capture.min.js"
    src.write_text(f"const e={text};export{{e as capture}};")
    assert detect(src).name == "webxr-iwer"
    a = load_session(ingest([plain, mesh_file], IngestConfig(), tmp_path / "a").session_dir)
    b = load_session(ingest([src, mesh_file], IngestConfig(), tmp_path / "b").session_dir)
    np.testing.assert_array_equal(a.hands.position, b.hands.position)
    np.testing.assert_array_equal(a.hands.t_ns, b.hands.t_ns)


def test_controllers_are_reported_as_controllers(tmp_path: Path, mesh_file: Path) -> None:
    """The right hand puts the hand down and picks up a controller for frames 2-4: WebXR
    says so (hasHand false), and ingest reports controllers, not a hand dropout."""
    schema, frames, _ = capture()
    schema.append([2, {"handedness": "right", "targetRayMode": "tracked-pointer",
                       "profiles": ["meta-quest-touch-plus"], "hasGrip": True,
                       "hasHand": False, "hasGamepad": False}])
    for k in (2, 3, 4):
        frames[k] = [x for x in frames[k] if not (isinstance(x, list) and x[0] == 1)]
        frames[k].append([2, 0.1, 1.0, -0.3, 0.0, 0.0, 0.0, 1.0, [0.1, 1.0, -0.3, 0.0, 0.0,
                                                                  0.0, 1.0]])
    src = tmp_path / "capture.json"
    write_iwer(src, schema, frames)
    res = ingest([src, mesh_file], IngestConfig(), tmp_path / "s")
    (info,) = [x for x in res.summary["sources"] if x["format"] == "webxr-iwer"]
    assert info["details"]["controller_frames"] == {"left": 0, "right": 3}
    assert info["details"]["controller_share"]["right"] == pytest.approx(0.5)
    assert any("right input was a controller, not a hand, in 50 %" in w
               for w in res.summary["warnings"]), res.summary["warnings"]
