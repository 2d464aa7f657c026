"""Render the pictures of docs/simulate.md with hgcli's own headless renderer.

Run from the repository root: ``.venv/bin/python docs/gen_simulate_images.py``.
Writes docs/images/simulate_{truth,scan,density,hands}.png (each kept under 300 KB).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
from PIL import Image

from hgcli.render import Camera, Lines, Mesh, Points, render_scene
from hgcli.robot.meshes import posed_meshes
from hgcli.session.artifacts import load_ground_truth
from hgcli.session.model import RIGHT
from hgcli.session.store import load_session
from hgcli.sim import SimulateConfig, make_scan, simulate
from hgcli.sim.cell import LABELS

IMAGES = Path(__file__).resolve().parent / "images"
COLOURS = {
    "floor": (0.78, 0.78, 0.74), "wall": (0.88, 0.88, 0.9), "table": (0.62, 0.46, 0.3),
    "clutter": (0.42, 0.6, 0.82), "robot": (0.96, 0.47, 0.0), "robot_extra": (0.25, 0.25, 0.25),
    "outlier": (0.9, 0.0, 0.0),
}
LABEL_RGB = np.array([COLOURS[name] for name in LABELS])
CELL_VIEW = Camera.look_at((3.1, 2.3, 2.3), (0.3, 0.05, 0.6), fov_deg=48)


def _save(image: Image.Image, name: str) -> None:
    path = IMAGES / name
    image.quantize(colors=192, method=Image.Quantize.MEDIANCUT).save(path, optimize=True)
    print(f"{path}: {path.stat().st_size // 1024} KB")


def _robot_meshes(scan_or_cell: object, q: np.ndarray | None = None) -> list[Mesh]:
    cell = scan_or_cell.cell if hasattr(scan_or_cell, "cell") else scan_or_cell
    joints = cell.joints if q is None else q  # type: ignore[attr-defined]
    out = []
    for link, mesh in posed_meshes(cell.robot, joints, cell.robot_base2world,  # type: ignore[attr-defined]
                                   "visual").items():
        dark = link in cell.dark_links  # type: ignore[attr-defined]
        out.append(Mesh(mesh.vertices, mesh.faces, (0.12, 0.12, 0.12) if dark
                        else COLOURS["robot"]))
    return out


def _env(cell: object, labels: tuple[int, ...] = tuple(range(len(LABELS)))) -> list[Mesh]:
    """The cell's boxes (floor, walls, table, clutter, extras) with their label colours."""
    return [Mesh(m.vertices, m.faces, LABEL_RGB[label])
            for label, m in cell.environment_meshes() if label in labels]  # type: ignore[attr-defined]


def truth_and_scan() -> None:
    scan = make_scan(SimulateConfig())
    env = _env(scan.cell)
    truth = render_scene(CELL_VIEW, [*env, *_robot_meshes(scan)],
                         points=[Points(scan.viewpoints, (0.1, 0.6, 0.1), 5.0)])
    _save(truth, "simulate_truth.png")
    m = scan.mesh
    image = render_scene(CELL_VIEW, [Mesh(m.vertices, m.faces, LABEL_RGB[scan.face_labels])])
    _save(image, "simulate_scan.png")


def density() -> None:
    view = Camera.look_at((1.9, 1.5, 1.6), (0.35, 0.0, 0.75), fov_deg=40, width=450,
                          height=500)
    tiles = []
    for name in ("small", "big"):
        scan = make_scan(SimulateConfig(density=name, walls=False))  # type: ignore[arg-type]
        m = scan.mesh
        tiles.append(render_scene(view, [Mesh(m.vertices, m.faces,
                                              LABEL_RGB[scan.face_labels])]))
    both = Image.new("RGB", (900, 500), "white")
    both.paste(tiles[0], (0, 0))
    both.paste(tiles[1], (450, 0))
    _save(both, "simulate_density.png")


# Bones of the OpenXR hand: wrist to each metacarpal, then along each finger.
BONES = [(1, 0)] + [(1, b) for b in (2, 6, 11, 16, 21)] + [
    (a, a + 1) for start in (2, 6, 11, 16, 21) for a in range(start, start + (3 if start == 2
                                                                                 else 4))]


def hands() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        out = simulate(SimulateConfig(scenario="push-a1", seed_rng=1, walls=False),
                       Path(tmp) / "s", created_by="docs")
        session = load_session(out, mmap=False)
        gt = load_ground_truth(out)
        scan = make_scan(SimulateConfig(scenario="push-a1", seed_rng=1, walls=False))
    assert gt is not None and gt.joint_positions is not None
    t = session.hands.t_ns
    c = gt.contacts[0]
    mid = int(np.searchsorted(t, (c.start_ns + c.end_ns) // 2))
    lines = []
    frames = np.linspace(int(np.searchsorted(t, c.start_ns - 1_000_000_000)),
                         int(np.searchsorted(t, c.end_ns)), 9).astype(int)
    for k, i in enumerate(frames):
        pos = session.hands.position[i, RIGHT].astype(float)
        shade = 0.2 + 0.6 * k / (len(frames) - 1)
        for a, b in BONES:
            lines.append(Lines(pos[[a, b]], (0.1, shade * 0.6, shade), 2.0))
    palm = session.hands.position[:, RIGHT, 0].astype(float)
    sel = (t >= c.start_ns - 1_200_000_000) & (t <= c.end_ns + 1_000_000_000)
    assert gt.target_path is not None and gt.target_t_ns is not None
    first = gt.target_t_ns <= c.end_ns
    lines.append(Lines(gt.target_path[first], (0.9, 0.0, 0.0), 3.0))
    env = _env(scan.cell, (0,))
    robot = _robot_meshes(scan, gt.joint_positions[mid])
    target = gt.target_path[first].mean(axis=0)
    out_dir = target - gt.robot_base2world[:3, 3]
    out_dir[2] = 0.0
    out_dir /= np.linalg.norm(out_dir)
    side = np.cross([0.0, 0.0, 1.0], out_dir)
    eye = target + 1.3 * out_dir + 0.8 * side + np.array([0.0, 0.0, 0.9])
    view = Camera.look_at(eye, target + np.array([0.0, 0.0, 0.1]), fov_deg=50)
    image = render_scene(view, [*env, *robot],
                         points=[Points(palm[sel], (0.0, 0.45, 0.0), 2.0)], lines=lines)
    _save(image, "simulate_hands.png")


if __name__ == "__main__":
    import sys

    IMAGES.mkdir(exist_ok=True)
    wanted = set(sys.argv[1:]) or {"truth", "density", "hands"}
    if "truth" in wanted:
        truth_and_scan()
    if "density" in wanted:
        density()
    if "hands" in wanted:
        hands()
