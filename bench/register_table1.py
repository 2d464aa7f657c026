"""The paper's Table I on two scan models, calibrated on one and reported on the other.

Scans come from ``hgcli.sim.make_scan`` with both scan models: ``sdf`` (the solids
re-meshed, the model everything was tuned on) and ``tsdf`` (depth frames with
time-of-flight noise fused in a TSDF volume, held out), at the paper's two densities, with
tables 2–30 cm from the robot and seeds up to 30 cm / 60 deg off. On every scan, side by
side in one run:

- ``floor``: a robust point-to-plane fit started at the true pose (what the scan allows);
- ``hgcli``: hgcli's seeded registration from the seed;
- ``paper-ICP``: the paper's kind of registration, open3d point-to-point ICP from the seed
  (one level, 5 cm gate, no robust kernel);
- ``global``: hgcli's global registration without a seed (once per scan);
- probes: the verdict at the true pose moved by 2–30 mm and 0.2–3 deg (the poses a
  verdict must tell apart, which registrations alone rarely produce); for a perturbed
  model also moved from where a registration with it settles (``fit_pose``), which is
  what the verdict is judged on (the truth-centred ones are reported as a stress test).

``--real-description DIR`` runs the real-CAD bench instead (bench/register_real_cad.py).

The deviation curve registers perturbed models (``hgcli.sim.perturb``: per-link offsets,
hulls, decimation, a missing motor end, an extra box, scale) into scans of the built-in
robot, on both scan models and densities, with probes per model: success against the
model's p90 surface deviation (0–50 mm), and how often the verdict says the model is the
problem. The verdict's gates (the fitness gates per density and the model-mismatch
limits) are calibrated on the sdf rows of every model (coordinate descent: no pose >= 10
mm or 1 deg off accepted, then the most right poses of models with p90 <= 20 mm); the
settled bias's gates are set halfway between a right and a wrong pose (BIAS_GATES) and gate
the bias plus the model's uncertainty (``quality.model_uncertainty``); then the
confusion tables are reported on the tsdf rows, per model. ``--from-json FILE --rejudge``
calibrates again on the stored metrics and judges them with today's defaults, without
registering again.

    .venv/bin/python bench/register_table1.py            # full
    .venv/bin/python bench/register_table1.py --quick    # a few minutes
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import os
import platform
import re
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from hgcli.frames import rotation_angle_deg  # noqa: E402
from hgcli.registration import RegisterConfig, register_scan  # noqa: E402
from hgcli.registration.pipeline import prepare  # noqa: E402
from hgcli.registration.prepared import Timer  # noqa: E402
from hgcli.registration.quality import assess, judge  # noqa: E402
from hgcli.registration.seeded import yaw_about  # noqa: E402
from hgcli.robot import load_robot  # noqa: E402
from hgcli.sim import SimulateConfig, make_scan  # noqa: E402

PAPER_ICP = {"icp_method": "point_to_point", "levels_m": (0.01,), "first_correspondence_m": 0.05,
             "yaw_starts_deg": (0.0,), "kernel": "none", "coarse_backend": "open3d",
             "max_iterations": 50}
FLOOR = {"yaw_starts_deg": (0.0,), "levels_m": (0.01,), "first_correspondence_m": 0.03,
         "coarse_backend": "open3d"}
METHODS: dict[str, dict[str, Any]] = {"hgcli": {}, "paper-ICP": PAPER_ICP}
#: the verdict's gates searched in the calibration (RegisterConfig fields): the pose gates,
#: then the model-mismatch rule's limits (1.0 / 0.0: that check off)
GRID: dict[str, tuple[float, ...]] = {
    "min_coverage": (0.3, 0.4, 0.45, 0.5, 0.6),
    "min_visible_fitness": (0.6, 0.7, 0.75, 0.8, 0.85),
    "min_visible_tight_fitness": (0.0, 0.2, 0.3, 0.4, 0.5),
    "min_visible_fitness_small": (0.6, 0.65, 0.7, 0.75, 0.8),
    "min_visible_tight_fitness_small": (0.0, 0.2, 0.25, 0.3, 0.35, 0.4),
    "mismatch_jackknife_m": (0.002, 0.003, 0.004, 0.005, 0.006, 0.008, 0.01, 0.015, 1.0),
    "mismatch_jackknife_small_m": (0.003, 0.004, 0.005, 0.006, 0.008, 0.01, 0.015, 0.02,
                                   1.0),
    "mismatch_jackknife_deg": (0.1, 0.15, 0.2, 0.3, 0.4, 0.6, 1.0, 180.0),
    "mismatch_jackknife_small_deg": (0.15, 0.2, 0.3, 0.4, 0.6, 1.0, 1.5, 180.0),
    "mismatch_link_fitness": (0.0, 0.4, 0.5, 0.55, 0.6, 0.65, 0.7, 0.75),
    "mismatch_link_fitness_small": (0.0, 0.3, 0.35, 0.4, 0.45, 0.5),
    "mismatch_spread_m": (0.012, 0.015, 0.02, 0.03, 0.05, 1.0),
    "mismatch_spread_small_m": (0.03, 0.05, 0.08, 1.0),
}
#: a model this close to the robot (p90 surface deviation, m) must register: its right
#: poses count in the calibration's "right accepted"; a farther one's may be refused
NEAR_P90_M = 0.020
#: the perturbed models of the deviation curve: (kind, amount)
PERTURBED = (("offset", 0.005), ("offset", 0.01), ("offset", 0.02), ("offset", 0.035),
             ("offset", 0.05), ("hull", 0.0), ("simplify", 0.1), ("missing", 0.25),
             ("extra", 0.08), ("scale", 0.03))
GOOD = (0.005, 0.5)
BAD = (0.010, 1.0)
#: the settled bias estimates how far the pose is from where the data put it: its gates
#: are not fitted, they sit halfway between a right and a wrong pose (7.5 mm, 0.75 deg),
#: at both densities (fitted on sdf they landed on the last sdf wrong pose's value, with
#: no margin for a scan model they had not seen)
BIAS_GATES = {"max_bias_m": (GOOD[0] + BAD[0]) / 2, "max_bias_deg": (GOOD[1] + BAD[1]) / 2,
              "max_bias_small_m": (GOOD[0] + BAD[0]) / 2,
              "max_bias_small_deg": (GOOD[1] + BAD[1]) / 2}


def cell_config(i: int, density: str, scan_model: str, rng_seed: int) -> SimulateConfig:
    """Cell i: the table 2–30 cm away (2–10 cm for three cells in five), random joints/pose."""
    rng = np.random.default_rng([rng_seed, i])
    table = float(rng.uniform(0.02, 0.10)) if i % 5 < 3 else float(rng.uniform(0.10, 0.30))
    joints = (rng.uniform(-60, 60), rng.uniform(-110, -50), rng.uniform(50, 120),
              rng.uniform(-40, 40), rng.uniform(-60, 60), 0.0)
    pose = (float(rng.uniform(-0.5, 0.5)), float(rng.uniform(-0.5, 0.5)), 0.0,
            float(rng.uniform(-180, 180)))
    return SimulateConfig(density=density, scan_model=scan_model,  # type: ignore[arg-type]
                          table_distance_m=table, joints_deg=joints, base_pose=pose,
                          tool=False, cables=False, seed_rng=1000 + i, seed_error=(0.0, 0.0))


def draw_seed(truth: np.ndarray, rng: np.random.Generator, max_dist: float = 0.30,
              max_deg: float = 60.0) -> tuple[np.ndarray, float, float]:
    dist = float(rng.uniform(0.0, max_dist))
    deg = float(rng.uniform(-max_deg, max_deg))
    seed = yaw_about(truth, deg)
    ang = rng.uniform(-np.pi, np.pi)
    seed[:2, 3] += dist * np.array([np.cos(ang), np.sin(ang)])
    return seed, dist, abs(deg)


METRIC_KEYS = ("fitness", "tight_fitness", "coverage", "visible_fitness",
               "visible_tight_fitness", "bias_m", "bias_deg", "bias_step_m", "bias_step_deg",
               "ambiguity", "link_spread_m", "worst_link_visible_fitness", "link_jackknife_m",
               "link_jackknife_deg", "rms_m", "link_jackknife_se_m", "link_jackknife_se_deg",
               "inflation_m", "inflation_shift_m", "inflation_shift_deg", "signed_residual_m",
               "link_offset_rms_m", "link_offset_noise_m", "scene_spacing_m")


def _row(reg: Any, truth: np.ndarray) -> dict[str, Any]:
    g = reg.ground_truth_error
    signed = reg.robot_base2world[:3, 3] - truth[:3, 3]
    return {"t_err_m": g["translation_m"], "r_err_deg": g["rotation_deg"],
            "signed_m": [float(v) for v in signed], "verdict_ok": bool(reg.success),
            "model_mismatch": bool(reg.verdict.get("model_mismatch")),
            "metrics": {k: reg.metrics.get(k) for k in METRIC_KEYS},
            "time_s": reg.timing_s["total"], "cpu_s": reg.timing_s["cpu_total"]}


def run(scan: Any, robot: Any, seed: np.ndarray | None, density: str, **opts: Any) -> dict[
        str, Any]:
    method = "global" if seed is None else "seeded"
    cfg = RegisterConfig(density=density, method=method, **opts)  # type: ignore[arg-type]
    try:
        reg = register_scan(scan.mesh, robot, scan.joints, seed, cfg,
                            true_base2world=scan.robot_base2world)
    except Exception as err:  # a refusal to run is a result too
        return {"error": f"{type(err).__name__}: {err}", "t_err_m": 1.0, "r_err_deg": 180.0,
                "verdict_ok": False, "model_mismatch": False, "metrics": {}}
    return _row(reg, scan.robot_base2world)


def fit_pose(scan: Any, robot: Any, density: str) -> np.ndarray:
    """Where a registration with ``robot`` settles on ``scan`` from the true pose (the
    floor's fit): with a model that deviates from the scanned robot, its optimum, off the
    truth by what the deviation costs."""
    cfg = RegisterConfig(density=density, method="seeded", **FLOOR)  # type: ignore[arg-type]
    reg = register_scan(scan.mesh, robot, scan.joints, scan.robot_base2world, cfg)
    return np.asarray(reg.robot_base2world, dtype=np.float64)


def probes(scan: Any, robot: Any, density: str, rng: np.random.Generator,
           count: int, centre: np.ndarray | None = None) -> list[dict[str, Any]]:
    """The verdict's metrics at known small moves from ``centre`` (the true pose if None),
    each scored against the true pose.

    Centred on the truth, they ask the verdict about poses around the truth. With a model
    that deviates, no registration returns those: its fit moves off the truth to the
    model's own optimum (``fit_pose``). Centred there, they stand for the poses a
    registration with that model does return (stopped short, in a near minimum)."""
    cfg = RegisterConfig(density=density)  # type: ignore[arg-type]
    truth = scan.robot_base2world
    base = truth if centre is None else centre
    prep = prepare(scan.mesh, robot, scan.joints, base, cfg, Timer())
    out = []
    for k in range(count):
        t = [0.0, 0.002, 0.004, 0.007, 0.010, 0.014, 0.02, 0.03][k % 8]
        deg = float(rng.choice([0.0, 0.2, 0.4, 0.7, 1.0, 1.5, 3.0]))
        pose = yaw_about(base, deg * rng.choice([-1, 1]))
        d = rng.normal(size=3)
        pose[:3, 3] += t * d / np.linalg.norm(d)
        q = assess(prep.scene, prep.model, pose, robot.link_names, cfg, spacing=prep.spacing)
        out.append({"t_err_m": float(np.linalg.norm(pose[:3, 3] - truth[:3, 3])),
                    "r_err_deg": rotation_angle_deg(pose, truth), "density": density,
                    "centre": "truth" if centre is None else "fit",
                    "metrics": {k: q.metrics.get(k) for k in METRIC_KEYS},
                    "verdict_ok": bool(q.verdict["ok"])})
    return out


def _good(r: dict[str, Any]) -> bool:
    return bool(r["t_err_m"] <= GOOD[0] and r["r_err_deg"] <= GOOD[1])


def _bad(r: dict[str, Any]) -> bool:
    return bool(r["t_err_m"] >= BAD[0] or r["r_err_deg"] >= BAD[1])


@functools.lru_cache(maxsize=64)
def _at_density(cfg: RegisterConfig, density: str) -> RegisterConfig:
    return dataclasses.replace(cfg, density=density)  # type: ignore[arg-type]


def _judged(r: dict[str, Any], cfg: RegisterConfig) -> dict[str, Any] | None:
    """The verdict on a row's stored metrics, with the gates of ``cfg`` at its density."""
    m = {k: (float("nan") if v is None else v) for k, v in (r.get("metrics") or {}).items()}
    if not m or not np.isfinite(m.get("fitness", float("nan"))):
        return None
    m.setdefault("worst_link_visible_fitness", 1.0)
    return judge(m, _at_density(cfg, r.get("density", "big")))


def _accepts(r: dict[str, Any], cfg: RegisterConfig) -> bool:
    v = _judged(r, cfg)
    return bool(v is not None and v["ok"])


def _mismatch(r: dict[str, Any], cfg: RegisterConfig) -> bool:
    v = _judged(r, cfg)
    return bool(v is not None and v["model_mismatch"])


def confusion(rows: list[dict[str, Any]], cfg: RegisterConfig) -> dict[str, Any]:
    good = [r for r in rows if _good(r)]
    bad = [r for r in rows if _bad(r)]
    mid = [r for r in rows if not _good(r) and not _bad(r)]
    return {"good": len(good), "good_refused": sum(not _accepts(r, cfg) for r in good),
            "bad": len(bad), "bad_accepted": sum(_accepts(r, cfg) for r in bad),
            "bad_model_line": sum(_mismatch(r, cfg) for r in bad),
            "between": len(mid), "between_accepted": sum(_accepts(r, cfg) for r in mid)}


def _score(rows: list[dict[str, Any]], cfg: RegisterConfig) -> tuple[int, int, int]:
    """No wrong pose accepted first; then the right, then the in-between poses of models
    near the robot (p90 <= NEAR_P90_M) accepted."""
    bad = good = mid = 0
    for r in rows:
        ok = _accepts(r, cfg)
        near = r.get("model_p90_m", 0.0) <= NEAR_P90_M
        if _bad(r):
            bad += ok
        elif _good(r):
            good += ok and near
        else:
            mid += ok and near
    return -bad, good, mid


def calibrate(rows: list[dict[str, Any]], start: RegisterConfig,
              passes: int = 3) -> dict[str, float]:
    """The gates that accept the most right poses (of models near the robot) while
    accepting no wrong one: coordinate descent over GRID from ``start`` with the bias
    gates at BIAS_GATES, each gate set in
    turn to the middle of the values that score best (the farthest from both failure
    edges), until nothing changes."""
    cfg = dataclasses.replace(start, **BIAS_GATES)
    for _ in range(passes):
        changed = False
        for key, values in GRID.items():
            scores = [_score(rows, dataclasses.replace(cfg, **{key: v})) for v in values]
            best = max(scores)
            ties = [v for v, sc in zip(values, scores, strict=True) if sc == best]
            value = ties[len(ties) // 2]
            if value != getattr(cfg, key):
                cfg = dataclasses.replace(cfg, **{key: value})
                changed = True
        if not changed:
            break
    return {k: float(getattr(cfg, k)) for k in (*BIAS_GATES, *GRID)}


def verdict_rows(res: dict[str, Any], scan_model: str, model: str | None = None,
                 probe_centre: str = "fit") -> list[dict[str, Any]]:
    """The rows a verdict judges on one scan model: registrations with a verdict (hgcli,
    global) and probes of the matching model, and the deviation sweep's registrations and
    probes; ``model`` ("offset 0", "hull 0" …) keeps one model's.

    ``probe_centre`` picks a perturbed model's probes: "fit", those around the model's own
    optimum (the poses its registrations return; the matching model's optimum is the
    truth), or "truth", those around the true pose (poses no registration with that model
    returns, a stress test)."""
    out: list[dict[str, Any]] = []
    if model in (None, "offset 0"):
        out += [r | {"model_p90_m": 0.0} for k, v in res["rows"].items()
                if k.startswith(scan_model + "/") and k.split("/")[2] in ("hgcli", "global")
                for r in v if not r.get("error")]
        out += [r | {"model_p90_m": 0.0} for r in res["probe_rows"][scan_model]]
    for d in res["deviation"]:
        if d["scan"] != scan_model or (model is not None and _model_name(d) != model):
            continue
        matching = _model_name(d) == "offset 0"
        out += [r | {"model_p90_m": d["p90_m"]} for r in d["rows"] if not r.get("error")]
        out += [r | {"model_p90_m": d["p90_m"]} for r in d["probe_rows"]
                if r.get("centre", "truth") == probe_centre
                or (matching and probe_centre == "fit" and r.get("centre", "truth") == "truth")]
    return out


def _model_name(d: dict[str, Any]) -> str:
    return f"{d['kind']} {d['amount']:g}"


def judge_all(res: dict[str, Any], cfg: RegisterConfig, label: str) -> None:
    """The confusion tables (overall, models near / far, per model) and the deviation
    rows' verdicts, with ``cfg`` (in place)."""
    models = list(dict.fromkeys(_model_name(d) for d in res["deviation"]))
    p90 = {_model_name(d): d["p90_m"] for d in res["deviation"]}
    tables: dict[str, Any] = {}
    for scan_model in ("sdf", "tsdf"):
        rows = verdict_rows(res, scan_model)
        tables[f"{scan_model}, all models"] = confusion(rows, cfg)
        tables[f"{scan_model}, models p90 <= 20 mm"] = confusion(
            [r for r in rows if r["model_p90_m"] <= NEAR_P90_M], cfg)
        tables[f"{scan_model}, models p90 > 20 mm"] = confusion(
            [r for r in rows if r["model_p90_m"] > NEAR_P90_M], cfg)
        tables[f"{scan_model}, models p90 <= 20 mm, registrations only"] = confusion(
            [r for r in rows if r["model_p90_m"] <= NEAR_P90_M and "centre" not in r
             and "error" in r], cfg)
        # the stress test: perturbed models' probes around the truth, which the data of
        # a deviating model pull to its own optimum
        tables[f"{scan_model}, models p90 <= 20 mm, with probes around the truth"] = confusion(
            [r for r in verdict_rows(res, scan_model, probe_centre="truth")
             if r["model_p90_m"] <= NEAR_P90_M], cfg)
    per_model = {m: confusion(verdict_rows(res, "tsdf", m), cfg) | {"p90_m": p90[m]}
                 for m in models}
    # the held-out wrong poses the verdict lets through, each with what it measured
    slipped = []
    for m in ["offset 0", *models]:
        for r in verdict_rows(res, "tsdf", m):
            if _bad(r) and _accepts(r, cfg):
                slipped.append({"model": m, "density": r.get("density", "big"),
                                # registrations keep an "error" field, probes have none
                                "kind": "registration" if "error" in r else "probe",
                                "t_err_m": r["t_err_m"], "r_err_deg": r["r_err_deg"],
                                "metrics": r["metrics"]})
    for key, rows_ in res["rows"].items():  # the first table's "verdict ok" too
        for r in rows_:
            r["verdict_ok"] = _accepts(r, cfg)
        if rows_ and key in res["summary"]:
            res["summary"][key]["verdict_ok_rate"] = float(np.mean([r["verdict_ok"]
                                                                   for r in rows_]))
    for d in res["deviation"]:
        for r in d["rows"]:
            r["verdict_ok"] = _accepts(r, cfg)
            r["model_mismatch"] = _mismatch(r, cfg)
        d["summary"] = summarise(d["rows"])
        d["wrong_accepted"] = sum(r["verdict_ok"] and _bad(r) for r in d["rows"])
        d["right_refused"] = sum(not r["verdict_ok"] and _good(r) for r in d["rows"])
    res["calibration"][label] = {"confusion": tables, "per_model_tsdf": per_model,
                                 "wrong_accepted_tsdf": slipped,
                                 "gates": {k: getattr(cfg, k) for k in (*BIAS_GATES, *GRID)}}


def rejudge(res: dict[str, Any]) -> None:
    """Calibrate again on a result file's stored sdf metrics, and judge them with those
    gates and with today's defaults (in place; no registration runs again)."""
    gates = calibrate(verdict_rows(res, "sdf"), RegisterConfig())
    res["calibration"]["gates"] = gates
    chosen: dict[str, Any] = gates
    judge_all(res, dataclasses.replace(RegisterConfig(), **chosen), "calibrated")
    judge_all(res, RegisterConfig(), "defaults_now")
    res["rejudged"] = True


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    if not rows:
        return {"trials": 0}
    t = np.array([r["t_err_m"] for r in rows])
    rot = np.array([r["r_err_deg"] for r in rows])
    signed = np.array([r.get("signed_m", [np.nan] * 3) for r in rows])
    times = [r["time_s"] for r in rows if "time_s" in r]
    cpus = [r["cpu_s"] for r in rows if "cpu_s" in r]
    return {
        "trials": len(rows), "errors": sum("error" in r for r in rows),
        "t_err_median_m": float(np.median(t)), "t_err_p95_m": float(np.percentile(t, 95)),
        "r_err_median_deg": float(np.median(rot)), "r_err_p95_deg": float(np.percentile(rot, 95)),
        "within_5mm_05deg": float(np.mean((t <= 0.005) & (rot <= 0.5))),
        "within_10mm_1deg": float(np.mean((t <= 0.010) & (rot <= 1.0))),
        "signed_median_m": [float(v) for v in np.nanmedian(signed, axis=0)]
        if np.isfinite(signed).any() else None,
        "verdict_ok_rate": float(np.mean([r["verdict_ok"] for r in rows])),
        "model_mismatch_rate": float(np.mean([r.get("model_mismatch", False) for r in rows])),
        "link_spread_median_m": float(np.nanmedian([
            np.nan if r["metrics"].get("link_spread_m") is None else r["metrics"]["link_spread_m"]
            for r in rows])) if any(r.get("metrics") for r in rows) else None,
        "time_median_s": float(np.median(times)) if times else None,
        "cpu_median_s": float(np.median(cpus)) if cpus else None,
    }


def _mm(v: float | None) -> str:
    return "—" if v is None or not np.isfinite(v) else f"{1000 * v:.1f}"


def _pct(v: float | None) -> str:
    return "—" if v is None else f"{100 * v:.0f} %"


def _conf(c: dict[str, Any]) -> str:
    return (f"{c['good']} | {c['good_refused']} "
            f"({100 * c['good_refused'] / max(c['good'], 1):.1f} %) | {c['bad']} | "
            f"{c['bad_accepted']} | {c.get('bad_model_line', '—')} | {c['between']} | "
            f"{c['between_accepted']}")


def markdown(res: dict[str, Any]) -> str:
    lines = [
        "## Registration (the paper's Table I, on two scan models)", "",
        f"`{res['command']}` ({res['cells']} cells per scan model and density; tables 2–30 cm "
        "from the robot; seeds uniform up to 30 cm and 60 deg off; the machine was shared "
        f"with other jobs, load average {', '.join(f'{v:.1f}' for v in res['load_average'])}"
        "; 'verdict ok' with the gates of the last judgement below). `sdf` is the scan "
        "model everything was tuned on, `tsdf` the held-out one "
        "(depth frames with time-of-flight noise fused in a TSDF volume). `floor` is a "
        "robust point-to-plane fit started at the true pose: what the scan allows. "
        "`paper-ICP` is the paper's kind: open3d point-to-point ICP from the seed.", "",
        "| scan | density | method | trials | ≤ 5 mm / 0.5° | ≤ 10 mm / 1° | t err median "
        "/ p95 (mm) | rot err median / p95 (deg) | signed median x, y, z (mm) | verdict ok "
        "| time s (cpu) |",
        "|---|---|---|---|---|---|---|---|---|---|---|"]
    for key, s in res["summary"].items():
        if not s.get("trials"):
            continue
        scan, density, method = key.split("/")
        sm = ", ".join(f"{1000 * v:+.2f}" for v in s["signed_median_m"])
        tm = "—" if s["time_median_s"] is None else \
            f"{s['time_median_s']:.2f} ({s['cpu_median_s']:.2f})"
        lines.append(
            f"| {scan} | {density} | {method} | {s['trials']} | {_pct(s['within_5mm_05deg'])} "
            f"| {_pct(s['within_10mm_1deg'])} | {_mm(s['t_err_median_m'])} / "
            f"{_mm(s['t_err_p95_m'])} | {s['r_err_median_deg']:.2f} / "
            f"{s['r_err_p95_deg']:.2f} | {sm} | {_pct(s['verdict_ok_rate'])} | {tm} |")
    r = res["ratio_to_floor"]
    lines += ["", "hgcli's median over the floor's (same scans): " + "; ".join(
        f"{k} {v:.2f}×" for k, v in r.items()) + "."]
    cal = res["calibration"]
    final = "defaults_now" if res.get("rejudged") else "calibrated"
    lines += ["", "### The verdict, calibrated on sdf, reported on tsdf", "",
              "The settled bias's gates are not fitted, they sit halfway between a right "
              "and a wrong pose, and gate the bias plus the model's uncertainty (how far "
              "the model's own optimum may lie from the truth): " + ", ".join(
                  f"`{k} = {v:g}`" for k, v in cal["gates"].items() if k in BIAS_GATES) + ". "
              "The other gates were chosen on the sdf rows of every model (registrations of "
              "the matching and the perturbed models, and probes at known offsets): " +
              ", ".join(f"`{k} = {v:g}`" for k, v in cal["gates"].items()
                        if k not in BIAS_GATES) + ". "
              "A pose is *right* within 5 mm and 0.5°, *wrong* at 10 mm or 1° and more; "
              "'model line' counts the wrong poses refused with \"the robot model does not "
              "fit\".", "",
              "| gates | rows | right | right refused | wrong | wrong accepted | model line "
              "| between | between accepted |", "|---|---|---|---|---|---|---|---|---|"]
    names = {"calibrated": "calibrated", "defaults_now": "today's defaults",
             "defaults_before": "before (run time)"}
    for label in ("calibrated", "defaults_now", "defaults_before"):
        if label not in cal:
            continue
        for key, c in cal[label]["confusion"].items():
            if label == "defaults_before" and not key.startswith("tsdf"):
                continue
            role = " (calibration)" if key.startswith("sdf") else " (held out)"
            lines.append(f"| {names[label]} | {key.replace(',', role + ',', 1)} | "
                         f"{_conf(c)} |")
    if res.get("rejudged"):
        lines += ["", "\"today's defaults\" are the stored metrics judged again with the "
                  "`[register]` defaults as shipped (`--from-json … --rejudge`): " +
                  ", ".join(f"`{k} = {v:g}`" for k, v in cal[final]["gates"].items()) + "."]
    lines += ["", f"Per model, tsdf (held out), {names[final]}, both densities, "
              "registrations and probes:", "",
              "| model | p90 deviation (mm) | right | right refused | wrong | wrong accepted "
              "| model line | between | between accepted |",
              "|---|---|---|---|---|---|---|---|---|"]
    for m, c in cal[final]["per_model_tsdf"].items():
        lines.append(f"| {m} | {_mm(c['p90_m'])} | {_conf(c)} |")
    slipped = cal[final].get("wrong_accepted_tsdf", [])
    lines += ["", f"Wrong poses accepted on tsdf (held out), {names[final]}: "
              f"{len(slipped)}" + (":" if slipped else "."), ""]
    if slipped:
        lines += ["| model | density | kind | t err (mm) | rot err (deg) | settled bias (mm, "
                  "deg) | one-step bias (mm, deg) | visible fitness / tight | worst link |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for r in slipped:
            m = r["metrics"]
            step = ("—" if m.get("bias_step_m") is None else
                    f"{_mm(m['bias_step_m'])}, {m['bias_step_deg']:.2f}")
            lines.append(
                f"| {r['model']} | {r['density']} | {r['kind']} | {_mm(r['t_err_m'])} | "
                f"{r['r_err_deg']:.2f} | {_mm(m.get('bias_m'))}, {m.get('bias_deg', 0):.2f} | "
                f"{step} | {m.get('visible_fitness', 0):.2f} / "
                f"{m.get('visible_tight_fitness', 0):.2f} | "
                f"{m.get('worst_link_visible_fitness') or 1.0:.2f} |")
        lines.append("")
    lines += ["", "### Success against model deviation (tsdf scans, hgcli seeded)", "",
              "| model | p90 deviation (mm) | median / p99 (mm) | density | trials | ≤ 10 mm / "
              "1° | ≤ 10 mm / 1° and accepted | t err median (mm) | rot err median (deg) | "
              "verdict ok | wrong accepted | right refused | 'model does not fit' |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for d in res["deviation"]:
        if d["scan"] != "tsdf":
            continue
        s = d["summary"]
        both = np.mean([r["verdict_ok"] and r["t_err_m"] <= BAD[0] and r["r_err_deg"] <= BAD[1]
                        for r in d["rows"]])
        lines.append(f"| {_model_name(d)} | {_mm(d['p90_m'])} | "
                     f"{_mm(d['median_m'])} / {_mm(d['p99_m'])} | {d['density']} | "
                     f"{s['trials']} | {_pct(s['within_10mm_1deg'])} | {_pct(float(both))} | "
                     f"{_mm(s['t_err_median_m'])} | {s['r_err_median_deg']:.2f} | "
                     f"{_pct(s['verdict_ok_rate'])} | {d['wrong_accepted']} | "
                     f"{d['right_refused']} | {_pct(s['model_mismatch_rate'])} |")
    lines += ["", f"Machine: {res['machine']}; whole run {res['wall_s'] / 60:.0f} min. Raw "
              "numbers: `bench/results/register_table1.json`."]
    return "\n".join(lines)


def write_docs(md: str, path: Path) -> None:
    text = path.read_text()
    new = re.sub(r"(<!-- register:start -->\n).*?(\n<!-- register:end -->)",
                 lambda m: m.group(1) + md + m.group(2), text, flags=re.S)
    path.write_text(new)


def _rounded(value: Any) -> Any:
    if isinstance(value, float):
        return float(f"{value:.4g}") if np.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _rounded(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_rounded(v) for v in value]
    if isinstance(value, np.generic):
        return _rounded(value.item())
    return value


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--cells", type=int, default=3, help="cells per scan model and density")
    ap.add_argument("--seeds", type=int, default=4, help="seeded trials per scan")
    ap.add_argument("--probes", type=int, default=24, help="offset probes per scan")
    ap.add_argument("--deviation-cells", type=int, default=2)
    ap.add_argument("--deviation-seeds", type=int, default=3)
    ap.add_argument("--deviation-probes", type=int, default=12,
                    help="offset probes per deviation scan and model")
    ap.add_argument("--quick", action="store_true", help="1 cell, 2 seeds: a smoke run")
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results"
                    / "register_table1.json")
    ap.add_argument("--docs", type=Path, default=ROOT / "docs" / "benchmarks.md")
    ap.add_argument("--no-docs", action="store_true")
    ap.add_argument("--rng", type=int, default=7)
    ap.add_argument("--from-json", type=Path, help="only render a result file into the docs")
    ap.add_argument("--rejudge", action="store_true",
                    help="with --from-json: judge the stored metrics again with today's "
                         "[register] defaults (no registration runs again)")
    ap.add_argument("--real-description", type=Path, metavar="DIR",
                    help="instead: scan the real arm's description (the kuka_kr5_support "
                         "package folder, supplied by you) and register it with itself and "
                         "with the built-in kr5_arc (bench/register_real_cad.py)")
    ap.add_argument("--real-urdf", type=Path, metavar="FILE",
                    help="with --real-description: its URDF (default: the one *.urdf in DIR)")
    ap.add_argument("--real-cells", type=int, default=2,
                    help="with --real-description: cells per scan model and density")
    ap.add_argument("--real-seeds", type=int, default=3,
                    help="with --real-description: seeded trials per scan and model")
    args = ap.parse_args()
    if args.real_description:
        from register_real_cad import run_real

        run_real(args.real_description, args.real_urdf, cells=args.real_cells,
                 seeds=args.real_seeds, rng_seed=args.rng,
                 out=args.out.with_name("register_real_cad.json"),
                 docs=None if args.no_docs else args.docs)
        return
    if args.from_json:
        res = json.loads(args.from_json.read_text())
        if args.rejudge:
            rejudge(res)
            args.from_json.write_text(json.dumps(_rounded(res), separators=(",", ":")) + "\n")
        write_docs(markdown(res), args.docs)
        return
    if args.quick:
        args.cells, args.seeds, args.probes = 1, 2, 8
        args.deviation_cells, args.deviation_seeds, args.deviation_probes = 1, 1, 4
    import open3d as o3d

    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    t_start = time.perf_counter()
    robot = load_robot("kr5_arc")
    rng = np.random.default_rng(args.rng)
    rows: dict[str, list[dict[str, Any]]] = {}
    probe_rows: dict[str, list[dict[str, Any]]] = {"sdf": [], "tsdf": []}
    floors: dict[str, list[float]] = {}
    dev_scans: dict[str, list[Any]] = {}
    # warm the caches (imports, model cloud): a CLI run pays these once per process
    warm = make_scan(cell_config(0, "small", "sdf", args.rng), robot=robot)
    register_scan(warm.mesh, robot, warm.joints, warm.robot_base2world, RegisterConfig())
    for scan_model in ("sdf", "tsdf"):
        for density in ("big", "small"):
            for i in range(args.cells):
                scan = make_scan(cell_config(i, density, scan_model, args.rng), robot=robot)
                key = f"{scan_model}/{density}"
                if i < args.deviation_cells:
                    dev_scans.setdefault(key, []).append(scan)
                truth = scan.robot_base2world
                floor = run(scan, robot, truth, density, **FLOOR) | {"density": density}
                rows.setdefault(f"{key}/floor", []).append(floor)
                floors.setdefault(key, []).append(floor["t_err_m"])
                rows.setdefault(f"{key}/global", []).append(
                    run(scan, robot, None, density) | {"density": density})
                for _ in range(args.seeds):
                    seed, dist, deg = draw_seed(truth, rng)
                    for name, opts in METHODS.items():
                        row = run(scan, robot, seed, density, **opts)
                        row.update({"seed_dist_m": dist, "seed_deg": deg, "cell": i,
                                    "density": density})
                        rows.setdefault(f"{key}/{name}", []).append(row)
                probe_rows[scan_model] += probes(scan, robot, density, rng, args.probes)
                print(f"{key} cell {i + 1}/{args.cells} done, "
                      f"{time.perf_counter() - t_start:.0f} s", flush=True)
    # the deviation curve on both scan models: sdf to calibrate the model-mismatch rule
    # on, tsdf held out
    deviation = []
    with tempfile.TemporaryDirectory() as tmp:
        from hgcli.sim.perturb import perturbed_robot

        for kind, amount in (("offset", 0.0), *PERTURBED):
            pm = perturbed_robot(robot, kind, amount, Path(tmp), seed=5)  # type: ignore[arg-type]
            for key, scans in dev_scans.items():
                scan_model, density = key.split("/")
                drows: list[dict[str, Any]] = []
                dprobes: list[dict[str, Any]] = []
                for scan in scans:
                    for _ in range(args.deviation_seeds):
                        seed, _, _ = draw_seed(scan.robot_base2world, rng)
                        drows.append(run(scan, pm.robot, seed, density) | {"density": density})
                    dprobes += probes(scan, pm.robot, density, rng, args.deviation_probes)
                    dprobes += probes(scan, pm.robot, density, rng, args.deviation_probes,
                                      centre=fit_pose(scan, pm.robot, density))
                deviation.append({
                    "kind": kind, "amount": amount, "scan": scan_model, "density": density,
                    **pm.deviation, "probe_rows": dprobes,
                    "rows": [{k: r.get(k) for k in ("t_err_m", "r_err_deg", "verdict_ok",
                                                    "metrics", "model_mismatch", "density",
                                                    "error")} for r in drows]})
            print(f"deviation {kind} {amount}: p90 {1000 * pm.deviation['p90_m']:.1f} mm, "
                  f"{time.perf_counter() - t_start:.0f} s", flush=True)
    summary = {k: summarise(v) for k, v in rows.items()}
    ratio = {}
    for key in floors:
        h = summary.get(f"{key}/hgcli", {})
        f = summary.get(f"{key}/floor", {})
        if h.get("trials") and f.get("t_err_median_m"):
            ratio[key] = h["t_err_median_m"] / f["t_err_median_m"]
    res: dict[str, Any] = {
        "command": "python bench/register_table1.py" + (" --quick" if args.quick else ""),
        "cells": args.cells, "summary": summary, "ratio_to_floor": ratio,
        "calibration": {}, "deviation": deviation,
        "load_average": os.getloadavg(),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, shared",
        "wall_s": time.perf_counter() - t_start,
        "rows": {k: [{f: r.get(f) for f in ("t_err_m", "r_err_deg", "signed_m", "verdict_ok",
                                            "seed_dist_m", "seed_deg", "error", "metrics",
                                            "density")}
                     for r in v] for k, v in rows.items()},
        "probe_rows": probe_rows,
    }
    # the verdict: calibrated on sdf, reported on tsdf; the gates at run time side by side
    judge_all(res, RegisterConfig(), "defaults_before")
    gates = calibrate(verdict_rows(res, "sdf"), RegisterConfig())
    res["calibration"]["gates"] = gates
    chosen: dict[str, Any] = gates
    judge_all(res, dataclasses.replace(RegisterConfig(), **chosen), "calibrated")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(_rounded(res), separators=(",", ":")) + "\n")
    md = markdown(res)
    print(md)
    if not args.no_docs:
        write_docs(md, args.docs)


if __name__ == "__main__":
    main()
