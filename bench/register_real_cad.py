"""Registration of the real KR 5 arc's CAD, held out: `register_table1.py --real-description`.

The robot scanned is the real arm's description, ROS-Industrial's ``kuka_kr5_support``
(its CAD meshes), which the user supplies: it is never copied into this project. hgcli's
simulator scans it with both scan models (``sdf``, ``tsdf``) at the paper's two densities,
tables 2–30 cm away (Table I's cells), and each scan is registered, side by side in one
run, with the real description and with the built-in ``kr5_arc``:

- ``floor``: a robust point-to-plane fit started at the true pose (what the scan allows
  with that model);
- ``seeded``: hgcli's seeded registration from seeds up to 30 cm / 60 deg off;
- ``global``: hgcli's global registration without a seed (once per scan).

Each row keeps the ground-truth error, the verdict, its reasons and warnings, and whether
it said that the model does not fit. Nothing here was calibrated: neither the real CAD
nor these scans were seen by any threshold.

The built-in model's surface deviation from the real CAD is measured with trimesh (areas)
and open3d (distances), symmetric and area-weighted like ``hgcli.sim.perturb``: per link
in the link frames, and for the whole arm posed at several joint configurations (a point
counts against the nearest surface of any link).

    .venv/bin/python bench/register_table1.py --real-description DIR [--real-urdf FILE]

DIR is the ``kuka_kr5_support`` package folder; FILE its URDF, expanded from
``urdf/kr5_arc.xacro`` with ``xacro`` (default: the one ``*.urdf`` under DIR).
"""

from __future__ import annotations

import json
import os
import platform
import re
import time
from pathlib import Path
from typing import Any

import numpy as np

from hgcli.registration import RegisterConfig, register_scan
from hgcli.robot import RobotModel, load_robot
from hgcli.sim import make_scan

#: Joint configurations (deg) at which the posed deviation is measured: the home pose,
#: the wrist turned, and three working poses across the range Table I's cells draw from.
CONFIGURATIONS_DEG = ((0, -90, 90, 0, 0, 0), (0, -90, 90, 0, 90, 0),
                      (30, -70, 100, 20, -40, 0), (-45, -100, 60, -30, 30, 0),
                      (10, -60, 120, 0, -60, 0))


def real_robot(description: Path, urdf: Path | None) -> RobotModel:
    """The real description: ``urdf`` (or the one ``*.urdf`` under ``description``), its
    ``package://`` meshes looked up in ``description`` and its parent."""
    if urdf is None:
        found = sorted(description.rglob("*.urdf"))
        if len(found) != 1:
            raise SystemExit(
                f"error: {description} holds {len(found)} .urdf files, not one: expand "
                "urdf/kr5_arc.xacro with xacro and pass it as --real-urdf FILE")
        urdf = found[0]
    return load_robot(urdf, package_paths=[description, description.parent])


def _percentiles(d: np.ndarray, w: np.ndarray) -> dict[str, float]:
    order = np.argsort(d)
    cdf = np.cumsum(w[order]) / w.sum()

    def pct(p: float) -> float:
        return float(d[order[min(int(np.searchsorted(cdf, p / 100.0)), len(d) - 1)]])

    return {"median_m": pct(50), "p90_m": pct(90), "p99_m": pct(99), "max_m": float(d.max())}


def posed_deviation(a: RobotModel, b: RobotModel, q: np.ndarray, kind: str,
                    seed: int = 0) -> dict[str, float]:
    """Symmetric, area-weighted surface distance (m) between two robots posed at ``q``:
    points on each whole arm to the other's nearest surface."""
    from hgcli.robot.meshes import robot_mesh
    from hgcli.sim.perturb import _area_points, _distance

    rng = np.random.default_rng(seed)
    ma = robot_mesh(a, q, kind=kind)  # type: ignore[arg-type]
    mb = robot_mesh(b, q, kind=kind)  # type: ignore[arg-type]
    dists, weights = [], []
    for x, y in ((ma, mb), (mb, ma)):
        pts = _area_points(x, rng)
        dists.append(_distance(pts, y))
        weights.append(np.full(len(pts), float(x.area) / len(pts)))
    return _percentiles(np.concatenate(dists), np.concatenate(weights))


def deviations(real: RobotModel, builtin: RobotModel) -> dict[str, Any]:
    """The built-in model against the real CAD: per link (link frames) and posed."""
    from hgcli.robot.meshes import link_meshes
    from hgcli.sim.perturb import surface_deviation

    out: dict[str, Any] = {}
    for kind in ("visual", "collision"):
        a = link_meshes(real, kind)  # type: ignore[arg-type]
        b = link_meshes(builtin, kind)  # type: ignore[arg-type]
        out[kind] = {
            "per_link_frames": surface_deviation(a, b, seed=1),
            "links": {n: surface_deviation({n: a[n]}, {n: b[n]}, seed=1)
                      for n in a if n in b},
            "posed": [{"joints_deg": list(q), **posed_deviation(
                real, builtin, np.radians(np.asarray(q, float)), kind, seed=2)}
                for q in CONFIGURATIONS_DEG]}
    return out


