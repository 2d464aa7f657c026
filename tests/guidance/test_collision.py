"""Collision awareness against known geometry: planes, the robot's own links, a scan."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from hgcli.guidance.collision import CollisionChecker, CollisionConfig, link_spheres
from hgcli.guidance.collision_scaler import CollisionScaler
from hgcli.guidance.collision_scene import (
    DistanceField,
    environment_points,
    floating_fragments,
    sample_mesh,
)
from hgcli.guidance.config import GuideConfig
from hgcli.guidance.solver import GuidanceSolver
from hgcli.guidance.trajectory import CommandGenerator
from hgcli.robot import load_robot
from hgcli.robot.meshes import link_meshes, posed_meshes, robot_mesh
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


@pytest.mark.parametrize("shape, share", [((1, 1, 1), 0.0), ((1, 1, 1), 1.0), ((9, 1, 4), 0.1),
                                          ((23, 17, 31), 0.002), ((40, 33, 28), 0.05)])
def test_the_compiled_distance_transform_equals_scipys(shape: tuple[int, int, int],
                                                        share: float) -> None:
    """scipy.ndimage's exact Euclidean transform is the reference, on random occupancy
    (none, all, sparse, dense)."""
    from scipy import ndimage

    from hgcli.guidance.collision_kernels import EDT_FAR, squared_edt

    occupied = np.random.default_rng(7).random(shape) < share
    got = squared_edt(occupied, float(EDT_FAR))
    if not occupied.any():
        assert np.all(got == EDT_FAR)
        return
    want = ndimage.distance_transform_edt(~occupied)
    assert np.array_equal(got, (want * want).round().astype(np.float32))


@pytest.mark.parametrize("points, radius", [(0, 0.1), (1, 0.05), (500, 0.01), (4000, 0.12),
                                            (3000, 3.0)])
def test_the_compiled_bounded_nearest_query_equals_a_k_d_trees(points: int,
                                                               radius: float) -> None:
    """scipy's cKDTree with ``distance_upper_bound`` is the reference: clustered points and
    queries inside, on the edge of and far outside their box."""
    from hgcli.guidance.collision_scene import near_any, nearest

    rng = np.random.default_rng(points)
    pts = rng.normal(size=(points, 3)) * [1.0, 0.3, 0.05] + rng.integers(0, 3, (points, 1))
    queries = np.concatenate([rng.uniform(-2, 4, (3000, 3)), pts[:200] + 0.004,
                              rng.uniform(-50, 50, (50, 3))])
    got = nearest(pts, queries, radius)
    found = near_any(pts, queries, radius)
    if points == 0:
        assert np.all(np.isinf(got)) and not np.any(found)
        return
    want = cKDTree(pts).query(queries, k=1, distance_upper_bound=radius)[0]
    assert np.array_equal(np.isfinite(got), np.isfinite(want))
    assert np.array_equal(found, np.isfinite(want))
    np.testing.assert_allclose(got[np.isfinite(got)], want[np.isfinite(want)], rtol=1e-12)
    assert 0 < np.isfinite(got).sum() < len(queries)


def test_the_compiled_components_equal_scipys() -> None:
    """scipy.sparse.csgraph's connected components are the reference (labels compared as
    partitions: numbering may differ)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    from hgcli.guidance.collision_kernels import components

    rng = np.random.default_rng(3)
    n = 5000
    a, b = rng.integers(0, n, 3000), rng.integers(0, n, 3000)
    count, label = components(n, a, b)
    want_count, want = connected_components(
        coo_matrix((np.ones(len(a)), (a, b)), shape=(n, n)), directed=False)
    assert count == want_count
    pairs = np.unique(np.c_[label, want], axis=0)
    assert len(pairs) == count == len(np.unique(label))   # one to one
    assert np.all(label[a] == label[b])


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


CFG = GuideConfig()
ZONES = GuidanceSolver(KR5, np.eye(4), CFG, HOME).zones
CHECKED = [n for n in KR5.link_names if KR5.link_segment.get(n, 0) >= 2]
VERTS = {n: np.asarray(m.vertices) for n, m in link_meshes(KR5, "collision").items()
         if n in CHECKED}


