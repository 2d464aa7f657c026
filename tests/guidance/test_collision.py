"""Collision awareness against known geometry: planes, the robot's own links, a scan."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from hgcli.guidance.collision import (
    CollisionChecker,
    CollisionConfig,
    CollisionScaler,
    DistanceField,
    environment_points,
    link_spheres,
    sample_mesh,
)
from hgcli.guidance.ee_drag import EeDrag
from hgcli.robot import load_robot
from hgcli.robot.meshes import posed_meshes, robot_mesh
from hgcli.session.model import SpatialMesh

KR5 = load_robot("kr5_arc")
HOME = np.radians([0.0, -90.0, 90.0, 0.0, 45.0, 0.0])


def _plane(z: float, x: tuple[float, float], y: tuple[float, float], step: float = 0.01
           ) -> np.ndarray:
    gx, gy = np.meshgrid(np.arange(x[0], x[1], step), np.arange(y[0], y[1], step))
    return np.c_[gx.ravel(), gy.ravel(), np.full(gx.size, z)]


def _true_gap(q: np.ndarray, points: np.ndarray, links: tuple[str, ...]) -> float:
    """Independent oracle: dense samples of the posed collision meshes vs the points."""
    meshes = posed_meshes(KR5, q)
    tree = cKDTree(points)
    best = np.inf
    for name in links:
        surface = meshes[name].sample(20000, seed=1)
        verts = np.asarray(meshes[name].vertices)
        d, _ = tree.query(np.concatenate([surface, verts]), k=1)
        best = min(best, float(d.min()))
    return best


@pytest.fixture(scope="module")
def spheres():  # type: ignore[no-untyped-def]
    return link_spheres(KR5)


def test_spheres_contain_the_link_surface(spheres) -> None:  # type: ignore[no-untyped-def]
    meshes = posed_meshes(KR5, np.zeros(6))
    centres = CollisionChecker(KR5, spheres=spheres).centers(np.zeros(6))
    for li, name in enumerate(KR5.link_names):
        if name not in meshes:
            continue
        sel = spheres.link == li
        pts = meshes[name].sample(5000, seed=7)
        d, _ = cKDTree(centres[sel]).query(pts, k=1)
        assert np.all(d <= spheres.radii[sel][0] + 1e-3), name
        assert spheres.radii[sel][0] < 0.04  # small spheres: a tight cover


def test_distance_field_is_a_tight_lower_bound_for_a_plane_and_a_sphere() -> None:
    h = 0.02
    slack = 2.0 * np.sqrt(3.0) * h  # the documented worst case
    plane = _plane(0.3, (-0.5, 0.5), (-0.5, 0.5))
    field = DistanceField(plane, h, pad=0.3)
    rng = np.random.default_rng(0)
    x = np.c_[rng.uniform(-0.3, 0.3, (300, 2)), rng.uniform(0.32, 0.55, 300)]
    true = x[:, 2] - 0.3
    got = field.distance(x)
    assert np.all(got <= true + 1e-9) and np.all(got >= true - slack)
    u = rng.normal(size=(20000, 3))
    ball = 0.2 * u / np.linalg.norm(u, axis=1, keepdims=True)
    field = DistanceField(ball, h, pad=0.3)
    y = rng.normal(size=(300, 3))
    y *= rng.uniform(0.27, 0.4, (300, 1)) / np.linalg.norm(y, axis=1, keepdims=True)
    exact, _ = cKDTree(ball).query(y, k=1)
    got = field.distance(y)
    assert np.all(got <= exact + 1e-9) and np.all(got >= exact - slack)
    assert np.mean(exact - got) < slack / 2


def test_tool_pushed_into_a_table_slows_then_stops_at_the_margin(spheres) -> None:  # type: ignore[no-untyped-def]
    table_z = 0.62
    table = _plane(table_z, (0.45, 1.5), (-0.5, 0.5))
    cfg = CollisionConfig(margin_m=0.05, slowdown_m=0.10)
    checker = CollisionChecker(KR5, cfg, table, spheres=spheres)
    scaler = CollisionScaler(checker, recheck_s=0.0)  # check every call: the factor law
    drag = EeDrag(KR5)
    q = HOME.copy()
    p0, r0, _ = drag.pose_jacobian(q)
    now = checker.clearance(q)
    statuses, tool_z, gaps, factors = [], [], [], []
    dt, dq = 0.01, np.zeros(6)
    for k in range(1, 500):
        target = p0 - np.array([0.0, 0.0, 0.002 * k])  # the hand pushes on, 0.2 m/s
        nxt = drag.solve(q, target, r0).q
        verdict = checker.check(q, nxt, now)
        # A follower whose speed the scaler sets (the command generator's role).
        factor = scaler(int(k * dt * 1e9), q, dq)
        step = verdict.q - q
        limit = 0.002 * factor
        length = np.linalg.norm(drag.point_at(verdict.q) - drag.point_at(q))
        if length > limit:
            step *= limit / length
        dq = step / dt
        q = q + step
        now = checker.clearance(q)
        statuses.append(verdict.status)
        factors.append(factor)
        tool_z.append(drag.point_at(q)[2])
        gaps.append(now.distance)
    assert "slow" in statuses and "stop" in statuses
    assert min(gaps) >= cfg.margin_m - 1e-9
    links = ("link_3", "link_4", "link_5", "link_6")
    true_end = _true_gap(q, table, links)
    # Stopped at the margin: early by at most a sphere's reach plus the field's slack.
    slack = spheres.radii.max() + 2.0 * np.sqrt(3.0) * cfg.field_spacing_m
    assert cfg.margin_m <= true_end <= cfg.margin_m + slack
    # Slowed: inside the band the factor is (gap - margin) / band, and the steps shrink.
    inside = [(g, f) for g, f in zip([checker.clearance(HOME).distance, *gaps[:-1]],
                                     factors, strict=True) if f < 1.0]
    assert len(inside) > 10
    for g, f in inside:
        assert f == pytest.approx(max(0.0, (g - cfg.margin_m) / cfg.slowdown_m), abs=0.05)
    steps = -np.diff(tool_z)
    assert steps[-50:].max() < 0.25 * steps[:20].min()
    kinds = [e.kind for e in scaler.events]
    assert kinds[0] == "collision_slowdown"
    # Backing out is free.
    up = drag.solve(q, drag.point_at(q) + np.array([0.0, 0.0, 0.01]), r0).q
    assert checker.check(q, up, now).status == "free"


def test_two_links_folding_onto_each_other_stop_at_the_margin(spheres) -> None:  # type: ignore[no-untyped-def]
    # Folding A3 toward its upper limit swings the forearm (link_4) onto the upper arm
    # (link_2). A wide margin makes the stop happen within the joint range.
    cfg = CollisionConfig(margin_m=0.10, slowdown_m=0.05)
    checker = CollisionChecker(KR5, cfg, None, spheres=spheres)
    assert ("link_2", "link_4") in checker.checked_pairs
    assert ("link_2", "link_3") not in checker.checked_pairs  # adjacent
    q = np.radians([0.0, -90.0, 100.0, 0.0, 0.0, 0.0])
    now = checker.clearance(q)
    stopped_by = None
    for _ in range(200):
        nxt = q.copy()
        nxt[2] = min(nxt[2] + 0.01, KR5.upper[2])
        verdict = checker.check(q, nxt, now)
        q, now = verdict.q, verdict.clearance
        if verdict.status == "stop":
            stopped_by = (now.link, now.other)
    assert stopped_by == ("link_2", "link_4")
    assert q[2] < KR5.upper[2] - 0.01
    meshes = posed_meshes(KR5, q)
    a = meshes["link_2"].sample(20000, seed=2)
    b = meshes["link_4"].sample(20000, seed=3)
    true_gap = float(cKDTree(a).query(b, k=1)[0].min())
    # The spheres reach up to one radius beyond each surface: the stop is that early.
    li = {n: i for i, n in enumerate(KR5.link_names)}
    slack = spheres.radii[spheres.link == li["link_2"]][0] \
        + spheres.radii[spheres.link == li["link_4"]][0]
    assert cfg.margin_m <= true_gap <= cfg.margin_m + slack + 0.01


def test_environment_leaves_out_the_robot_itself() -> None:
    q_seed = HOME
    body = robot_mesh(KR5, q_seed)
    table = _plane(0.0, (-1.0, 1.5), (-1.0, 1.0), 0.05)
    faces = np.zeros((0, 3), np.int64)
    mesh = SpatialMesh(np.concatenate([np.asarray(body.vertices), table]),
                       np.concatenate([np.asarray(body.faces), faces]))
    base2world = np.eye(4)
    base2world[:3, 3] = [2.0, -1.0, 0.8]
    world = SpatialMesh(mesh.vertices + base2world[:3, 3], mesh.faces)
    cfg = CollisionConfig()
    env = environment_points(world, KR5, base2world, q_seed, cfg)
    surf = np.asarray(body.sample(20000, seed=4))
    d, _ = cKDTree(surf).query(env, k=1)
    assert d.min() >= cfg.robot_clearance_m - 0.02
    on_table = np.abs(env[:, 2]) < 1e-9
    assert on_table.sum() > 0.9 * len(table)  # the table stays (bar the base's footprint)
    assert len(env) < len(sample_mesh(body.vertices, body.faces, cfg.env_spacing_m))


def test_clearance_is_free_far_from_everything(spheres) -> None:  # type: ignore[no-untyped-def]
    checker = CollisionChecker(KR5, CollisionConfig(), _plane(-2.0, (-1, 1), (-1, 1)),
                               spheres=spheres)
    verdict = checker.check(HOME, HOME + 0.01)
    assert verdict.status == "free" and verdict.factor == 1.0
    assert np.array_equal(verdict.q, HOME + 0.01)
