"""Quest room captures (Meta's synthetic-environment scene JSON): files written here from
the published layout; every shape carried by its entity's locatable pose, y up to REP-103
(checked against scipy's quaternions and headset-formats.md's axis map); corrupt files
give one line, exit 1, and leave nothing behind."""

from __future__ import annotations

import base64
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

from hgcli.cli import app
from hgcli.session.formats import detect
from hgcli.session.ingest import IngestConfig, ingest
from hgcli.session.store import load_session
from tests.session.formats.conftest import YUP2WORLD, signed_volume
from tests.session.formats.headset_writers import write_iwer
from tests.session.formats.test_webxr import capture

MESH_Q = Rotation.from_euler("yx", [90.0, 10.0], degrees=True).as_quat()   # x, y, z, w
MESH_P = np.array([0.4, 0.1, -1.2])
TRI_V = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
TRI_F = np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]])


def _pose(p: Any, q: Any) -> dict[str, Any]:
    return {"position": dict(zip("xyz", map(float, p), strict=True)),
            "orientation": dict(zip("xyzw", map(float, q), strict=True))}


def room() -> dict[str, Any]:
    floor_q = Rotation.from_euler("x", -90.0, degrees=True).as_quat()   # plane x-y -> floor
    return {"type": "scene", "version": 1, "spatialEntities": [
        {"uuid": "floor", "semanticLabel_META": "FLOOR",
         "locatable_META": _pose([0.0, 0.0, 0.0], floor_q),
         "bounded2D_META": {"offset": {"x": -2.0, "y": -1.5},
                            "extent": {"width": 4.0, "height": 3.0}}},
        {"uuid": "table", "semanticLabel_META": "TABLE",
         "locatable_META": _pose([1.0, 0.7, 0.5], [0.0, 0.0, 0.0, 1.0]),
         "bounded3D_META": {"offset": {"x": -0.5, "y": -0.3, "z": -0.7},
                            "extent": {"width": 1.0, "height": 0.6, "depth": 0.7}}},
        {"uuid": "anchor", "semanticLabel_META": "OTHER",
         "locatable_META": _pose([0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0])},
        {"uuid": "scan", "semanticLabel_META": "GLOBAL_MESH",
         "locatable_META": _pose(MESH_P, MESH_Q),
         "triangleMesh_META": {
             "vertices": base64.b64encode(TRI_V.astype("<f4").tobytes()).decode(),
             "indices": base64.b64encode(TRI_F.astype("<u4").tobytes()).decode()}},
    ]}


def _ingest(tmp_path: Path, doc: Any, name: str = "room.json") -> tuple[Path, Path]:
    src = tmp_path / name
    src.write_text(doc if isinstance(doc, str) else json.dumps(doc))
    schema, frames, _ = capture()
    hands = tmp_path / "hands.json"
    write_iwer(hands, schema, frames)
    return src, hands


def test_a_room_becomes_the_spatial_mesh_with_labelled_parts(tmp_path: Path) -> None:
    src, hands = _ingest(tmp_path, room(), "room.txt")     # the content decides
    assert detect(src).name == "quest-room"
    res = ingest([src, hands], IngestConfig(), tmp_path / "s")
    mesh = load_session(res.session_dir).mesh
    assert len(mesh.faces) == 2 + 12 + 4
    # the scan: its locatable pose (rotation and offset) by scipy, then y up -> REP-103
    want = (Rotation.from_quat(MESH_Q).apply(TRI_V) + MESH_P) @ YUP2WORLD.T
    got = np.asarray(mesh.vertices, np.float64)
    for w in want:
        assert np.min(np.linalg.norm(got - w, axis=1)) < 1e-6
    # the floor lies at height 0 and spans 4 x 3 m; the table's top is at 1.0 m
    z = got[:, 2]
    assert np.isclose(z.min(), 0.0, atol=1e-6)
    assert np.isclose(z.max(), max(1.0, float(want[:, 2].max())), atol=1e-6)
    (src_info,) = [x for x in res.summary["sources"] if x["format"] == "quest-room"]
    parts = json.dumps(src_info["details"])   # each shape kept with its label and kind
    assert '"label": "TABLE", "kind": "box"' in parts
    assert '"label": "FLOOR", "kind": "plane"' in parts
    assert '"label": "GLOBAL_MESH", "kind": "mesh"' in parts
    table = got[np.unique(np.asarray(mesh.faces)[2:14])]
    assert signed_volume(got, np.asarray(mesh.faces)[2:14]) > 0    # outward faces
    assert np.allclose(np.ptp(table, axis=0), [0.7, 1.0, 0.6], atol=1e-6)  # REP-103 axes


def _corrupt(doc: dict[str, Any], what: str) -> str:
    ents = doc["spatialEntities"]
    if what == "base64":
        ents[3]["triangleMesh_META"]["vertices"] = "not*base64"
        return json.dumps(doc)
    if what == "index":
        ents[3]["triangleMesh_META"]["indices"] = base64.b64encode(
            np.array([0, 1, 9], "<u4").tobytes()).decode()
        return json.dumps(doc)
    if what == "pose":
        del ents[1]["locatable_META"]
        return json.dumps(doc)
    if what == "quaternion":
        ents[1]["locatable_META"]["orientation"] = {"x": 0, "y": 0, "z": 0, "w": 0}
        return json.dumps(doc)
    if what == "bytes":
        ents[3]["triangleMesh_META"]["vertices"] = base64.b64encode(b"12345").decode()
        return json.dumps(doc)
    return json.dumps(doc)[:300]                         # truncated


@pytest.mark.parametrize(("what", "message"), [
    ("base64", "triangleMesh_META.vertices is not valid base64 at spatialEntities[3]"),
    ("index", "triangleMesh_META index 9 is past its 4 vertices at spatialEntities[3]"),
    ("pose", "has no locatable_META pose at spatialEntities[1]"),
    ("quaternion", "locatable_META.orientation is not a unit quaternion"),
    ("bytes", "holds 5 bytes, not a whole number of float32 values"),
    ("truncated", "is not valid JSON"),
])
def test_a_corrupt_room_is_one_line_and_writes_nothing(tmp_path: Path, what: str,
                                                       message: str) -> None:
    src, hands = _ingest(tmp_path, _corrupt(room(), what))
    out = tmp_path / "s"
    res = CliRunner().invoke(app, ["ingest", str(src), str(hands), "--out", str(out),
                                   "--format", f"{src}=quest-room"] if what == "truncated" else
                             ["ingest", str(src), str(hands), "--out", str(out)])
    assert res.exit_code == 1, res.output
    lines = [ln for ln in res.output.strip().splitlines() if ln.strip()]
    assert message in " ".join(lines) and "room.json" in lines[0]
    assert "Traceback" not in res.output
    assert not out.exists()