def _rect(axis: int, at: float, lo: tuple[float, float], hi: tuple[float, float]
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A rectangle of two big triangles (vertices, faces) perpendicular to ``axis`` at
    ``at``, spanning ``lo``..``hi`` on the other two axes; and its box (lower, upper (3,))."""
    other = [i for i in range(3) if i != axis]
    verts = np.zeros((4, 3))
    verts[:, axis] = at
    verts[:, other[0]] = [lo[0], hi[0], hi[0], lo[0]]
    verts[:, other[1]] = [lo[1], lo[1], hi[1], hi[1]]
    return verts, np.array([[0, 1, 2], [0, 2, 3]]), verts.min(axis=0), verts.max(axis=0)


TABLE = _rect(2, 0.75, (0.5, -0.8), (1.6, 0.8))          # a table top in front
WALL = _rect(0, 1.12, (-1.0, 0.3), (1.0, 2.0))           # a wall behind it
LOW_TABLE = _rect(2, 0.62, (0.5, -0.8), (1.6, 0.8))
SURFACE = {n: np.concatenate([np.asarray(m.vertices), np.asarray(m.sample(6000, seed=5))])
           for n, m in link_meshes(KR5, "collision").items() if n in CHECKED}


def _scene(rects: list, spheres):  # type: ignore[no-untyped-def]
    cfg = CollisionConfig()
    pts = np.concatenate([sample_mesh(r[0], r[1], cfg.env_spacing_m) for r in rects])
    return CollisionChecker(KR5, cfg, pts, spheres=spheres,
                            env_cover=cfg.env_spacing_m / np.sqrt(3.0))


def _rect_gaps(q: np.ndarray, rects: list) -> np.ndarray:
    """Independent oracle (M,): the distance from the posed collision meshes (links checked
    against the cell: their vertices and 6,000 surface samples each) to the rectangles,
    for commands q (M, n), by clamping each point into each rectangle's box. Where the
    nearest point lies over a rectangle's face (a link above the table) it is a vertex,
    so the distance is exact. Links whose bounding ball is 20 cm clear count as 20 cm."""
    poses = KR5.link_poses(q)
    best = np.full(len(q), np.inf)
    for name, v in SURFACE.items():
        t = poses[name]
        centre = v.mean(axis=0)
        radius = np.linalg.norm(v - centre, axis=1).max()
        c = t[:, :3, :3] @ centre + t[:, :3, 3]
        ball = np.min([np.linalg.norm(c - np.clip(c, lo, hi), axis=1)
                       for _, _, lo, hi in rects], axis=0) - radius
        best = np.minimum(best, np.maximum(ball, 0.2))   # (a bound where not sampled)
        for i in np.flatnonzero(ball < 0.2):
            pts = v @ t[i, :3, :3].T + t[i, :3, 3]
            for _, _, lo, hi in rects:
                best[i] = min(best[i], np.linalg.norm(pts - np.clip(pts, lo, hi), axis=1).min())
    return best


def _drive(checker: CollisionChecker, q0: np.ndarray, targets: np.ndarray, *,
           realtime: bool, settle: int = 150) -> tuple[np.ndarray, CollisionScaler]:
    """The command generator and the scaler, cycle by cycle, as the drivers run them:
    a new target every 4 cycles (60 Hz frames at 250 Hz), then ``settle`` cycles holding
    the last. ``realtime``: the scaler also gets the acceleration and the target (as
    ``guide --realtime`` gives them); else position and velocity only (the offline
    driver). Returns the commanded positions (M, n)."""
    gen = CommandGenerator(KR5, CFG, q0, ZONES)
    scaler = CollisionScaler.for_guide(checker, KR5, velocity_scale=1.0,
                                       acceleration_scale=1.0, jerk_scale=1.0,
                                       cycle_ns=CFG.cycle_ns,
                                       speed_points=(ZONES.check_points, ZONES.check_segment))
    out = []
    for k in range(4 * len(targets) + settle):
        if k % 4 == 0 and k // 4 < len(targets):
            gen.set_target(targets[k // 4])
        t = k * CFG.cycle_ns
        f = (scaler(t, gen.p, gen.v, gen.a, gen.target) if realtime
             else scaler(t, gen.p, gen.v))
        gen.set_speed_scale(f)
        p, _, _ = gen.step()
        out.append(p.copy())
    return np.array(out), scaler


@pytest.fixture(scope="module")
def scenes(spheres):  # type: ignore[no-untyped-def]
    return {"table": (_scene([TABLE], spheres), [TABLE]),
            "corner": (_scene([LOW_TABLE, WALL], spheres), [LOW_TABLE, WALL])}


TOL = 1e-4   # m: the stated numerical tolerance of the margin property


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                 HealthCheck.function_scoped_fixture])
@given(st.sampled_from(["table", "corner"]), st.integers(0, 2**31 - 1), st.booleans(),
       st.floats(0.2, 1.2), st.booleans())
def test_commands_never_bring_a_gap_below_the_margin(scenes, scene, seed, realtime, speed,
                                                     retreat) -> None:  # type: ignore[no-untyped-def]
    # Random pushes (joint-space, toward the cell more often than not) at 0.2 to 1.2 rad/s
    # for 1.2 s, sometimes pulled back after; every commanded position is checked with
    # the independent distance and the checker's own clearance.
    checker, rects = scenes[scene]
    rng = np.random.default_rng(seed)
    q0 = HOME + rng.uniform(-0.25, 0.25, 6) * np.array([1, 1, 1, 1, 1, 0])
    if checker.clearance(q0).distance < checker.cfg.margin_m + 0.01:
        q0 = HOME.copy()       # (a start inside the margin can only back out)
    direction = rng.normal(size=6)
    direction[1:3] += 1.0          # A2 forward and A3 down bring the tool down
    direction /= np.linalg.norm(direction)
    times = np.arange(72) / 60.0
    targets = q0 + speed * times[:, None] * direction
    if retreat:
        targets = np.concatenate([targets, np.repeat(q0[None], 30, axis=0)])
    q, scaler = _drive(checker, q0, np.clip(targets, KR5.lower, KR5.upper),
                       realtime=realtime)
    true = _rect_gaps(q, rects)
    checked = np.array([checker.clearance(x).environment for x in q[::2]])
    m = checker.cfg.margin_m
    assert true.min() >= m - TOL
    # the certified gap the scaler kept at every commanded position
    assert scaler.min_clearance >= m - TOL
    # (The field's own reading at a position takes the best of its cell's eight corners,
    # so it steps between cells and can be a little below the certified gap: it has no
    # bound of its own, only this one.)
    # the check is conservative: a gap measured is never larger than the true one
    assert np.all(checked <= true[::2] + 1e-9)


@pytest.mark.parametrize("realtime", [False, True])
def test_push_into_a_table_slows_stops_near_the_margin_and_backs_out(scenes, realtime) -> None:  # type: ignore[no-untyped-def]
    checker, rects = scenes["table"]
    m = checker.cfg.margin_m
    down = np.array([0.0, 0.5, 0.5, 0.0, 0.0, 0.0])    # the tool goes down
    push = HOME + np.arange(150)[:, None] / 60.0 * 0.5 * down / np.linalg.norm(down)
    back = np.repeat(HOME[None], 90, axis=0)
    q, scaler = _drive(checker, HOME, np.concatenate([push, back]), realtime=realtime)
    true = _rect_gaps(q, rects)
    k_push = 4 * len(push)
    kinds = [e.kind for e in scaler.events]
    assert "collision_slowdown" in kinds and "collision_stop" in kinds
    assert kinds.index("collision_slowdown") < kinds.index("collision_stop")
    assert true.min() >= m - TOL
    # Stopped near the margin, not far above it: early by at most a sphere's radius, the
    # field's slack (2√3 x 2 cm), the scan's sampling and a brake's reach at crawl speed.
    slack = checker.spheres.radii.max() + 2 * np.sqrt(3.0) * 0.02 + 0.02 / np.sqrt(3) + 0.01
    assert true[:k_push].min() <= m + slack
    # the target keeps pushing, the robot comes to a crawl (under 0.03 rad/s) and stays
    held = q[k_push - 50:k_push]
    assert np.abs(np.diff(held, axis=0)).max() < 1e-4
    if realtime:
        # pulled back, the target tells the way out: it follows all the way home
        assert np.abs(q[-1] - HOME).max() < 1e-3
    else:
        # without the target any motion could close in: it backs out by short crawls
        assert true[-1] > true[k_push - 1] + 5e-4


def _check_point_speed(q: np.ndarray, dq: np.ndarray) -> float:
    """Oracle: the fastest check point's speed by central differences of the model's FK."""
    h = 1e-6
    fast = 0.0
    for seg in np.unique(ZONES.check_segment):
        local = ZONES.check_points[ZONES.check_segment == seg]
        ends = []
        for sign in (-1.0, 1.0):
            frame = KR5.segment_frames(q + sign * h * dq)[seg]
            ends.append(local @ frame[:3, :3].T + frame[:3, 3])
        fast = max(fast, float(np.linalg.norm(ends[1] - ends[0], axis=1).max() / (2 * h)))
    return fast


def test_inside_the_band_closing_in_the_links_may_reach_the_gaps_share_of_the_speed_limit(
        spheres) -> None:  # type: ignore[no-untyped-def]
    # A slow motion toward a table 10 cm away (half the band): the scale it gets must let
    # the same direction of motion reach, not exceed, half the Cartesian limit (a step
    # of 2^(1/8) below). The rule before capped it at its own entry speed times the gap's
    # factor, so a drag that entered the band slowly stayed that slow.
    checker = _scene([TABLE], spheres)
    q = HOME.copy()
    for _ in range(3):   # the tool down toward the table, until the gap is 10 cm
        gap = checker.clearance(q, 0.5).distance
        q[2] += (gap - 0.10) / 0.85   # A3 (lever about 0.85 m) lowers the forearm
    gap = checker.clearance(q, 0.5).distance
    assert abs(gap - 0.10) < 0.01
    scaler = CollisionScaler.for_guide(checker, KR5, velocity_scale=1.0,
                                       acceleration_scale=1.0, jerk_scale=1.0,
                                       cycle_ns=CFG.cycle_ns,
                                       speed_points=(ZONES.check_points, ZONES.check_segment))
    direction = np.array([0.0, 0.1, 0.3, 0.0, 1.0, 0.0])   # mostly the wrist, closing in
    dq = 0.02 * direction / np.max(np.abs(direction) / scaler.vmax)   # 2 % of the limits
    share = scaler(0, q, dq, np.zeros(6), q + 50 * dq)
    assert 0.0 < share < 1.0
    at_share = share * direction / np.max(np.abs(direction) / scaler.vmax)
    allowed = checker.factor(scaler.min_clearance) * scaler.cartesian_limit
    reached = _check_point_speed(q, at_share)
    assert allowed * 2 ** (-1 / 8) - 1e-3 <= reached <= allowed + 1e-3


def test_a_link_pairs_gap_is_only_moved_by_the_joints_between_them(spheres) -> None:  # type: ignore[no-untyped-def]
    # The arm upright, the wrist 16 cm from the upper arm (link_3 / link_5, inside the
    # braking reach of a swinging arm), nothing else near: swinging A1 to A3 moves the
    # two rigidly, so the robot must not brake for them. Before, every link pair's gap
    # was charged the whole arm's braking reach, and this motion braked.
    checker = CollisionChecker(KR5, CollisionConfig(), None, spheres=spheres)
    q0 = np.radians([0.0, -90.0, 90.0, 0.0, 0.0, 0.0])
    start = checker.clearance(q0, 0.5)
    assert {start.link, start.other} == {"link_3", "link_5"}
    assert 0.12 < start.distance < checker.threshold + 0.05
    target = q0 + np.array([0.25, 0.1, -0.15, 0.0, 0.0, 0.0])
    q, scaler = _drive(checker, q0, np.repeat(target[None], 60, axis=0), realtime=True,
                       settle=300)
    assert scaler.brakes == 0
    assert np.allclose(q[-1], target, atol=1e-3)            # it got there
    # the oracle: the pair's gap did not change (to the spheres' exactness)
    end = checker.clearance(q[-1], 0.5)
    assert abs(end.links - start.links) < 1e-6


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


def _grid_mesh(x: tuple[float, float], y: tuple[float, float], z: float, step: float
               ) -> tuple[np.ndarray, np.ndarray]:
    """A flat rectangle at height ``z`` triangulated on a ``step`` grid (vertices, faces)."""
    gx, gy = np.meshgrid(np.arange(x[0], x[1] + 1e-9, step), np.arange(y[0], y[1] + 1e-9, step),
                         indexing="ij")
    verts = np.c_[gx.ravel(), gy.ravel(), np.full(gx.size, z)]
    nx, ny = gx.shape
    i, j = np.meshgrid(np.arange(nx - 1), np.arange(ny - 1), indexing="ij")
    a = (i * ny + j).ravel()
    faces = np.concatenate([np.c_[a, a + ny, a + ny + 1], np.c_[a, a + ny + 1, a + 1]])
    return verts, faces.astype(np.int64)


def _speck(centre: list[float], size: float) -> tuple[np.ndarray, np.ndarray]:
    """One small floating triangle (a depth sensor's spurious return)."""
    c = np.asarray(centre)
    return c + size * np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.2], [0.0, 1.0, 0.5]]), \
        np.array([[0, 1, 2]])


