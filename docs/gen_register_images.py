"""Render the pictures of docs/register.md headless (hgcli.render) from a simulated cell.

Usage: ``.venv/bin/python docs/gen_register_images.py [SESSION]``. With a session directory
that has a registration.toml (the worked example in docs/register.md makes one), its
scan and result are drawn; without, a cell is simulated and registered here. Writes:

- ``images/register_before_after.png``: the spatial mesh with the robot model at the seed
  pose (left) and at the registered pose (right);
- ``images/register_residuals.png``: scan points near the robot coloured by their distance
  to the registered model surface (blue 0 mm, red >= 10 mm).
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np
from PIL import Image

from hgcli.frames import transform_points
from hgcli.registration import RegisterConfig, register_session
from hgcli.registration.sampling import model_cloud, sample_mesh
from hgcli.render import Camera, Mesh, Points, render_scene
from hgcli.robot import load_robot
from hgcli.robot.meshes import robot_mesh
from hgcli.session.artifacts import load_registration, save_registration
from hgcli.session.store import load_session
from hgcli.sim import SimulateConfig, simulate

OUT = Path(__file__).resolve().parent / "images"
ORANGE = (0.95, 0.45, 0.05)


def _camera(base: np.ndarray, width: int = 640, height: int = 480,
            zoom: float = 1.0) -> Camera:
    target = base[:3, 3] + np.array([0.2, 0.0, 0.6])
    eye = target + base[:3, :3] @ (np.array([2.2, -2.0, 1.3]) / zoom)
    return Camera.look_at(eye, target, fov_deg=45.0, width=width, height=height)


def _near(mesh_v: np.ndarray, faces: np.ndarray, centre: np.ndarray, radius: float) -> np.ndarray:
    inside = np.linalg.norm(mesh_v - centre, axis=1) < radius
    return faces[inside[faces].all(axis=1)]


def render(session: Path) -> None:
    data = load_session(session)
    reg = load_registration(session)
    robot = load_robot(data.manifest.robot)
    q = np.asarray(data.manifest.joints_at_seed)
    seed = data.manifest.seed_base2world
    v, f = data.mesh.vertices, data.mesh.faces
    f = _near(v, f, reg.robot_base2world[:3, 3], 2.2)
    cam = _camera(reg.robot_base2world)
    scan = Mesh(v, f, (0.78, 0.78, 0.8))
    pictures = []
    for pose in (seed, reg.robot_base2world):
        rm = robot_mesh(robot, q, pose, kind="visual")
        pictures.append(render_scene(cam, meshes=[scan, Mesh(rm.vertices, rm.faces, ORANGE)]))
    both = Image.new("RGB", (2 * pictures[0].width, pictures[0].height), "white")
    both.paste(pictures[0], (0, 0))
    both.paste(pictures[1], (pictures[0].width, 0))
    OUT.mkdir(exist_ok=True)
    both.quantize(128).save(OUT / "register_before_after.png", optimize=True)

    # residuals: scan samples near the registered robot, coloured by distance to its surface
    from scipy.spatial import cKDTree

    cloud = sample_mesh(data.mesh, 256_000, center=reg.robot_base2world[:3, 3], radius=1.9)
    model = model_cloud(robot, q, 20_000, drop_hidden=False)
    pts = transform_points(reg.robot_base2world, model.points)
    normals = model.normals @ reg.robot_base2world[:3, :3].T
    dist, idx = cKDTree(pts).query(cloud.points, k=1)
    base = reg.robot_base2world
    height = (cloud.points - base[:3, 3]) @ base[:3, 2]
    near = (dist < 0.04) & (height > 0.015)  # not the floor around the foot
    d = np.abs(np.einsum("ij,ij->i", cloud.points[near] - pts[idx[near]], normals[idx[near]]))
    t = np.clip(d / 0.010, 0.0, 1.0)[:, None]
    colour = (1 - t) * np.array([0.1, 0.3, 0.95]) + t * np.array([0.95, 0.1, 0.05])
    image = render_scene(_camera(reg.robot_base2world, 640, 520, zoom=1.7),
                         points=[Points(cloud.points[near], colour, radius_px=1.4)])
    image.quantize(128).save(OUT / "register_residuals.png", optimize=True)


def main() -> None:
    if len(sys.argv) > 1:
        render(Path(sys.argv[1]))
        return
    with tempfile.TemporaryDirectory() as tmp:
        cfg = SimulateConfig(density="big", table_distance_m=0.05, seed_error=(0.25, 45.0),
                             duration_s=20.0, seed_rng=3)
        session = simulate(cfg, Path(tmp) / "cell")
        save_registration(session, register_session(session, RegisterConfig()))
        render(session)


if __name__ == "__main__":
    main()
