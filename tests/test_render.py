"""The headless renderer against scenes whose pictures are known."""

from __future__ import annotations

import numpy as np

from hgcli.render import Camera, Lines, Mesh, Points, render_scene


def _quad(z: float, half: float) -> tuple[np.ndarray, np.ndarray]:
    v = np.array([[-half, -half, z], [half, -half, z], [half, half, z], [-half, half, z]])
    return v, np.array([[0, 1, 2], [0, 2, 3]])


def _top_camera(**kw: int) -> Camera:
    # Looking straight down from 5 m; image x along world x, image y along world -y.
    return Camera.look_at((0.0, 0.0, 5.0), (0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0),
                          fov_deg=40.0, **kw)


def test_near_surface_hides_far_one_and_background_stays() -> None:
    cam = _top_camera(width=120, height=90)
    far_v, far_f = _quad(0.0, 1.0)
    near_v, near_f = _quad(1.0, 0.3)
    img = np.asarray(render_scene(cam, [Mesh(far_v, far_f, (0.0, 0.0, 1.0)),
                                        Mesh(near_v, near_f, (1.0, 0.0, 0.0))],
                                  supersample=1, ambient=1.0))
    assert tuple(img[45, 60]) == (255, 0, 0)          # the near red quad in the middle
    assert tuple(img[45, 40]) == (0, 0, 255)          # the far blue one around it
    assert tuple(img[2, 2]) == (255, 255, 255)        # background in the corner
    # The far quad spans ±1 m at 5 m: ±1/(5·tan 20°)·45 px = ±24.7 px about the centre.
    row = img[45]
    blue_or_red = np.flatnonzero(row.astype(int).sum(axis=1) < 600)
    assert blue_or_red.min() in range(34, 37) and blue_or_red.max() in range(83, 86)


def test_points_and_lines_land_where_they_project() -> None:
    cam = _top_camera(width=100, height=100)
    img = np.asarray(render_scene(cam, points=[Points([[0.5, 0.0, 0.0]], (0, 1, 0), 2.0)],
                                  lines=[Lines([[-1.0, -0.5, 0.0], [1.0, -0.5, 0.0]],
                                               (1, 0, 0), 2.0)], supersample=1))
    f = 50 / np.tan(np.radians(20.0))
    x = int(50 + f * 0.5 / 5.0)
    assert img[50, x, 1] > 200 and img[50, x, 0] < 50
    y = int(50 + f * 0.5 / 5.0)  # world -y is image down
    assert img[y, 50, 0] > 200 and img[y, 50, 1] < 50
    assert img[10, 10].tolist() == [255, 255, 255]


def test_lambert_shading_darkens_tilted_faces() -> None:
    cam = _top_camera(width=80, height=80)
    v, f = _quad(0.0, 0.5)
    tilt = v.copy()
    tilt[:, 2] = tilt[:, 0] * 2.0  # 63° off the view direction
    flat = np.asarray(render_scene(cam, [Mesh(v, f, (1, 1, 1))], supersample=1))
    steep = np.asarray(render_scene(cam, [Mesh(tilt, f, (1, 1, 1))], supersample=1))
    assert int(steep[40, 40, 0]) < int(flat[40, 40, 0]) - 30


def test_triangles_reaching_behind_the_camera_are_clipped_not_dropped() -> None:
    # A floor of two huge triangles under a camera standing on it looking ahead: both
    # reach behind the camera, yet the floor fills the lower half of the picture.
    cam = Camera.look_at((0.0, 0.0, 1.0), (5.0, 0.0, 1.0), width=80, height=60)
    v = np.array([[-50.0, -50.0, 0.0], [50.0, -50.0, 0.0], [50.0, 50.0, 0.0],
                  [-50.0, 50.0, 0.0]])
    img = np.asarray(render_scene(cam, [Mesh(v, np.array([[0, 1, 2], [0, 2, 3]]),
                                             (0.0, 0.8, 0.0))], supersample=1, ambient=1.0))
    assert (img[45:, :, 0] == 0).all() and (img[45:, :, 1] > 150).all()
    assert (img[:25] == 255).all()
