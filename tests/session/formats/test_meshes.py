"""Spatial meshes: a multi-object Device Portal OBJ merges with its indices right and its
frame converted; plain OBJ / PLY / GLB / STL are recognised by content, converted by their
convention (or the override), and mirrored sources keep their faces facing outwards."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from hgcli.errors import IngestError
from hgcli.session.formats import detect
from hgcli.session.ingest import IngestConfig, InputFile, ingest
from hgcli.session.store import load_session
from tests.session.formats.conftest import UNITY2WORLD, YUP2WORLD, cube, signed_volume
from tests.session.formats.headset_writers import write_device_portal_obj, write_hl2ss_si


@pytest.fixture
def hands_file(tmp_path: Path) -> Path:
    n = 3
    joints = np.zeros((n, 2, 26, 8))
    joints[..., 3] = 1.0
    joints[..., 4:7] = [0.0, 1.0, -0.5]
    head = np.tile([0.0, 1.6, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0], (n, 1))
    path = tmp_path / "si.bin"
    write_hl2ss_si(path, np.arange(n) * 333_333, np.full(n, 0xF), head, np.zeros((n, 6)),
                   joints, np.zeros((n, 2, 26)))
    return path


def test_device_portal_objects_merge_in_world_frame(tmp_path: Path, hands_file: Path) -> None:
    parts = [cube(0.5, (0.0, 1.0, -2.0)), cube(1.0, (3.0, 0.5, 1.0)), cube(0.2, (-1, 2, 0))]
    src = tmp_path / "DevicePortal.obj"
    write_device_portal_obj(src, parts)
    assert detect(src).name == "device-portal-obj"
    result = ingest([src, hands_file], IngestConfig(), tmp_path / "s")
    mesh = load_session(result.session_dir).mesh
    want_tris = np.concatenate([v[f] for v, f in parts]) @ YUP2WORLD.T
    np.testing.assert_allclose(mesh.vertices[mesh.faces], want_tris, atol=1e-6)
    assert result.summary["mesh"]["parts"] == 3
    assert result.summary["mesh"]["faces"] == 36
    # A proper rotation keeps the winding: each cube still has positive volume.
    assert signed_volume(mesh.vertices, mesh.faces) > 0


def test_device_portal_error_names_line(tmp_path: Path, hands_file: Path) -> None:
    src = tmp_path / "bad.obj"
    write_device_portal_obj(src, [cube()])
    lines = src.read_text().splitlines()
    lines[3] = "v 0.1 nope 0.3"
    src.write_text("\n".join(lines))
    with pytest.raises(IngestError, match=r"bad\.obj: vertex coordinate is not a number.* at "
                                          r"line 4"):
        ingest([src, hands_file], IngestConfig(), tmp_path / "s")
    lines[3] = "v 0.1 0.2 0.3"
    lines[-1] = "f 1//1 2//2 99//99"
    src.write_text("\n".join(lines))
    with pytest.raises(IngestError, match=r"refers to vertex 99, but the file has 8 vertices "
                                          rf"at line {len(lines)}"):
        ingest([src, hands_file], IngestConfig(), tmp_path / "s")
    assert not (tmp_path / "s").exists()


@pytest.mark.parametrize(("suffix", "default"), [("ply", np.eye(3)), ("stl", np.eye(3)),
                                                 ("glb", YUP2WORLD), ("obj", YUP2WORLD)])
def test_plain_meshes_by_content(tmp_path: Path, hands_file: Path, suffix: str,
                                 default: np.ndarray) -> None:
    v, f = cube(1.0, (2.0, 0.5, -1.0))
    # A misleading suffix: the type is found from the content.
    src = tmp_path / f"scan.{suffix}.data"
    trimesh.Trimesh(v, f, process=False).export(str(src), file_type=suffix)
    assert detect(src).name == "mesh"
    mesh = load_session(ingest([src, hands_file], IngestConfig(), tmp_path / "s")
                        .session_dir).mesh
    np.testing.assert_allclose(np.sort(mesh.vertices[mesh.faces].reshape(-1, 3), axis=0),
                               np.sort((v[f] @ default.T).reshape(-1, 3), axis=0), atol=1e-6)
    up_z = ingest([src, hands_file], IngestConfig(up_axis="z"), tmp_path / "z")
    np.testing.assert_allclose(load_session(up_z.session_dir).mesh.bounds,
                               [v.min(0), v.max(0)], atol=1e-6)


def test_unity_mirror_reverses_winding_and_units(tmp_path: Path, hands_file: Path) -> None:
    v, f = cube(100.0, (200.0, 50.0, -100.0))  # centimetres
    src = tmp_path / "unity.ply"
    trimesh.Trimesh(v, f, process=False).export(str(src))
    result = ingest([src, hands_file], IngestConfig(source_frame="unity", units="cm"),
                    tmp_path / "s")
    mesh = load_session(result.session_dir).mesh
    want = (v * 0.01) @ UNITY2WORLD.T
    np.testing.assert_allclose(np.sort(mesh.vertices, axis=0), np.sort(want, axis=0),
                               atol=1e-6)
    assert signed_volume(v, f) > 0
    assert signed_volume(mesh.vertices, mesh.faces) > 0  # still facing outwards
    assert result.summary["mesh"]["size_m"] == pytest.approx([1.0, 1.0, 1.0])


def test_empty_and_degenerate_meshes(tmp_path: Path, hands_file: Path) -> None:
    flat = tmp_path / "line.obj"
    write_device_portal_obj(flat, [(np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0.0]]),
                                    np.array([[0, 1, 2]]))])
    with pytest.raises(IngestError, match=r"line\.obj: the mesh is degenerate"):
        ingest([flat, hands_file], IngestConfig(), tmp_path / "s")
    empty = tmp_path / "empty.obj"
    empty.write_text("o Object.1\nv 0 0 0\nv 1 0 0\n")
    with pytest.raises(IngestError, match=r"empty\.obj: the mesh is empty"):
        ingest([empty, hands_file], IngestConfig(), tmp_path / "s")
    with pytest.raises(IngestError, match="none of the inputs holds a spatial mesh"):
        ingest([hands_file], IngestConfig(), tmp_path / "s")
    assert not (tmp_path / "s").exists()


def test_forced_format_and_unrecognised(tmp_path: Path, hands_file: Path) -> None:
    src = tmp_path / "cell.txt"
    write_device_portal_obj(src, [cube()])
    result = ingest([InputFile(src, "mesh"), hands_file], IngestConfig(), tmp_path / "s")
    assert result.summary["sources"][0]["format"] == "mesh"
    junk = tmp_path / "junk.bin"
    junk.write_bytes(b"\x00\x01 nothing known")
    with pytest.raises(IngestError, match=r"junk\.bin: format not recognised"):
        ingest([junk, src], IngestConfig(), tmp_path / "t")
    with pytest.raises(IngestError, match=r"unknown format 'nope'"):
        ingest([InputFile(src, "nope")], IngestConfig(), tmp_path / "t")


@pytest.mark.parametrize("newline", ["\n", "\r\n"])
def test_obj_polygons_relative_indices_and_crlf(tmp_path: Path, hands_file: Path,
                                                newline: str) -> None:
    # A unit square as one quad with relative indices, then a triangle: fan-triangulated.
    text = newline.join(["o Object.1", "v 0 0 0", "v 1 0 0", "v 1 0 -1", "v 0 0 -1",
                         "f -4//-4 -3//-3 -2//-2 -1//-1", "o Object.2", "v 0 1 0",
                         "v 1 1 0", "v 0 1 -1", "f 5//5 6//6 7//7", ""])
    src = tmp_path / "poly.obj"
    src.write_bytes(text.encode())
    mesh = load_session(ingest([src, hands_file], IngestConfig(), tmp_path / "s")
                        .session_dir).mesh
    assert len(mesh.faces) == 3
    # y-up (x, y, z) -> (-z, -x, y): the square lies in world z = 0, x in [0, 1], y in [-1, 0].
    np.testing.assert_allclose(mesh.vertices[mesh.faces[0]], [[0, 0, 0], [0, -1, 0],
                                                              [1, -1, 0]], atol=1e-12)
    np.testing.assert_allclose(mesh.vertices[mesh.faces[1]], [[0, 0, 0], [1, -1, 0],
                                                              [1, 0, 0]], atol=1e-12)
    np.testing.assert_allclose(mesh.vertices[mesh.faces[2]], [[0, 0, 1], [0, -1, 1],
                                                              [1, 0, 1]], atol=1e-12)
