"""Small hand-made sessions for store tests (the simulator makes the realistic ones)."""

from __future__ import annotations

import numpy as np

from hgcli.frames import xyz_yaw_to_transform
from hgcli.session.model import (
    ALL_VALID,
    HandTrack,
    HeadTrack,
    Manifest,
    Session,
    SourceFile,
    SpatialMesh,
)


def tiny_session(n: int = 30, seed: int = 0) -> Session:
    rng = np.random.default_rng(seed)
    hands = HandTrack.empty(n)
    t = (np.arange(n) * (1e9 / 30)).astype(np.int64)
    pos = rng.normal(0.0, 0.2, (n, 2, 26, 3)).astype(np.float32) + np.float32(1.0)
    quat = rng.normal(size=(n, 2, 26, 4))
    quat /= np.linalg.norm(quat, axis=-1, keepdims=True)
    flags = np.full((n, 2, 26), ALL_VALID, np.uint8)
    flags[5:9, 1] = 0  # right hand lost for four frames
    pos[5:9, 1] = np.nan
    hands = HandTrack(t_ns=t, position=pos, orientation=quat.astype(np.float32),
                      radius=np.full((n, 2, 26), 0.01, np.float32), flags=flags)
    head = HeadTrack(t_ns=t.copy(), position=rng.normal(size=(n, 3)).astype(np.float32),
                     orientation=np.tile(np.float32([0, 0, 0, 1]), (n, 1)))
    verts = rng.uniform(-1, 1, (40, 3))
    faces = rng.integers(0, 40, (60, 3))
    manifest = Manifest(
        name="tiny", robot="kr5_arc", joint_names=tuple(f"joint_a{i}" for i in range(1, 7)),
        joints_at_seed=(0.0, -1.5707963, 1.5707963, 0.0, 0.5, 0.0),
        seed_base2world=xyz_yaw_to_transform(1.0, -0.5, 0.0, 0.3),
        hand_rate_hz=30.0, head_rate_hz=30.0, created_by="tests/session/factory.py",
        sources=(SourceFile("rec.bin", "ab" * 32, "hl2ss"),), warnings=("a warning",),
    )
    return Session(manifest=manifest, mesh=SpatialMesh(verts, faces), hands=hands, head=head)