def _concat(*parts: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    verts, faces, n = [], [], 0
    for v, f in parts:
        verts.append(v)
        faces.append(f + n)
        n += len(v)
    return np.concatenate(verts), np.concatenate(faces)


def test_floating_fragments_are_the_specks_not_what_touches_the_cell() -> None:
    # A table top in chunks whose seam vertices are duplicated (a headset delivers its
    # mesh in chunks): two halves and a 5 x 5 cm chunk at a corner; a 5 cm box (top and
    # one side) standing on it, sharing only positions with the top; three specks
    # floating 15 cm or more clear of everything.
    left = _grid_mesh((0.0, 0.5), (0.0, 0.6), 0.75, 0.05)
    right = _grid_mesh((0.5, 1.0), (0.0, 0.6), 0.75, 0.05)
    tiny = _grid_mesh((0.95, 1.0), (0.55, 0.6), 0.75, 0.05)
    box_top = _grid_mesh((0.3, 0.35), (0.3, 0.35), 0.80, 0.05)
    box_side = (np.array([[0.3, 0.3, 0.75], [0.35, 0.3, 0.75], [0.35, 0.3, 0.80],
                          [0.3, 0.3, 0.80]]), np.array([[0, 1, 2], [0, 2, 3]]))
    specks = [_speck([0.2, 0.2, 1.0], 0.04), _speck([0.7, 0.1, 0.9], 0.06),
              _speck([1.5, 0.0, 0.3], 0.03)]
    verts, faces = _concat(left, right, tiny, box_top, box_side, *specks)
    got = floating_fragments(verts, faces, 0.01)
    expected = np.zeros(len(faces), bool)
    expected[-3:] = True                       # the specks, one triangle each
    assert np.array_equal(got, expected)
    assert not floating_fragments(verts, faces, 0.0).any()   # 0: keep everything
    # the corner chunk 5 mm off its neighbour (beyond the 1 mm weld): a piece of its own
    # now, but it touches the table, so it stays; lifted 20 cm it floats and goes
    start = len(left[0]) + len(right[0])
    chunk = np.zeros(len(faces), bool)
    first = len(left[1]) + len(right[1])
    chunk[first:first + len(tiny[1])] = True
    for lift, gone in ((0.005, expected), (0.20, expected | chunk)):
        apart = verts.copy()
        apart[start:start + len(tiny[0]), 2] += lift
        assert np.array_equal(floating_fragments(apart, faces, 0.01), gone)
    # a speck 4 cm above the table touches it; once the table is what to ignore (as the
    # robot's own surface is), nothing large is near and it floats
    near_v, near_f = _concat(left, _speck([0.2, 0.2, 0.79], 0.03))
    assert not floating_fragments(near_v, near_f, 0.01).any()
    robot_part = np.zeros(len(near_v), bool)
    robot_part[:len(left[0])] = True
    assert floating_fragments(near_v, near_f, 0.01, ignore=robot_part)[-1]


def test_environment_drops_floating_specks_near_the_arm_but_keeps_the_cell() -> None:
    q_seed = HOME
    table = _grid_mesh((0.4, 1.4), (-0.6, 0.6), 0.0, 0.1)
    # Specks 15 to 25 cm off the arm (beyond robot_clearance_m), where the cell has nothing.
    elbow = KR5.joint_axes_world(q_seed)[0][3]
    specks = [_speck(list(elbow + off), 0.03) for off in
              ([0.0, 0.2, 0.0], [0.0, -0.2, 0.05], [0.0, 0.0, 0.25])]
    verts, faces = _concat(table, *specks)
    cfg = CollisionConfig()
    env = environment_points(SpatialMesh(verts, faces), KR5, np.eye(4), q_seed, cfg)
    kept = environment_points(SpatialMesh(verts, faces), KR5, np.eye(4), q_seed,
                              CollisionConfig(fragment_area_m2=0.0))
    assert np.all(np.abs(env[:, 2]) < 1e-9)              # only the table is left
    on_table = np.abs(kept[:, 2]) < 1e-9
    assert len(env) == on_table.sum() and (~on_table).sum() > 0   # the specks were the rest
    off_table = kept[~on_table]
    near = min(np.linalg.norm(off_table - s[0].mean(axis=0), axis=1).min() for s in specks)
    assert near < 0.05


def _seen_levers(checker: CollisionChecker, robot, poses: int, seed: int) -> np.ndarray:  # type: ignore[no-untyped-def]
    """Oracle: move one joint at a time a little from random configurations and measure
    how fast the sphere centres move (m per radian, or per metre), the largest seen."""
    rng = np.random.default_rng(seed)
    seen = np.zeros(robot.dof)
    for _ in range(poses):
        q = rng.uniform(robot.lower, robot.upper)
        before = checker.centers(q)
        for j in range(robot.dof):
            dq = np.zeros(robot.dof)
            dq[j] = 1e-4 if q[j] + 1e-4 <= robot.upper[j] else -1e-4
            moved = np.linalg.norm(checker.centers(q + dq) - before, axis=1) / 1e-4
            seen[j] = max(seen[j], float(moved.max()))
    return seen


def test_lever_arms_bound_every_sphere_move_and_are_tight_at_the_wrist(
        spheres, tmp_path) -> None:  # type: ignore[no-untyped-def]
    from tests.guidance.conftest import chain_urdf

    checker = CollisionChecker(KR5, spheres=spheres)
    seen = _seen_levers(checker, KR5, 300, 3)
    assert np.all(seen <= checker.lever + 1e-6)
    # a slide (±0.3 m, across the first axis) between two revolute joints, the joints'
    # origins 5 cm apart: the slide's stroke lengthens the first joint's lever arm (the
    # bound left it out before, and read 0.35 m where 0.6 m is reached)
    urdf = chain_urdf(tmp_path / "slide.urdf", [("revolute", "0 0 0.1", "0 0 0", "0 0 1"),
                                                ("prismatic", "0 0 0.05", "0 0 0", "1 0 0"),
                                                ("revolute", "0 0 0.05", "0 0 0", "0 1 0")])
    slide = load_robot(urdf)
    arm = CollisionChecker(slide)
    assert np.all(_seen_levers(arm, slide, 300, 4) <= arm.lever + 1e-6)
    # the wrist axes carry only the wrist and flange: their bounds are nearly reached (the
    # axis of A4 runs along the forearm, so its origin is 0.6 m from the wrist's spheres)
    assert np.all(checker.lever[3:] <= seen[3:] + 0.01)
    assert checker.lever[3] < 0.2


def test_clearance_is_free_far_from_everything(spheres) -> None:  # type: ignore[no-untyped-def]
    checker = CollisionChecker(KR5, CollisionConfig(), _plane(-2.0, (-1, 1), (-1, 1)),
                               spheres=spheres)
    verdict = checker.check(HOME, HOME + 0.01)
    assert verdict.status != "stop"
    assert np.array_equal(verdict.q, HOME + 0.01)
    assert checker.check(HOME, HOME).status == "free"


@pytest.mark.parametrize(("mode", "live"), [("joint", False), ("ee", False), ("joint", True)])
def test_guide_pushing_the_tool_into_a_table_keeps_every_command_outside_the_margin(
        tmp_path, mode, live) -> None:  # type: ignore[no-untyped-def]
    # End to end, the guide stage (offline, or the real-time loop): a palm
    # on the tool pushes it down at 10 cm/s into a scanned table for 3.5 s (joint
    # decomposition, or end-effector drag).
    from dataclasses import replace

    from hgcli.guidance.pipeline import guide_session
    from hgcli.guidance.realtime import RealtimeOptions, run_realtime
    from hgcli.session.model import SpatialMesh
    from tests.guidance.beyond_sessions import tool_push, track, write

    verts, faces, _, _ = TABLE
    t, right = tool_push(KR5, 4.0, [0.0, 0.0, -0.10])
    session = write(tmp_path / "s", KR5, track(t, right), HOME,
                    mesh=SpatialMesh(verts, faces.astype(np.int64)))
    base = GuideConfig(mode=mode)
    cfg = replace(base, collision=replace(base.collision, enabled=True))
    if live:
        # in real time: replayed faster, the hand would outrun the speed cap, and the
        # bounded lead would keep the robot from ever reaching the table
        traj = run_realtime(session, cfg, RealtimeOptions(speed=1.0)).trajectory
        col = traj.summary["realtime"]["collision"]
    else:
        traj = guide_session(session, cfg)
        col = traj.summary["collision"]
    m = cfg.collision.margin_m
    assert col["slowdowns"] + col["stops"] >= 1            # it came close
    # the summary counts what the trajectory's events say
    assert col["stops"] == sum(e.kind == "collision_stop" for e in traj.events)
    assert col["slowdowns"] == sum(e.kind == "collision_slowdown" for e in traj.events)
    assert col["min_clearance_m"] >= m - TOL
    true = _rect_gaps(traj.position, [TABLE])
    assert true.min() >= m - TOL
    # the tool went down until the check held it (not stopped far above the table)
    assert KR5.fk(traj.position[-1])[2, 3] < KR5.fk(HOME)[2, 3] - 0.05


def test_a_cached_sphere_hierarchy_is_used_only_when_it_holds_together(spheres) -> None:  # type: ignore[no-untyped-def]
    """The check a cached hierarchy must pass: the computed one passes; one whose bounding
    spheres no longer contain their members, whose order repeats a sphere or whose
    ranges overrun is refused (and would be computed afresh)."""
    from hgcli.guidance.collision import _hierarchy_sound, sphere_hierarchy

    good = sphere_hierarchy(spheres)
    sound = _hierarchy_sound(spheres)
    assert sound(good)
    shrunk = {**good, "sub_r": good["sub_r"] * 0.9}
    repeated = {**good, "order": np.r_[good["order"][:-1], good["order"][0]]}
    overrun = {**good, "sub_start": np.r_[good["sub_start"][:-1], len(spheres.radii) + 5]}
    wrong_type = {**good, "big_link": good["big_link"].astype(np.float64)}
    missing = {k: v for k, v in good.items() if k != "big_c"}
    for bad in (shrunk, repeated, overrun, wrong_type, missing):
        assert not sound(bad)
    checker = CollisionChecker(KR5, CollisionConfig())
    np.testing.assert_array_equal(checker._sub_c, good["sub_c"])
    np.testing.assert_array_equal(checker.spheres.centers, spheres.centers[good["order"]])
