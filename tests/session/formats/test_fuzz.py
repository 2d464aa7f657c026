"""Corrupted inputs: at least 50 variants per importer (truncations, bit flips, NaNs,
shuffled time stamps or lines) each end in an HgcliError or a complete session (with any
oddity reported), never another exception, never a partial or temporary folder."""

from __future__ import annotations

import json
import re
import zlib
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import trimesh

from hgcli.errors import HgcliError
from hgcli.session.ingest import IngestConfig, ingest
from hgcli.session.store import load_session, ply_bytes
from tests.session.formats.conftest import cube
from tests.session.formats.headset_writers import (
    iwer_frame,
    iwer_schema,
    write_csv,
    write_device_portal_obj,
    write_hl2ss_si,
    write_iwer,
)

HL2SS_HEADER, HL2SS_PACKET = 14, 1948
_NUMBER = re.compile(rb"-?\d+\.\d+")


def make_hl2ss(path: Path) -> None:
    rng = np.random.default_rng(5)
    n = 5
    joints = np.zeros((n, 2, 26, 8))
    joints[..., 3] = 1.0
    joints[..., 4:7] = rng.uniform(-0.3, 0.3, (n, 2, 26, 3)) + np.array([0.0, 1.2, -0.4])
    joints[..., 7] = 0.01
    head = np.tile([0.0, 1.6, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0], (n, 1))
    write_hl2ss_si(path, 10**9 + np.arange(n) * 333_333, np.full(n, 0xF), head,
                   np.zeros((n, 6)), joints, np.zeros((n, 2, 26)))


def make_device_portal(path: Path) -> None:
    write_device_portal_obj(path, [cube(0.5, (0, 1, -2)), cube(0.3, (1, 1, -1))])


def make_webxr(path: Path) -> None:
    rng = np.random.default_rng(6)
    frames = []
    for k in range(4):
        joints = np.zeros((25, 8))
        joints[:, 0:3] = rng.uniform(-0.1, 0.1, (25, 3))
        joints[:, 6] = 1.0
        joints[:, 7] = 0.01
        ray = np.array([0.1 * k, 1.2, -0.4, 0.0, 0.0, 0.0, 1.0])
        other = ray.copy()
        other[0] += 0.2
        frames.append(iwer_frame(16.7 * k, np.array([0, 1.6, 0, 0, 0, 0, 1.0]),
                                 [(0, ray, joints), (1, other, joints)]))
    write_iwer(path, iwer_schema(), frames)


def make_csv(path: Path) -> None:
    rng = np.random.default_rng(7)
    n = 4
    hands = {}
    for side in ("left", "right"):
        v = np.zeros((n, 26, 8))
        v[..., 0:3] = rng.uniform(-0.3, 0.3, (n, 26, 3))
        v[..., 6] = 1.0
        v[..., 7] = 0.01
        hands[side] = v
    head = np.tile([0.0, 1.6, 0.0, 0.0, 0.0, 0.0, 1.0], (n, 1))
    write_csv(path, np.arange(n) / 30.0, head, hands)


def make_mcap_session(path: Path) -> None:
    """A tiny session carried whole in an MCAP (attachments only, as export embeds it)."""
    from hgcli.io.mcap_export import session_attachments, write_mcap
    from hgcli.session.store import save_session
    from tests.session.factory import tiny_session

    d = save_session(tiny_session(n=6, seed=2), path.parent / f"{path.stem}_session")
    write_mcap([], path, attachments=session_attachments(d))


def make_ply(path: Path) -> None:
    v, f = cube(1.0, (1.0, 0.0, 0.5))
    path.write_bytes(ply_bytes(v, f))


def make_stl(path: Path) -> None:
    v, f = cube(1.0, (1.0, 0.0, 0.5))
    trimesh.Trimesh(v, f, process=False).export(str(path), file_type="stl")


def make_glb(path: Path) -> None:
    v, f = cube(1.0, (1.0, 0.0, 0.5))
    trimesh.Trimesh(v, f, process=False).export(str(path), file_type="glb")


MAKERS: dict[str, tuple[str, Callable[[Path], None], bool | None]] = {
    # name: (file name, writer, whether it is the hand file; None: a whole session alone)
    "hl2ss": ("si.bin", make_hl2ss, True),
    "device-portal-obj": ("cell.obj", make_device_portal, False),
    "webxr-iwer": ("capture.json", make_webxr, True),
    "csv": ("hands.csv", make_csv, True),
    "mesh-ply": ("cell.ply", make_ply, False),
    "mesh-stl": ("cell.stl", make_stl, False),
    "mesh-glb": ("cell.glb", make_glb, False),
    "mcap-session": ("session.mcap", make_mcap_session, None),
}


