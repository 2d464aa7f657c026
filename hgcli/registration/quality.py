"""How good a registration is: the paper's metric, and what it cannot see.

- ``rms_m``: the paper's metric, the RMS of the distances between the scene points near
  the registered robot (within the paper's 5 cm ICP gate) and the robot's surface (the
  tangent plane at the closest model point). ``model_rms_m`` is the other direction, every
  visible model point to its closest scene point, ungated: holes and mismatch count.
- ``fitness`` / ``inlier_rmse_m``: the fraction of model points that lie on the scene's
  surface within ``fitness_threshold_m`` (point-to-plane, matched up to 2 scene spacings
  away, so a sparse ``small`` cloud is not penalised for its spacing), and their RMSE.
- ``tight_fitness``: the same within ``tight_threshold_m`` (about 1.5 x the scan noise): a
  pose 1 cm off keeps its fitness at 2 cm but loses it here.
- visibility: a headset sees only part of the robot (not its underside, not what other
  links or the table hide, not what the walk never faced), so a right pose scores a
  fitness far below 1. ``coverage`` is the share of model points with any scene point
  within ``coverage_radius_m`` (or 3 scene spacings): the part the scan could show.
  ``visible_fitness`` and ``visible_tight_fitness`` are the fitnesses over that part only;
  the verdict gates on them, so a right pose of a half-seen robot passes and a wrong pose
  (which loses fitness where the scan does show surface) does not.
- bias: from the pose, robust point-to-plane least-squares steps, matched again after each
  until they settle, say where the data would move the robot (``bias_m``, ``bias_deg``;
  the first step alone, which sees only part of a 1 deg turn, is ``bias_step_m`` /
  ``bias_step_deg``); per link, a
  translation-only step (``link_offsets``) shows whether links agree. A converged, right
  pose has a step near zero; a pose held off by a wrong local minimum, a mismatching model
  or a fused neighbour has a step or a spread of link offsets that RMS and fitness miss.
- the model's uncertainty: a model that deviates from the robot holds the data's optimum
  off the truth; how far it may lie (``model_uncertainty``) is added to the bias before
  the bias gates, since the pose can be as far off as both together.
- ambiguity: the best other hypothesis (the robot turned about its vertical axis, or
  flipped) and how close its score comes (``ambiguity`` = its score / the best score).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from hgcli.frames import F64, invert, matrix_from_rotvec, rotation_angle_deg, transform_points
from hgcli.registration.config import DENSITY_SAMPLES, RegisterConfig
from hgcli.registration.plane_icp import kernel_weights
from hgcli.registration.sampling import Cloud

#: The paper's ICP gate: scene points this close to the registered robot count in its RMS.
PAPER_GATE_M = 0.05
#: At most this many robust steps settle the bias (a right pose settles in 3-6).
SETTLE_ITERATIONS = 10


@dataclass(frozen=True)
class Quality:
    """Numbers (``metrics``) and the judgement (``verdict``) of one registration."""

    metrics: dict[str, float]
    verdict: dict[str, Any]
    link_offsets: dict[str, list[float]]


def _skew_rows(p: F64, n: F64) -> F64:
    """Point-to-plane Jacobian rows (N, 6): d(residual)/d(rotation, translation)."""
    return np.concatenate([np.cross(p, n), n], axis=1)


def robust_step(points: F64, normals_at_match: F64, residual: F64, scale: float,
                translation_only: bool = False) -> tuple[F64, F64]:
    """A Tukey-weighted Gauss-Newton point-to-plane step and its standard errors.

    ``points`` (N, 3) are registered model points, ``normals_at_match`` (N, 3) the scene
    normals at their matches and ``residual`` (N,) the signed distances along them. Returns
    the step (6,) (rotation vector, translation; or (3,) translation) and its standard
    error (same shape) from the weighted residual scatter.
    """
    w = kernel_weights("tukey", residual, scale)
    jac = normals_at_match if translation_only else _skew_rows(points, normals_at_match)
    h = (jac * w[:, None]).T @ jac
    g = (jac * w[:, None]).T @ residual
    dim = jac.shape[1]
    h += np.eye(dim) * 1e-9 * max(np.trace(h), 1e-12)
    step: F64 = np.asarray(-np.linalg.solve(h, g), dtype=np.float64)
    dof = max(float(np.sum(w > 0)) - dim, 1.0)
    sigma2 = float(np.sum(w * residual**2) / dof)
    cov = sigma2 * np.linalg.inv(h)
    err: F64 = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    return step, err


def settle(scene: Cloud, tree: Any, model_points: F64, base2world: F64, scale: float,
           gate: float, max_iterations: int = SETTLE_ITERATIONS) -> tuple[float, float, F64]:
    """Where the data would move the robot: robust point-to-plane steps from the pose,
    matches found again after each, until the step is below 0.1 mm and 0.01 deg.

    One step alone sees a fraction of an error the size of its gate: a turn of 1-1.5 deg
    moves the far links by 2-3 cm, past ``scale``, so only the near links vote, and in a
    sparse scan the closest points slide along with the model. Settled, the move is close
    to the pose's real distance from the fit's optimum (measured against probes at known
    offsets in bench/register_table1.py). Returns the base's move (m), the turn (deg)
    and the settled pose (4, 4).
    """
    assert scene.normals is not None
    pose = base2world.copy()
    for _ in range(max_iterations):
        pts = transform_points(pose, model_points)
        dist, idx = tree.query(pts, k=1, distance_upper_bound=gate, workers=2)
        near = np.isfinite(dist)
        j = idx[near]
        n = scene.normals[j]
        res = np.einsum("ij,ij->i", pts[near] - scene.points[j], n)
        ok = np.abs(res) <= scale
        if ok.sum() < 30:
            break
        step, _ = robust_step(pts[near][ok], n[ok], res[ok], scale)
        delta = np.eye(4)
        delta[:3, :3] = matrix_from_rotvec(step[:3])
        delta[:3, 3] = step[3:]
        pose = delta @ pose
        if np.linalg.norm(step[3:]) < 1e-4 and np.degrees(np.linalg.norm(step[:3])) < 0.01:
            break
    moved = float(np.linalg.norm(pose[:3, 3] - base2world[:3, 3]))
    return moved, rotation_angle_deg(pose, base2world), pose


def _leave_one_link_out(pts: F64, n: F64, residual: F64, ok: Any, link: Any, links: int,
                        base: F64, scale: float) -> dict[str, float]:
    """How far the pose would move if one link were left out (the worst link; m, deg).

    A matching model's links agree, so leaving any one out barely moves the robust step
    (scan noise over thousands of points). A model whose links sit off the robot's holds
    the pose where its links' pulls balance; without one of them the balance shifts, by
    about as much as the pose can be trusted. ``pts``, ``n``, ``residual`` and ``ok`` are
    those of :func:`assess` (``ok`` the inliers) and ``base`` (3,) the base's position the
    step moves. The Tukey weights are those of the step with all links, so each link's
    share of the normal equations is subtracted instead of solved again.
    """
    w = kernel_weights("tukey", residual[ok], scale)
    jac = _skew_rows(pts[ok], n[ok])
    wj = jac * w[:, None]
    lk = link[ok]
    h_all = wj.T @ jac
    g_all = wj.T @ residual[ok]
    reg = np.eye(6) * 1e-9 * max(np.trace(h_all), 1e-12)
    step = -np.linalg.solve(h_all + reg, g_all)
    moves_t: list[F64] = []
    moves_r: list[F64] = []
    for li in range(links):
        mine = lk == li
        if mine.sum() < 40 or (~mine).sum() < 200:
            continue
        h = h_all - wj[mine].T @ jac[mine]
        g = g_all - wj[mine].T @ residual[ok][mine]
        d = -np.linalg.solve(h + reg, g) - step
        moves_t.append(np.cross(d[:3], base) + d[3:])
        moves_r.append(d[:3])
    out = {"link_jackknife_m": 0.0, "link_jackknife_deg": 0.0,
           "link_jackknife_se_m": 0.0, "link_jackknife_se_deg": 0.0}
    if moves_t:
        mt, mr = np.array(moves_t), np.array(moves_r)
        out["link_jackknife_m"] = float(np.max(np.linalg.norm(mt, axis=1)))
        out["link_jackknife_deg"] = float(np.degrees(np.max(np.linalg.norm(mr, axis=1))))
    if len(moves_t) >= 2:
        # the jackknife's standard error over the links: how far the pose would scatter
        # if the model's links were drawn again with errors like these
        k = len(moves_t)
        out["link_jackknife_se_m"] = float(np.sqrt((k - 1) / k * np.sum(
            (mt - mt.mean(axis=0)) ** 2)))
        out["link_jackknife_se_deg"] = float(np.degrees(np.sqrt((k - 1) / k * np.sum(
            (mr - mr.mean(axis=0)) ** 2))))
    return out


def _inflation(pts: F64, n: F64, model_normals: F64, residual: F64, scale: float,
               base: F64) -> dict[str, float]:
    """How far the pose moves if the model's surface may also sit off along its own
    normals by one common amount (a model too fat or too thin, or stretched about its
    links' frames): the robust step solved with and without that seventh unknown.

    A part seen from one side only cannot tell such an offset from a move of the robot,
    so the model's deviation moves the fit's optimum off the truth without making its
    links disagree; the pose's share of it shows here. Returns the offset (m, + outward)
    and the base's move (m) and turn (deg) between the two solutions.
    """
    w = kernel_weights("tukey", residual, scale)
    jac = np.concatenate([_skew_rows(pts, n), np.einsum("ij,ij->i", model_normals, n)[:, None]],
                         axis=1)
    wj = jac * w[:, None]
    h = wj.T @ jac
    g = wj.T @ residual
    h += np.eye(7) * 1e-9 * max(np.trace(h), 1e-12)
    free = -np.linalg.solve(h, g)
    fixed = -np.linalg.solve(h[:6, :6], g[:6])
    d = free[:6] - fixed
    return {"inflation_m": float(free[6]),
            "inflation_shift_m": float(np.linalg.norm(np.cross(d[:3], base) + d[3:])),
            "inflation_shift_deg": float(np.degrees(np.linalg.norm(d[:3])))}


def surface_fitness(scene: Cloud, tree: Any, pts: F64, lateral_gate: float,
                    threshold: float) -> tuple[float, float]:
    """Fraction of ``pts`` (N, 3) on the scene surface within ``threshold``, and their RMSE.

    A point counts when its nearest scene point is within ``lateral_gate`` and the scene's
    tangent plane there passes within ``threshold`` of it (point-to-plane distance).
    """
    dist, idx = tree.query(pts, k=1, distance_upper_bound=lateral_gate, workers=2)
    near = np.isfinite(dist)
    if not np.any(near):
        return 0.0, float("inf")
    assert scene.normals is not None
    j = idx[near]
    plane = np.abs(np.einsum("ij,ij->i", pts[near] - scene.points[j], scene.normals[j]))
    ok = plane <= threshold
    if not np.any(ok):
        return 0.0, float("inf")
    return float(ok.sum() / len(pts)), float(np.sqrt(np.mean(plane[ok] ** 2)))


def assess(scene: Cloud, model: Cloud, base2world: F64, link_names: tuple[str, ...],
           cfg: RegisterConfig, *, spacing: float = 0.0, ambiguity: float = 0.0,
           tree: Any = None) -> Quality:
    """Score ``base2world`` against the cleaned scene (with normals) for the visible model.

    ``spacing`` is the scene's point spacing (m): a model point is matched to a scene point
    up to 2 spacings away (and at least ``fitness_threshold_m``), then judged by its
    distance to the scene's tangent plane there.
    """
    from hgcli.registration.neighbours import NearestTree

    assert scene.normals is not None and model.normals is not None
    tree = tree if tree is not None else NearestTree(scene.points)
    pts = transform_points(base2world, model.points)
    dist, idx = tree.query(pts, k=1, workers=2)
    n = scene.normals[idx]
    residual = np.einsum("ij,ij->i", pts - scene.points[idx], n)
    near = dist <= max(cfg.fitness_threshold_m, 2.0 * spacing)
    plane = np.abs(residual)
    ok = near & (plane <= cfg.fitness_threshold_m)
    fit = float(ok.mean())
    inlier_rmse = float(np.sqrt(np.mean(plane[ok] ** 2))) if np.any(ok) else float("inf")
    tight = float(np.mean(near & (plane <= cfg.tight_threshold_m)))
    covered = dist <= max(cfg.coverage_radius_m, 3.0 * spacing)
    n_cov = max(int(covered.sum()), 1)
    coverage = float(covered.mean())
    visible_fit = float((ok & covered).sum() / n_cov)
    visible_tight = float((near & covered & (plane <= cfg.tight_threshold_m)).sum() / n_cov)
    # the paper's metric: scene points near the registered robot to the robot's surface
    model_normals = model.normals @ base2world[:3, :3].T
    s_dist, s_idx = NearestTree(pts).query(scene.points, k=1, distance_upper_bound=PAPER_GATE_M,
                                       workers=2)
    close = np.isfinite(s_dist)
    if np.any(close):
        j = s_idx[close]
        to_surface = np.einsum("ij,ij->i", scene.points[close] - pts[j], model_normals[j])
        paper_rms = float(np.sqrt(np.mean(to_surface**2)))
    else:
        paper_rms = float("inf")
    metrics: dict[str, float] = {
        "rms_m": paper_rms, "model_rms_m": float(np.sqrt(np.mean(dist**2))), "fitness": fit,
        "inlier_rmse_m": inlier_rmse, "tight_fitness": tight, "coverage": coverage,
        "visible_fitness": visible_fit, "visible_tight_fitness": visible_tight,
        "model_points": float(len(model)), "scene_points": float(len(scene)),
        "scene_spacing_m": float(spacing)}
    bias_t = bias_r = bias_err = float("nan")
    spread = float("nan")
    offsets: dict[str, list[float]] = {}
    if ok.sum() >= 30:
        step, err = robust_step(pts[ok], n[ok], residual[ok], cfg.fitness_threshold_m)
        # the step is about the world origin: the base moves by rot x base + t
        rot = step[:3]
        moved = np.cross(rot, base2world[:3, 3]) + step[3:]
        metrics["bias_step_m"] = float(np.linalg.norm(moved))
        metrics["bias_step_deg"] = float(np.degrees(np.linalg.norm(rot)))
        bias_err = float(np.linalg.norm(err[3:]))
        bias_t, bias_r, _ = settle(scene, tree, model.points, base2world,
                                   cfg.fitness_threshold_m,
                                   max(cfg.fitness_threshold_m, 2.0 * spacing))
        metrics["signed_residual_m"] = float(np.median(residual[ok]))
        link_steps = []
        link_weights: list[float] = []
        link_noise: list[float] = []
        link_fits = []
        assert model.link is not None
        # per link a wider gate than the pose's: a link whose mesh sits 2–5 cm off the
        # robot's must show its whole offset, not the part the fitness gate lets through
        wide = 2.0 * cfg.coverage_radius_m
        for li, name in enumerate(link_names):
            mine = covered & (model.link == li)
            if mine.sum() >= 40:
                link_fits.append(float((ok & mine).sum() / mine.sum()))
            sel = mine & (plane <= wide)
            if sel.sum() < 40:
                continue
            t, t_err = robust_step(pts[sel], n[sel], residual[sel], wide,
                                   translation_only=True)
            offsets[name] = [float(v) for v in t]
            link_steps.append(t)
            link_weights.append(float(sel.sum()))
            link_noise.append(float(np.linalg.norm(t_err)))
        if len(link_steps) >= 2:
            arr = np.array(link_steps)
            spread = float(np.max(np.linalg.norm(arr - np.median(arr, axis=0), axis=1)))
            wts = np.array(link_weights) / np.sum(link_weights)
            about = np.linalg.norm(arr - wts @ arr, axis=1)
            metrics["link_offset_rms_m"] = float(np.sqrt(wts @ about**2))
            metrics["link_offset_noise_m"] = float(np.sqrt(wts @ np.array(link_noise) ** 2))
        if link_fits:
            metrics["worst_link_visible_fitness"] = float(min(link_fits))
        metrics.update(_leave_one_link_out(pts, n, residual, ok, model.link, len(link_names),
                                           base2world[:3, 3], cfg.fitness_threshold_m))
        metrics.update(_inflation(pts[ok], n[ok], model_normals[ok], residual[ok],
                                  cfg.fitness_threshold_m, base2world[:3, 3]))
    metrics.update({"bias_m": bias_t, "bias_deg": bias_r, "bias_stderr_m": bias_err,
                    "link_spread_m": spread, "ambiguity": float(ambiguity)})
    unc_t, unc_r = model_uncertainty(metrics)
    metrics.update({"model_uncertainty_m": unc_t, "model_uncertainty_deg": unc_r})
    return Quality(metrics, judge(metrics, cfg), offsets)


#: What to do when the model is the problem (the verdict's reason says why it is).
MODEL_ADVICE = ("register with the robot's real description, a ROS package with package:// "
                "meshes (for the KR 5 arc ROS-Industrial's kuka_kr5_support): "
                "--robot URDF -p DIR")


def _by_density(cfg: RegisterConfig, big: float, small: float) -> float:
    """A limit at the scan's density: ``small`` at the paper's small (16,000 samples) and
    below, ``big`` at its big (256,000) and above, in between by the log of the sample
    count (a sparser scan's fitness and steps scatter more)."""
    lo, hi = np.log(DENSITY_SAMPLES["small"]), np.log(DENSITY_SAMPLES["big"])
    w = _unit(float((np.log(cfg.sample_count) - lo) / (hi - lo)))
    return small + w * (big - small)


def _jackknife_limits(cfg: RegisterConfig) -> tuple[float, float]:
    return (_by_density(cfg, cfg.mismatch_jackknife_m, cfg.mismatch_jackknife_small_m),
            _by_density(cfg, cfg.mismatch_jackknife_deg, cfg.mismatch_jackknife_small_deg))


def model_mismatch(metrics: dict[str, float], cfg: RegisterConfig) -> str | None:
    """Why the model does not fit the scanned robot, or None.

    The robot is found (most of the model lies where the scan has surface), yet its links
    disagree: leaving one link out moves the pose by more than ``mismatch_jackknife_m`` or
    ``mismatch_jackknife_deg`` (the pose is only where the links' pulls balance), each
    link's own best translation differs from the others' by more than
    ``mismatch_spread_m``, or some link finds less than ``mismatch_link_fitness`` of its
    seen surface in the scan (the ``_small`` limits for a sparse scan, in between for a
    density between the paper's two). The limits were
    calibrated on SDF scans of the matching and of perturbed models (bench/
    register_table1.py). A bad seed or a wrong pose shows instead as low coverage, or as
    a bias (the data pull the pose elsewhere): a pose the fit has not settled says nothing
    about the model.
    """
    if metrics.get("coverage", 0.0) < cfg.mismatch_min_coverage:
        return None
    _, _, max_bias, max_bias_deg = pose_gates(cfg)
    if metrics.get("bias_m", 0.0) > max_bias or metrics.get("bias_deg", 0.0) > max_bias_deg:
        return None
    spread = metrics.get("link_spread_m", float("nan"))
    worst = metrics.get("worst_link_visible_fitness", 1.0)
    jk_t = metrics.get("link_jackknife_m", 0.0)
    jk_r = metrics.get("link_jackknife_deg", 0.0)
    max_spread = _by_density(cfg, cfg.mismatch_spread_m, cfg.mismatch_spread_small_m)
    min_link = _by_density(cfg, cfg.mismatch_link_fitness, cfg.mismatch_link_fitness_small)
    max_jk_t, max_jk_r = _jackknife_limits(cfg)
    if jk_t > max_jk_t or jk_r > max_jk_r:
        why = (f"without one of its links the pose moves {1000 * jk_t:.0f} mm, "
               f"{jk_r:.2f} deg")
    elif np.isfinite(spread) and spread > max_spread:
        why = f"its links disagree by {1000 * spread:.0f} mm"
    elif worst < min_link:
        why = f"a link finds only {100 * worst:.0f} % of its seen surface in the scan"
    else:
        return None
    return f"the robot model does not fit the scanned robot ({why}): {MODEL_ADVICE}"


def model_deviates(metrics: dict[str, float], cfg: RegisterConfig) -> str | None:
    """A model that fits, but not closely: leaving one link out moves the pose by more
    than half the mismatch limits. A pose the verdict accepts stands with this as a
    warning; one it refuses for other reasons carries it as a reason too, so the user
    learns that a closer model may be the way out."""
    max_jk_t, max_jk_r = _jackknife_limits(cfg)
    jk_t = metrics.get("link_jackknife_m", 0.0)
    jk_r = metrics.get("link_jackknife_deg", 0.0)
    if jk_t <= 0.5 * max_jk_t and jk_r <= 0.5 * max_jk_r:
        return None
    spread = metrics.get("link_spread_m", float("nan"))
    # how far the links sit off the scan's surface is what the user can check against
    # their model; how far the pose moves without one of them is what it costs the pose
    by = f" by about {1000 * spread:.0f} mm" if np.isfinite(spread) else ""
    return (f"the robot model deviates from the scanned robot{by} (its links' own fits "
            f"disagree; without one of them the pose moves {1000 * jk_t:.1f} mm, "
            f"{jk_r:.2f} deg)")


def _unit(x: float) -> float:
    """``x`` clipped to [0, 1] (a confidence factor)."""
    return min(max(x, 0.0), 1.0)


def model_uncertainty(metrics: dict[str, float]) -> tuple[float, float]:
    """How far (m, deg) the model's own optimum may lie from the truth: the pose
    uncertainty the model's deviation causes.

    Two parts, independent, added in quadrature: the jackknife's standard error over the
    links (links whose surfaces sit off the robot's each pull the pose their own way; the
    optimum is only their balance), and the move the pose makes when the model's surface
    may sit off along its normals by one common amount (a model too fat, too thin or
    stretched, which the links' disagreement cannot show). A matching model scores well
    under a millimetre; metrics stored without them count as zero.
    """
    def part(key: str) -> float:
        v = metrics.get(key, 0.0)
        return float(v) if v is not None and np.isfinite(v) else 0.0

    return (float(np.hypot(part("link_jackknife_se_m"), part("inflation_shift_m"))),
            float(np.hypot(part("link_jackknife_se_deg"), part("inflation_shift_deg"))))


def pose_gates(cfg: RegisterConfig) -> tuple[float, float, float, float]:
    """The pose gates at the scan's density: min visible fitness, min visible tight
    fitness, max bias (m), max rotation bias (deg); a sparse scan has its own
    (``_small``), one between the paper's densities gates in between."""
    return (_by_density(cfg, cfg.min_visible_fitness, cfg.min_visible_fitness_small),
            _by_density(cfg, cfg.min_visible_tight_fitness,
                        cfg.min_visible_tight_fitness_small),
            _by_density(cfg, cfg.max_bias_m, cfg.max_bias_small_m),
            _by_density(cfg, cfg.max_bias_deg, cfg.max_bias_small_deg))


def judge(metrics: dict[str, float], cfg: RegisterConfig) -> dict[str, Any]:
    """The verdict: ok, a confidence in [0, 1], the reasons against and warnings.

    The gates (``min_coverage``, ``min_visible_fitness``, ``min_visible_tight_fitness``,
    ``max_bias_m``, ``max_bias_deg``, their ``_small`` forms for a sparse scan, and the
    model-mismatch limits) were calibrated on the SDF scan model, with the matching and
    with perturbed robot models, and are reported on the TSDF one
    (bench/register_table1.py, docs/benchmarks.md).
    """
    reasons: list[str] = []
    fit = metrics["fitness"]
    bias = metrics["bias_m"]
    cov = metrics.get("coverage", 1.0)
    vis = metrics.get("visible_fitness", fit)
    vis_tight = metrics.get("visible_tight_fitness", metrics["tight_fitness"])
    min_vis, min_tight, max_bias, max_bias_deg = pose_gates(cfg)
    if not np.isfinite(bias):
        reasons.append("too few model points match the scene to judge the pose")
    if cfg.min_fitness is not None and fit < cfg.min_fitness:
        reasons.append(f"fitness {fit:.2f} < {cfg.min_fitness:.2f}")
    if cov < cfg.min_coverage:
        reasons.append(f"only {100 * cov:.0f} % of the model lies where the scan has surface "
                       f"(< {100 * cfg.min_coverage:.0f} %): the robot is not where the pose "
                       "says, or the scan missed it")
    elif vis < min_vis:
        reasons.append(f"fitness over the part the scan shows {vis:.2f} < "
                       f"{min_vis:.2f}: the robot is not where the pose says")
    elif vis_tight < min_tight:
        reasons.append(f"tight fitness over the part the scan shows {vis_tight:.2f} < "
                       f"{min_tight:.2f}: the pose is off by about a centimetre")
    # the data put the pose at the model's own optimum, which a deviating model holds off
    # the truth: the pose can be as far off as the bias and that uncertainty together
    unc_t, unc_r = model_uncertainty(metrics)
    bias_r = metrics["bias_deg"]
    if np.isfinite(bias) and bias > max_bias:
        reasons.append(f"bias {1000 * bias:.1f} mm > {1000 * max_bias:.1f} mm: the data "
                       "pull the pose elsewhere")
    elif np.isfinite(bias) and bias + unc_t > max_bias:
        reasons.append(f"bias {1000 * bias:.1f} mm + the model's uncertainty "
                       f"{1000 * unc_t:.1f} mm > {1000 * max_bias:.1f} mm: even where the "
                       "data put it the pose may be a centimetre off")
    if np.isfinite(bias_r) and bias_r > max_bias_deg:
        reasons.append(f"rotation bias {bias_r:.2f} deg > {max_bias_deg:.2f} deg")
    elif np.isfinite(bias_r) and bias_r + unc_r > max_bias_deg:
        reasons.append(f"rotation bias {bias_r:.2f} deg + the model's uncertainty "
                       f"{unc_r:.2f} deg > {max_bias_deg:.2f} deg: even where the data put "
                       "it the pose may be a degree off")
    amb = metrics.get("ambiguity", 0.0)
    if amb >= cfg.ambiguity_ratio:
        reasons.append(f"ambiguous: another pose scores {100 * amb:.0f} % of the best")
    if cfg.max_rms_m is not None and metrics["rms_m"] > cfg.max_rms_m:
        reasons.append(f"rms {1000 * metrics['rms_m']:.1f} mm > gate "
                       f"{1000 * cfg.max_rms_m:.1f} mm")
    # confidence: each factor is 1 when clearly fine and falls towards 0 at its limit
    f_fit = _unit((vis - min_vis + 0.2) / 0.3)
    # 1 up to half the bias limit, 0.5 at the limit, 0 at 1.5 x the limit
    f_bias = _unit(1.5 - (bias + unc_t) / max_bias) if np.isfinite(bias) else 0.0
    f_amb = _unit((1.0 - amb) / (1.0 - 0.8))
    f_tight = _unit(vis_tight / 0.5)
    # links that each want to move differently: the model's shape is not the robot's (or
    # the joints at seed time are off); the pose is then only as good as the model
    warnings: list[str] = []
    spread = metrics.get("link_spread_m", float("nan"))
    f_spread = 1.0
    if np.isfinite(spread):
        f_spread = _unit(1.5 - spread / cfg.max_link_spread_m)
    # a model whose links pull the pose apart cannot promise a pose within a centimetre:
    # refuse, and say that the model is the problem; one that fits, but not closely, gets
    # a warning and the pose
    mismatch = model_mismatch(metrics, cfg)
    deviates = None if mismatch is not None else model_deviates(metrics, cfg)
    if mismatch is not None:
        reasons.insert(0, mismatch)
    elif deviates is not None:
        if reasons:  # refused for another reason (say a bias): the model may be why
            reasons.append(f"{deviates}: a closer model may register; {MODEL_ADVICE}")
        else:
            warnings.append(f"{deviates}: the pose is as good as the model, which may "
                            f"hold it about {1000 * unc_t:.1f} mm, {unc_r:.2f} deg off; "
                            f"for a closer one {MODEL_ADVICE}")
    elif np.isfinite(spread) and spread > 0.5 * cfg.max_link_spread_m:
        warnings.append(f"links disagree by {1000 * spread:.1f} mm: the model may not "
                        "match the robot (tool, cables, approximate meshes) or the "
                        f"joints at seed time, and may hold the pose about "
                        f"{1000 * unc_t:.1f} mm, {unc_r:.2f} deg off")
    confidence = round(f_fit * f_bias * f_amb * f_spread * (0.5 + 0.5 * f_tight), 3)
    return {"ok": not reasons, "confidence": confidence, "reasons": reasons,
            "warnings": warnings, "model_mismatch": mismatch is not None}


def ground_truth_error(base2world: F64, true_base2world: F64) -> dict[str, float]:
    """Translation (m) and rotation (deg) error of a pose against the truth."""
    d = invert(true_base2world) @ base2world
    return {"translation_m": float(np.linalg.norm(base2world[:3, 3] - true_base2world[:3, 3])),
            "rotation_deg": rotation_angle_deg(base2world, true_base2world),
            "translation_base_m": float(np.linalg.norm(d[:3, 3]))}
