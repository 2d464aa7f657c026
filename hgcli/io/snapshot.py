"""Still pictures of a replay, rendered headless (:mod:`hgcli.render`): the scanned cell,
the robot at a trajectory sample, both hands, and the residuals of the registration."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hgcli.arrays import F64
from hgcli.io.skeleton import BONE_INDEX
from hgcli.robot.model import RobotModel

HAND_RGB = ((0.2, 0.55, 1.0), (1.0, 0.45, 0.1))
LINK_RGB = (0.95, 0.5, 0.1)
MESH_RGB = (0.72, 0.72, 0.74)


@dataclass(frozen=True)
class Scene:
    """What a picture shows, loaded once: session, robot, base pose and trajectory."""

    session: Any
    robot: RobotModel
    base2world: F64
    trajectory: Any | None


def load_scene(session_dir: Path | str, robot: RobotModel | None = None) -> Scene:
    """The session, its robot, the registered (else seed) base pose and the trajectory."""
    from hgcli.robot import load_robot
    from hgcli.session.artifacts import load_registration, load_trajectory
    from hgcli.session.store import load_session

    d = Path(session_dir)
    session = load_session(d)
    model = robot or load_robot(session.manifest.robot)
    base = (load_registration(d).robot_base2world if (d / "registration.toml").exists()
            else session.manifest.seed_base2world)
    traj = load_trajectory(d) if (d / "trajectory.toml").exists() else None
    return Scene(session, model, base, traj)


def _crop(vertices: F64, faces: NDArray[np.int64], centre: F64, radius: float
          ) -> tuple[F64, NDArray[np.int64]]:
    keep = np.linalg.norm(vertices[faces].mean(axis=1) - centre, axis=1) < radius
    return vertices, faces[keep]


def render_frame(scene: Scene, t_ns: int, *, eye: tuple[float, float, float] | None = None,
                 width: int = 900, height: int = 600, crop_m: float = 2.2,
                 residuals: bool = False) -> Any:
    """The cell at time ``t_ns`` (recording clock) as a PIL image.

    The robot stands at the trajectory sample nearest ``t_ns`` (the seed joints without a
    trajectory), hands at the nearest hand frame; with ``residuals`` the robot stands as it
    was scanned and the scene near it is drawn as points coloured by their distance to its
    surface (green 0, yellow 1 cm, red 2 cm and more), without hands.
    """
    from hgcli.render import Camera, Lines, Mesh, Points, render_scene
    from hgcli.robot.meshes import robot_mesh

    s, robot, base = scene.session, scene.robot, scene.base2world
    if scene.trajectory is not None and not residuals:
        t = np.asarray(scene.trajectory.t_ns)
        q = np.asarray(scene.trajectory.position)[int(np.clip(np.searchsorted(t, t_ns), 0,
                                                              len(t) - 1))]
    else:
        q = np.asarray(s.manifest.joints_at_seed, float)
    arm = robot_mesh(robot, q, base, kind="visual")
    centre = base[:3, 3] + np.array([0.0, 0.0, 0.7])
    meshes = [Mesh(np.asarray(arm.vertices), np.asarray(arm.faces), LINK_RGB)]
    points, lines = [], []
    if residuals:
        from scipy.spatial import cKDTree

        from hgcli.io.rerun_replay import colour_by_distance
        from hgcli.robot.meshes import sample_surface

        surface, _, _ = sample_surface(robot, np.asarray(s.manifest.joints_at_seed), 30_000,
                                       base2world=base, kind="collision")
        verts = np.asarray(s.mesh.vertices)
        near = verts[np.linalg.norm(verts - base[:3, 3], axis=1) < 1.6]
        dist, _ = cKDTree(surface).query(near, workers=2)
        close = dist < 0.1
        points.append(Points(near[close], colour_by_distance(dist[close]) / 255.0, 2.5))
    else:
        v, f = _crop(np.asarray(s.mesh.vertices), np.asarray(s.mesh.faces), centre, crop_m)
        meshes.append(Mesh(v, f, MESH_RGB))
    hands = s.hands
    if len(hands) and not residuals:
        k = int(np.clip(np.searchsorted(hands.t_ns, t_ns), 0, len(hands) - 1))
        for h in range(2):
            if not hands.tracked[k, h]:
                continue
            joints = np.asarray(hands.position[k, h], float)
            points.append(Points(joints, HAND_RGB[h], 3.0))
            for a, b in BONE_INDEX:
                lines.append(Lines(joints[[a, b]], HAND_RGB[h], 2.0))
    # in front of the robot, inside the simulated walls (behind it and to its right)
    eye_pt = np.asarray(eye, float) if eye is not None else centre + np.array([2.3, -0.9, 0.6])
    cam = Camera.look_at(eye_pt, centre, width=width, height=height)
    return render_scene(cam, meshes=meshes, points=points, lines=lines)


def engaged_times(scene: Scene, count: int) -> list[int]:
    """``count`` times spread over the frames where a hand holds a link (else the whole
    recording), for a strip of pictures."""
    traj = scene.trajectory
    if traj is not None and len(traj.frame_t_ns):
        held = np.asarray(traj.frame_t_ns)[(np.asarray(traj.frame_link) >= 0).any(axis=1)]
        pool = held if len(held) >= count else np.asarray(traj.frame_t_ns)
    else:
        pool = np.asarray(scene.session.hands.t_ns)
    idx = np.linspace(0, len(pool) - 1, count).round().astype(int)
    return [int(pool[i]) for i in idx]