def variants(data: bytes, kind: str, rng: np.random.Generator) -> list[tuple[str, bytes]]:
    """At least 50 corrupted copies of ``data``, each with a label saying what was done."""
    out: list[tuple[str, bytes]] = []
    for cut in sorted(rng.choice(len(data), 15, replace=False)):
        out.append((f"truncated to {cut} bytes", data[:cut]))
    for _ in range(20):
        at, bit = int(rng.integers(len(data))), int(rng.integers(8))
        flipped = bytearray(data)
        flipped[at] ^= 1 << bit
        out.append((f"bit {bit} of byte {at} flipped", bytes(flipped)))
    numbers = list(_NUMBER.finditer(data))
    for _ in range(10):
        if kind in ("hl2ss", "mesh-ply", "mesh-stl", "mesh-glb"):
            # hl2ss floats sit at 2 mod 4 (14-byte header, 12-byte packet heads).
            at = int(rng.integers(len(data) // 4 - 1)) * 4 + (2 if kind == "hl2ss" else 0)
            out.append((f"NaN at byte {at}", data[:at] + b"\x00\x00\xc0\x7f" + data[at + 4:]))
        else:
            # JSON has no NaN: JavaScript writes it as null.
            nan = b"null" if kind == "webxr-iwer" else b"nan"
            m = numbers[int(rng.integers(len(numbers)))]
            out.append((f"NaN at byte {m.start()}", data[:m.start()] + nan + data[m.end():]))
    for _ in range(8):
        if kind == "hl2ss":
            n = (len(data) - HL2SS_HEADER) // HL2SS_PACKET
            i, j = rng.choice(n, 2, replace=False)
            packets = [data[HL2SS_HEADER + k * HL2SS_PACKET:HL2SS_HEADER + (k + 1) * HL2SS_PACKET]
                       for k in range(n)]
            packets[i], packets[j] = packets[j], packets[i]
            out.append((f"packets {i} and {j} swapped", data[:HL2SS_HEADER] + b"".join(packets)))
        elif kind == "webxr-iwer":
            doc = json.loads(data)
            a, b = (int(x) for x in rng.choice(len(doc["frames"]), 2, replace=False))
            fa, fb = doc["frames"][a], doc["frames"][b]
            fa[0], fb[0] = fb[0], fa[0]
            out.append((f"time stamps of frames {a} and {b} swapped", json.dumps(doc).encode()))
        elif kind.startswith("mesh-"):
            i, j = sorted(int(x) * 4 for x in rng.choice(len(data) // 4, 2, replace=False))
            swapped = data[:i] + data[j:j + 4] + data[i + 4:j] + data[i:i + 4] + data[j + 4:]
            out.append((f"words at bytes {i} and {j} swapped", swapped))
        else:
            lines = data.split(b"\n")
            i, j = rng.choice(len(lines), 2, replace=False)
            lines[i], lines[j] = lines[j], lines[i]
            out.append((f"lines {i} and {j} swapped", b"\n".join(lines)))
    assert len(out) >= 50
    return out


@pytest.mark.parametrize("name", sorted(MAKERS))
def test_corrupted_inputs_fail_cleanly(tmp_path: Path, name: str) -> None:
    file_name, make, is_hands = MAKERS[name]
    good = tmp_path / f"good_{file_name}"
    make(good)
    partners: list[Path] = []
    if is_hands is not None:
        partners.append(tmp_path / ("partner.obj" if is_hands else "partner.bin"))
        (make_device_portal if is_hands else make_hl2ss)(partners[0])
    # The pristine file ingests.
    load_session(ingest([good, *partners], IngestConfig(), tmp_path / "pristine").session_dir)
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    outcomes = {"error": 0, "session": 0}
    work = tmp_path / "work"
    work.mkdir()
    for k, (label, data) in enumerate(variants(good.read_bytes(), name, rng)):
        src = work / f"v{k}_{file_name}"
        src.write_bytes(data)
        out = work / f"out{k}"
        try:
            result = ingest([src, *partners], IngestConfig(), out)
        except HgcliError as err:
            message = str(err)
            assert "\n" not in message and message, label
            assert not out.exists(), f"{label}: a partial session was left"
            outcomes["error"] += 1
        else:
            load_session(result.session_dir)  # complete and valid
            outcomes["session"] += 1
        leftovers = [p.name for p in work.iterdir() if p.name.startswith(".")]
        assert not leftovers, f"{label}: temporary files left: {leftovers}"
    assert outcomes["error"] >= 10, outcomes