def _row(reg: Any, model: str, method: str, meta: dict[str, Any]) -> dict[str, Any]:
    g = reg.ground_truth_error
    return meta | {
        "model": model, "method": method, "t_err_m": g["translation_m"],
        "r_err_deg": g["rotation_deg"], "verdict_ok": bool(reg.success),
        "model_mismatch": bool(reg.verdict.get("model_mismatch")),
        "reasons": list(reg.verdict.get("reasons", [])),
        "warnings": list(reg.verdict.get("warnings", [])),
        "confidence": reg.verdict.get("confidence"), "time_s": reg.timing_s["total"],
        "metrics": {k: reg.metrics.get(k) for k in (
            "fitness", "visible_fitness", "visible_tight_fitness", "coverage", "bias_m",
            "bias_deg", "link_spread_m", "link_jackknife_m", "link_jackknife_deg",
            "worst_link_visible_fitness")}}


def _register(scan: Any, model: RobotModel, seed: np.ndarray | None, density: str,
              method: str, **opts: Any) -> Any:
    cfg = RegisterConfig(density=density, method=method, **opts)  # type: ignore[arg-type]
    return register_scan(scan.mesh, model, scan.joints, seed, cfg,
                         true_base2world=scan.robot_base2world)


def registrations(real: RobotModel, builtin: RobotModel, cells: int, seeds: int,
                  rng_seed: int) -> list[dict[str, Any]]:
    """Every scan of the real CAD registered with both models (floor, seeded, global)."""
    from register_table1 import FLOOR, cell_config, draw_seed

    rng = np.random.default_rng(rng_seed)
    models = {"real description": real, "built-in kr5_arc": builtin}
    rows: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    for scan_model in ("sdf", "tsdf"):
        for density in ("big", "small"):
            for i in range(cells):
                scan = make_scan(cell_config(i, density, scan_model, rng_seed), robot=real)
                truth = scan.robot_base2world
                meta = {"scan": scan_model, "density": density, "cell": i}
                draws = [draw_seed(truth, rng) for _ in range(seeds)]
                for name, model in models.items():
                    rows.append(_row(_register(scan, model, truth, density, "seeded",
                                               **FLOOR), name, "floor", meta))
                    rows.append(_row(_register(scan, model, None, density, "global"), name,
                                     "global", meta))
                    for seed, dist, deg in draws:
                        rows.append(_row(_register(scan, model, seed, density, "seeded"),
                                         name, "seeded",
                                         meta | {"seed_dist_m": dist, "seed_deg": deg}))
                print(f"real CAD {scan_model}/{density} cell {i + 1}/{cells}, "
                      f"{time.perf_counter() - t0:.0f} s", flush=True)
    return rows


