"""Render docs/images/ingest_world.png: a session made by ``hgcli ingest`` from headset files.

The hands are the benchmark's hl2ss recording (bench/ingest_speed.py), 20 s of it; the mesh
is a small Device Portal OBJ of a cell written here (floor, a robot pedestal, a wall, one
``o Object.N`` surface each), both in the headset's y-up frame. The picture shows the
session in the world frame after ingest: the mesh with z up, both palms' paths (blue left,
orange right), the head's path (dark), the seed pose's axes on the pedestal and the world
axes at the origin (x red, y green, z blue).

Run: .venv/bin/python docs/gen_ingest_images.py
"""

from __future__ import annotations

import runpy
import tempfile
from pathlib import Path

import numpy as np

from hgcli.render import Camera, Lines, Mesh, Points, render_scene
from hgcli.session.ingest import IngestConfig, ingest
from hgcli.session.store import load_session

ROOT = Path(__file__).resolve().parents[1]


def axes(pose: np.ndarray, length: float) -> list[Lines]:
    """Three coloured lines for the x (red), y (green), z (blue) axes of a 4x4 pose."""
    out = []
    for k, colour in enumerate(((0.85, 0.1, 0.1), (0.1, 0.6, 0.1), (0.1, 0.2, 0.9))):
        out.append(Lines(np.stack([pose[:3, 3], pose[:3, 3] + length * pose[:3, k]]), colour,
                         width_px=4))
    return out


def box(lo: tuple[float, float, float], hi: tuple[float, float, float]
        ) -> tuple[np.ndarray, np.ndarray]:
    """An axis-aligned box: vertices (8, 3), outward triangles (12, 3)."""
    v = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                  for z in (lo[2], hi[2])])
    f = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                  [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    return v, f


def write_cell_obj(path: Path) -> None:
    """A Device Portal-style OBJ (headset frame: y up, -z forward) of a small cell."""
    surfaces = [box((-2.0, -0.02, -3.0), (2.0, 0.0, 1.0)),      # floor
                box((-0.65, 0.0, -1.45), (-0.15, 0.45, -0.95)),  # robot pedestal
                box((-2.0, 0.0, -3.1), (2.0, 2.0, -3.0))]        # wall ahead
    lines, base = [], 0
    for n, (v, f) in enumerate(surfaces, start=1):
        lines.append(f"o Object.{n}")
        lines += [f"v {x:.4f} {y:.4f} {z:.4f}" for x, y, z in v]
        lines += [f"f {a}//{a} {b}//{b} {c}//{c}" for a, b, c in f + base + 1]
        base += len(v)
    path.write_text("\n".join(lines) + "\n")


def main() -> int:
    bench = runpy.run_path(str(ROOT / "bench" / "ingest_speed.py"))
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        head, joints, valid = bench["synthetic_hands"](int(20 * bench["RATE_HZ"]))
        bench["write_hl2ss"](d / "si.bin", head, joints, valid)
        write_cell_obj(d / "cell.obj")
        cfg = IngestConfig(seed=(1.2, 0.4, 0.45, 90.0), joints_at_seed=(0, -90, 90, 0, 0, 0),
                           joints_in_degrees=True)
        s = load_session(ingest([d / "si.bin", d / "cell.obj"], cfg, d / "session")
                         .session_dir, mmap=False)
    palms = s.hands.position[:, :, 0].astype(float)
    cam = Camera.look_at(eye=(-1.8, -3.6, 2.6), target=(1.4, 0.0, 0.6), width=900, height=560)
    image = render_scene(
        cam,
        meshes=[Mesh(s.mesh.vertices, s.mesh.faces, (0.78, 0.78, 0.74))],
        points=[Points(palms[:, 0], (0.15, 0.35, 0.95), radius_px=2.5),
                Points(palms[:, 1], (0.95, 0.35, 0.1), radius_px=2.5),
                Points(s.head.position.astype(float), (0.2, 0.2, 0.2), radius_px=2.0)],
        lines=[*axes(np.eye(4), 0.8), *axes(s.manifest.seed_base2world, 0.5)],
    )
    out = ROOT / "docs" / "images" / "ingest_world.png"
    out.parent.mkdir(exist_ok=True)
    image.save(out)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