def summary(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    out = []
    keys = dict.fromkeys((r["scan"], r["density"], r["model"], r["method"]) for r in rows)
    for scan, density, model, method in keys:
        sel = [r for r in rows if (r["scan"], r["density"], r["model"], r["method"])
               == (scan, density, model, method)]
        t = np.array([r["t_err_m"] for r in sel])
        rot = np.array([r["r_err_deg"] for r in sel])
        good = (t <= 0.005) & (rot <= 0.5)
        bad = (t >= 0.010) | (rot >= 1.0)
        ok = np.array([r["verdict_ok"] for r in sel])
        out.append({
            "scan": scan, "density": density, "model": model, "method": method,
            "trials": len(sel), "within_5mm_05deg": float(good.mean()),
            "within_10mm_1deg": float(((t <= 0.010) & (rot <= 1.0)).mean()),
            "t_err_median_m": float(np.median(t)), "r_err_median_deg": float(np.median(rot)),
            "verdict_ok": float(ok.mean()), "right_refused": int(np.sum(good & ~ok)),
            "right": int(good.sum()), "wrong": int(bad.sum()),
            "wrong_accepted": int(np.sum(bad & ok)),
            "model_line": float(np.mean([r["model_mismatch"] or any(
                "does not fit" in x for x in r["reasons"]) for r in sel])),
            "warned": float(np.mean([bool(r["warnings"]) for r in sel]))})
    return out


def _mm(v: float) -> str:
    return f"{1000 * v:.1f}"


def markdown(res: dict[str, Any]) -> str:
    lines = [
        "## Registration of the real KR 5 arc's CAD (held out)", "",
        f"`{res['command']}` (DIR: ROS-Industrial's `kuka_kr5_support`, supplied at run time "
        "and never copied into the project; its URDF expanded from `kr5_arc.xacro`). The "
        "simulator scans the real arm's CAD (visual meshes) with both scan models, "
        f"{res['cells']} cells per scan model and density (Table I's cells: tables 2–30 cm "
        f"away), {res['seeds']} seeds each up to 30 cm / 60°; each scan is registered with "
        "the real description and with the built-in `kr5_arc`. No threshold was tuned on "
        "any of it. The machine was shared, load average "
        f"{', '.join(f'{v:.1f}' for v in res['load_average'])}.", "",
        "| scan | density | model | method | trials | ≤ 5 mm / 0.5° | ≤ 10 mm / 1° | t err "
        "median (mm) | rot err median (deg) | verdict ok | right refused | wrong accepted | "
        "'model does not fit' | warned |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for s in res["summary"]:
        lines.append(
            f"| {s['scan']} | {s['density']} | {s['model']} | {s['method']} | {s['trials']} "
            f"| {100 * s['within_5mm_05deg']:.0f} % | {100 * s['within_10mm_1deg']:.0f} % | "
            f"{_mm(s['t_err_median_m'])} | {s['r_err_median_deg']:.2f} | "
            f"{100 * s['verdict_ok']:.0f} % | {s['right_refused']} of {s['right']} | "
            f"{s['wrong_accepted']} of {s['wrong']} | {100 * s['model_line']:.0f} % | "
            f"{100 * s['warned']:.0f} % |")
    lines += ["", "What a user registering the real arm with the built-in model is told "
              "(one seeded run, tsdf, big):", ""]
    example = next((r for r in res["rows"] if r["model"] == "built-in kr5_arc"
                    and r["method"] == "seeded" and r["scan"] == "tsdf"
                    and r["density"] == "big"), None)
    if example is not None:
        for text in example["reasons"] + example["warnings"]:
            lines.append(f"> {text}")
    lines += ["", "The built-in model's surfaces against the real CAD (symmetric, "
              "area-weighted; median / p90 / p99 in mm):", "",
              "| meshes | measured | median | p90 | p99 |", "|---|---|---|---|---|"]
    for kind, d in res["deviation"].items():
        pl = d["per_link_frames"]
        lines.append(f"| {kind} | per link, link frames | {_mm(pl['median_m'])} | "
                     f"{_mm(pl['p90_m'])} | {_mm(pl['p99_m'])} |")
        for p in d["posed"]:
            q = ", ".join(f"{v:g}" for v in p["joints_deg"])
            lines.append(f"| {kind} | whole arm at ({q})° | {_mm(p['median_m'])} | "
                         f"{_mm(p['p90_m'])} | {_mm(p['p99_m'])} |")
    links = res["deviation"]["visual"]["links"]
    lines += ["", "Per link (visual, link frames, p90 mm): " + ", ".join(
        f"{n} {_mm(v['p90_m'])}" for n, v in links.items()) + ".", "",
        f"Whole run {res['wall_s'] / 60:.0f} min; raw numbers: "
        "`bench/results/register_real_cad.json`."]
    return "\n".join(lines)


def write_docs(md: str, path: Path) -> None:
    text = path.read_text()
    new = re.sub(r"(<!-- register-real:start -->\n).*?(<!-- register-real:end -->)",
                 lambda m: m.group(1) + md + "\n" + m.group(2), text, flags=re.S)
    path.write_text(new)


def run_real(description: Path, urdf: Path | None, *, cells: int, seeds: int,
             rng_seed: int, out: Path, docs: Path | None) -> None:
    """The whole real-CAD bench: deviation, registrations, JSON, docs."""
    import open3d as o3d

    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    t0 = time.perf_counter()
    real = real_robot(description, urdf)
    builtin = load_robot("kr5_arc")
    if real.joint_names != builtin.joint_names:
        raise SystemExit(f"error: the real description's joints {real.joint_names} are not "
                         f"the built-in kr5_arc's {builtin.joint_names}")
    dev = deviations(real, builtin)
    print(json.dumps({k: v["per_link_frames"] for k, v in dev.items()}), flush=True)
    rows = registrations(real, builtin, cells, seeds, rng_seed)
    res: dict[str, Any] = {
        "command": "python bench/register_table1.py --real-description DIR"
                   + (f" --real-cells {cells}" if cells != 2 else ""),
        "cells": cells, "seeds": seeds, "deviation": dev, "summary": summary(rows),
        "rows": rows, "load_average": os.getloadavg(),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, shared",
        "wall_s": time.perf_counter() - t0}
    from register_table1 import _rounded

    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(_rounded(res), separators=(",", ":")) + "\n")
    md = markdown(res)
    print(md)
    if docs is not None:
        write_docs(md, docs)
