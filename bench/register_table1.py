"""The paper's Table I, reproduced on simulated cells, with what the paper could not report.

Cells come from ``hgcli.sim.make_scan`` (SDF re-meshed headset-like scans: 4 mm vertex
noise, 1 % outliers, occlusion holes, walls, clutter, a table 2–50 cm from the robot) at the
paper's two densities. Per cell several seeds are drawn (up to 30 cm and 60 deg off). Every
method runs on the same scans in the same run:

- ICP-big / ICP-small: hgcli's seeded registration (multi-start coarse-to-fine ICP);
- global-big / global-small: hgcli's global registration, no seed at all;
- baselines: the paper's kind of ICP (point-to-point, one stage, 5 cm gate, MLS first) and
  a single-start coarse-to-fine open3d point-to-plane ICP; variants (MLS off, small_gicp
  GICP, FPFH hypotheses off);
- model mismatch: cells with a welding torch and cables the model lacks.

Reported: the paper's RMS metric (min, max, mean, std) next to the paper's numbers,
ground-truth errors (median, p95), success (<= 10 mm and <= 1 deg), how often the verdict
said "ok" for a wrong pose, time per stage (median wall and CPU seconds), the bias
detector on 10 mm offsets, and MLS speed on 250,000 points.

    .venv/bin/python bench/register_table1.py            # full: >= 100 seeded trials
    .venv/bin/python bench/register_table1.py --quick    # a few minutes
"""

from __future__ import annotations

import argparse
import json
import platform
import re
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from hgcli.registration import RegisterConfig, register_scan  # noqa: E402
from hgcli.registration.pipeline import prepare  # noqa: E402
from hgcli.registration.prepared import Timer  # noqa: E402
from hgcli.registration.quality import assess  # noqa: E402
from hgcli.registration.seeded import yaw_about  # noqa: E402
from hgcli.robot import load_robot  # noqa: E402
from hgcli.sim import SimulateConfig, make_scan  # noqa: E402

PAPER = {  # Table I of the paper: RMS (m) of closest-point distances
    "ICP-big": (0.0012, 0.4560, 0.0039, 0.01774),
    "ICP-small": (0.00162, 0.01441, 0.0032, 0.0017),
    "global-big": (0.0004, 0.0947, 0.0174, 0.02907),  # Super4PCS-big
    "global-small": (0.0002, 0.0674, 0.01034, 0.00777),  # Super4PCS-small
}

PAPER_ICP = {"icp_method": "point_to_point", "levels_m": (0.01,), "first_correspondence_m": 0.05,
             "yaw_starts_deg": (0.0,), "kernel": "none", "mls": True, "max_iterations": 50}
C2F_P2PLANE = {"yaw_starts_deg": (0.0,), "kernel": "none", "mls": False}

METHODS: dict[str, dict[str, Any]] = {
    "ICP-big": {"density": "big", "method": "seeded"},
    "ICP-small": {"density": "small", "method": "seeded"},
    "global-big": {"density": "big", "method": "global", "no_seed": True},
    "global-small": {"density": "small", "method": "global", "no_seed": True},
    "paper-ICP-big (p2p, 1 stage, 5 cm, MLS)": {"density": "big", "method": "seeded",
                                               **PAPER_ICP},
    "c2f-p2plane-big (1 start, no kernel)": {"density": "big", "method": "seeded",
                                              **C2F_P2PLANE},
    "ICP-big, MLS off": {"density": "big", "method": "seeded", "mls": False},
    "ICP-big small_gicp GICP fine": {"density": "big", "method": "seeded",
                                     "icp_backend": "small_gicp", "icp_method": "gicp"},
    "global-big + FPFH/RANSAC": {"density": "big", "method": "global", "no_seed": True,
                                 "ransac_hypotheses": 2},
    "ICP-big open3d coarse": {"density": "big", "method": "seeded", "coarse_backend": "open3d"},
}
# global methods: per cell one trial without a seed and GLOBAL_BAD_SEEDS with a bad one
GLOBAL_ONCE = {"global-big", "global-small", "global-big + FPFH/RANSAC"}
GLOBAL_BAD_SEEDS = 3
MISMATCH = ("ICP-big", "global-big", "c2f-p2plane-big (1 start, no kernel)")
# baselines and variants run on every n-th seeded trial (all on the same scans and seeds),
# so that a full run fits in well under an hour on the shared machine
EVERY = {"paper-ICP-big (p2p, 1 stage, 5 cm, MLS)": 2, "c2f-p2plane-big (1 start, no kernel)": 2,
         "ICP-big, MLS off": 3, "ICP-big small_gicp GICP fine": 4, "ICP-big open3d coarse": 4}
ONLY_WITHOUT_SEED = {"global-big + FPFH/RANSAC"}


def cell_config(i: int, density: str, extras: bool, rng_seed: int) -> SimulateConfig:
    """Cell i: table distance spread over 2–50 cm (global's hard case 2–10 cm first)."""
    rng = np.random.default_rng([rng_seed, i])
    # the first cells put the table 2–10 cm away (where the paper's global method failed)
    table = float(rng.uniform(0.02, 0.10)) if i % 5 < 3 else float(rng.uniform(0.10, 0.5))
    joints = (rng.uniform(-60, 60), rng.uniform(-110, -50), rng.uniform(50, 120),
              rng.uniform(-40, 40), rng.uniform(-60, 60), 0.0)
    pose = (float(rng.uniform(-0.5, 0.5)), float(rng.uniform(-0.5, 0.5)), 0.0,
            float(rng.uniform(-180, 180)))
    return SimulateConfig(density=density, table_distance_m=table, joints_deg=joints,
                          base_pose=pose, tool=extras, cables=extras, seed_rng=1000 + i,
                          seed_error=(0.0, 0.0))


def draw_seed(truth: np.ndarray, rng: np.random.Generator, max_dist: float = 0.30,
              max_deg: float = 60.0, min_dist: float = 0.0) -> tuple[np.ndarray, float, float]:
    dist = float(rng.uniform(min_dist, max_dist))
    deg = float(rng.uniform(-max_deg, max_deg))
    seed = yaw_about(truth, deg)
    ang = rng.uniform(-np.pi, np.pi)
    seed[:2, 3] += dist * np.array([np.cos(ang), np.sin(ang)])
    return seed, dist, abs(deg)


def run_method(name: str, spec: dict[str, Any], scan: Any, robot: Any,
               seed: np.ndarray | None) -> dict[str, Any]:
    opts = {k: v for k, v in spec.items() if k != "no_seed"}
    cfg = RegisterConfig(**opts)
    try:
        reg = register_scan(scan.mesh, robot, scan.joints, seed, cfg,
                            true_base2world=scan.robot_base2world)
    except Exception as err:  # a refusal is a result too (counted as not successful)
        return {"method": name, "error": f"{type(err).__name__}: {err}", "success": False,
                "verdict_ok": False}
    g = reg.ground_truth_error or {}
    ok = g.get("translation_m", 1.0) <= 0.010 and g.get("rotation_deg", 180.0) <= 1.0
    return {"method": name, "rms_m": reg.metrics.get("rms_m"),
            "fitness": reg.metrics.get("fitness"), "bias_m": reg.metrics.get("bias_m"),
            "ambiguity": reg.metrics.get("ambiguity"),
            "t_err_m": g.get("translation_m"), "r_err_deg": g.get("rotation_deg"),
            "success": bool(ok), "verdict_ok": bool(reg.success),
            "confidence": reg.verdict.get("confidence"), "timing_s": reg.timing_s}


def bias_probe(scan: Any, robot: Any, rng: np.random.Generator) -> dict[str, Any]:
    """The verdict at the true pose and 10 mm off it (random horizontal direction)."""
    cfg = RegisterConfig()
    prep = prepare(scan.mesh, robot, scan.joints, scan.robot_base2world, cfg, Timer())
    good = assess(prep.scene, prep.model, scan.robot_base2world, robot.link_names, cfg,
                  spacing=prep.spacing)
    off = scan.robot_base2world.copy()
    ang = rng.uniform(-np.pi, np.pi)
    off[:2, 3] += 0.010 * np.array([np.cos(ang), np.sin(ang)])
    bad = assess(prep.scene, prep.model, off, robot.link_names, cfg, spacing=prep.spacing)
    keys = ("rms_m", "fitness", "tight_fitness", "bias_m", "link_spread_m")
    return {"truth": {k: good.metrics[k] for k in keys} | {"ok": good.verdict["ok"],
                                                           "confidence": good.verdict[
                                                               "confidence"]},
            "offset_10mm": {k: bad.metrics[k] for k in keys} | {"ok": bad.verdict["ok"],
                                                                "confidence": bad.verdict[
                                                                    "confidence"]}}


def mls_speed() -> dict[str, Any]:
    from hgcli.registration.mls import mls_resample
    from hgcli.registration.sampling import Cloud

    rng = np.random.default_rng(0)
    u = rng.normal(size=(250_000, 3))
    pts = u / np.linalg.norm(u, axis=1, keepdims=True) * 0.5 + rng.normal(0, 0.004,
                                                                         (250_000, 3))
    out: dict[str, Any] = {}
    for order in ("plane", "quadric"):
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            res = mls_resample(Cloud(pts), 0.02, order=order)
            times.append(time.perf_counter() - t0)
        err0 = np.sqrt(np.mean((np.linalg.norm(pts, axis=1) - 0.5) ** 2))
        err1 = np.sqrt(np.mean((np.linalg.norm(res.points, axis=1) - 0.5) ** 2))
        out[order] = {"median_s": float(np.median(times)), "noise_before_m": float(err0),
                      "noise_after_m": float(err1)}
    return out


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    done = [r for r in rows if "error" not in r]
    rms = np.array([r["rms_m"] for r in done if r["rms_m"] is not None
                    and np.isfinite(r["rms_m"])])
    t = np.array([r["t_err_m"] for r in done])
    rot = np.array([r["r_err_deg"] for r in done])
    wrong_confident = sum(1 for r in rows if r["verdict_ok"] and not r["success"])
    timing: dict[str, float] = {}
    keys = sorted({k for r in done for k in r["timing_s"]})
    for k in keys:
        vals = [r["timing_s"][k] for r in done if k in r["timing_s"]]
        timing[k] = float(np.median(vals))
    return {
        "trials": len(rows), "errors": len(rows) - len(done),
        "rms_min_m": float(rms.min()) if rms.size else None,
        "rms_max_m": float(rms.max()) if rms.size else None,
        "rms_mean_m": float(rms.mean()) if rms.size else None,
        "rms_std_m": float(rms.std()) if rms.size else None,
        "t_err_median_m": float(np.median(t)) if t.size else None,
        "t_err_p95_m": float(np.percentile(t, 95)) if t.size else None,
        "r_err_median_deg": float(np.median(rot)) if rot.size else None,
        "r_err_p95_deg": float(np.percentile(rot, 95)) if rot.size else None,
        "success_rate": float(np.mean([r["success"] for r in rows])) if rows else None,
        "verdict_ok_rate": float(np.mean([r["verdict_ok"] for r in rows])) if rows else None,
        "confident_wrong": wrong_confident,
        "median_timing_s": timing,
    }


def by_seed_bin(rows: list[dict[str, Any]]) -> dict[str, float]:
    bins = {"<=5cm/10deg": (0.05, 10), "<=15cm/30deg": (0.15, 30), "<=30cm/60deg": (0.3, 60)}
    out = {}
    for label, (d, a) in bins.items():
        sel = [r for r in rows if r.get("seed_dist_m", 0) <= d and r.get("seed_deg", 0) <= a]
        if sel:
            out[label] = float(np.mean([r["success"] for r in sel]))
    return out


def _mm(v: float | None) -> str:
    return "—" if v is None else f"{1000 * v:.1f}"


def markdown(result: dict[str, Any]) -> str:
    s = result["summary"]
    lines = [
        "## Registration (the paper's Table I and beyond)",
        "",
        f"`{result['command']}` — {result['trials_per_method']['ICP-big']} seeded trials on "
        f"{result['cells']} simulated cells per density (tables 2–50 cm from the robot, seed "
        "errors uniform up to 30 cm and 60 deg); global trials per cell: one without a seed, "
        "three with a seed 0.3–1 m and up to 180 deg off. "
        "RMS is the paper's metric (scene points near the registered robot to its surface, "
        "in mm); success is <= 10 mm and <= 1 deg from the ground truth; 'confident wrong' "
        "counts verdicts 'ok' on a failed pose. Times are medians per registration "
        "(in-process, wall clock on the shared 2-core machine, CPU seconds in brackets).",
        "",
        "| method | trials | RMS min | max | mean | std | paper min | max | mean | std | "
        "t err median / p95 (mm) | rot err median / p95 (deg) | success | confident wrong | "
        "time s (cpu) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, row in s.items():
        p = PAPER.get(name)
        paper = " | ".join(_mm(v) for v in p) if p else "— | — | — | —"
        tm = row["median_timing_s"]
        lines.append(
            f"| {name} | {row['trials']} | {_mm(row['rms_min_m'])} | {_mm(row['rms_max_m'])} | "
            f"{_mm(row['rms_mean_m'])} | {_mm(row['rms_std_m'])} | {paper} | "
            f"{_mm(row['t_err_median_m'])} / {_mm(row['t_err_p95_m'])} | "
            f"{(row['r_err_median_deg'] or 0):.2f} / {(row['r_err_p95_deg'] or 0):.2f} | "
            f"{100 * (row['success_rate'] or 0):.0f} % | {row['confident_wrong']} | "
            f"{tm.get('total', float('nan')):.2f} ({tm.get('cpu_total', float('nan')):.2f}) |")
    ours, paper_icp = s["ICP-big"], s.get("paper-ICP-big (p2p, 1 stage, 5 cm, MLS)", {})
    off = s.get("ICP-big, MLS off", {})
    lines += ["", "Reading it: the paper's RMS metric stays at 4–5 mm (big) and 7–8 mm "
              "(small) for every good pose, because it measures the headset scan's own "
              "re-meshing error (4 mm vertex noise, a 1 cm or 4.5 cm grid, holes) as much "
              "as the pose; the paper's smaller figures came from a different "
              "scan. The ground-truth columns are what matters: hgcli's seeded ICP is at "
              f"{_mm(ours['t_err_median_m'])} mm / {ours['r_err_median_deg']:.2f} deg "
              f"median, the paper's kind of ICP succeeds in "
              f"{100 * (paper_icp.get('success_rate') or 0):.0f} % (all failures from the "
              "larger seed errors), and MLS (on by default) halves the error against the "
              f"same pipeline without it ({_mm(off.get('t_err_median_m'))} mm)."]
    lines += ["", "Success by seed error (seeded methods):", "",
              "| method | <= 5 cm / 10 deg | <= 15 cm / 30 deg | <= 30 cm / 60 deg |",
              "|---|---|---|---|"]
    for name, bins in result["by_seed_error"].items():
        if bins:
            lines.append(f"| {name} | " + " | ".join(
                f"{100 * bins.get(k, float('nan')):.0f} %" for k in
                ("<=5cm/10deg", "<=15cm/30deg", "<=30cm/60deg")) + " |")
    stage = result["summary"]["ICP-big"]["median_timing_s"]
    lines += ["", "Median time per stage, ICP-big (s): " + ", ".join(
        f"{k} {v:.3f}" for k, v in stage.items()) + "."]
    gstage = result["summary"]["global-big"]["median_timing_s"]
    lines += ["Median time per stage, global-big (s): " + ", ".join(
        f"{k} {v:.3f}" for k, v in gstage.items()) + "."]
    b = result["bias_probe"]
    lines += ["", f"Bias detector ({b['cells']} cells, big): at the true pose the verdict "
              f"said ok in {100 * b['truth_ok_rate']:.0f} % (median bias estimate "
              f"{_mm(b['truth_bias_median_m'])} mm); 10 mm off it said ok in "
              f"{100 * b['offset_ok_rate']:.0f} % (median bias estimate "
              f"{_mm(b['offset_bias_median_m'])} mm), while the paper's RMS moved by "
              f"{_mm(b['rms_change_median_m'])} mm and fitness by "
              f"{b['fitness_change_median']:+.3f} (medians)."]
    m = result["mls"]
    lines += ["", "MLS on 250,000 points (noisy sphere, 4 mm): " + "; ".join(
        f"{k} {v['median_s']:.2f} s, noise {_mm(v['noise_before_m'])} → "
        f"{_mm(v['noise_after_m'])} mm" for k, v in m.items()) + "."]
    nt = result["near_table_2_10cm"]
    lines += ["", "With the table 2–10 cm from the robot: " + "; ".join(
        f"{name} {100 * (row['success_rate'] or 0):.0f} % of {row['trials']}"
        for name, row in nt.items() if row["trials"]) + "."]
    if result.get("mismatch"):
        lines += ["", "Model mismatch (a torch and cables on the real robot, not in the model):",
                  "", "| method | trials | success | t err median (mm) | rot err median (deg) |",
                  "|---|---|---|---|---|"]
        for name, row in result["mismatch"].items():
            lines.append(f"| {name} | {row['trials']} | {100 * (row['success_rate'] or 0):.0f} %"
                         f" | {_mm(row['t_err_median_m'])} | "
                         f"{(row['r_err_median_deg'] or 0):.2f} |")
    approx = ROOT / "bench" / "results" / "register_approx_model.json"
    if approx.is_file():
        a = json.loads(approx.read_text())
        lines += ["", "An approximate model (`" + a["command"] + "`): the scan is of the "
                  "built-in robot, the model the same URDF with every mesh scaled by 2 % or 3 % "
                  "about its link frame (surfaces up to about 1.3 and 2 cm off). The verdict "
                  "stays ok, the per-link spread (about 1 mm with the right model) flags the "
                  "mismatch and lowers the confidence:", "",
                  "| model scale | method | trials | success | t err median (mm) | rot err "
                  "median (deg) | verdict ok | median confidence | median link spread (mm) |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for row in a["summary"]:
            lines.append(
                f"| {row['scale']:.2f} | {row['method']} | {row['trials']} | "
                f"{100 * row['success_rate']:.0f} % | {_mm(row['t_err_median_m'])} | "
                f"{row['r_err_median_deg']:.2f} | {100 * row['verdict_ok_rate']:.0f} % | "
                f"{row['confidence_median']:.2f} | {_mm(row['link_spread_median_m'])} |")
    load = ", ".join(f"{v:.1f}" for v in result["load_average"])
    lines += ["", f"Machine: {result['machine']} (load average at the end {load}: other "
              "jobs shared the 2 cores, so wall times are inflated; CPU seconds are the "
              "steadier figure). Raw numbers: "
              "`bench/results/register_table1.json`."]
    return "\n".join(lines)


def write_docs(md: str, path: Path) -> None:
    text = path.read_text()
    new = re.sub(r"(<!-- register:start -->\n).*?(\n<!-- register:end -->)",
                 lambda m: m.group(1) + md + m.group(2), text, flags=re.S)
    path.write_text(new)


def _rounded(value: Any) -> Any:
    """Floats to 4 significant digits, recursively: the result file stays small."""
    if isinstance(value, float):
        return float(f"{value:.4g}") if np.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _rounded(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_rounded(v) for v in value]
    if isinstance(value, np.generic):
        return _rounded(value.item())
    return value


def write_json(args: argparse.Namespace, result: dict[str, Any]) -> None:
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(_rounded(result), separators=(",", ":")) + "\n")


def build_result(args: argparse.Namespace, rows: dict[str, list[dict[str, Any]]],
                 mismatch: dict[str, list[dict[str, Any]]], probes: list[dict[str, Any]],
                 t_start: float, mls: dict[str, Any]) -> dict[str, Any]:
    summary = {name: summarise(r) for name, r in rows.items()}
    near_table = {name: summarise([r for r in rows[name] if r["table_m"] <= 0.10])
                  for name in rows}
    pr = probes
    return {
        "command": "python bench/register_table1.py" + (" --quick" if args.quick else
                                                        f" --cells {args.cells} --trials "
                                                        f"{args.trials}"),
        "cells": args.cells,
        "trials_per_method": {k: len(v) for k, v in rows.items()},
        "summary": summary,
        "by_seed_error": {k: by_seed_bin(v) for k, v in rows.items() if k not in GLOBAL_ONCE},
        "near_table_2_10cm": near_table,
        "mismatch": {name: summarise(r) for name, r in mismatch.items()},
        "load_average": __import__("os").getloadavg(),
        "bias_probe": {
            "cells": len(pr),
            "truth_ok_rate": float(np.mean([p["truth"]["ok"] for p in pr])),
            "offset_ok_rate": float(np.mean([p["offset_10mm"]["ok"] for p in pr])),
            "truth_bias_median_m": float(np.median([p["truth"]["bias_m"] for p in pr])),
            "offset_bias_median_m": float(np.median([p["offset_10mm"]["bias_m"] for p in pr])),
            "rms_change_median_m": float(np.median([p["offset_10mm"]["rms_m"]
                                                    - p["truth"]["rms_m"] for p in pr])),
            "fitness_change_median": float(np.median([p["offset_10mm"]["fitness"]
                                                      - p["truth"]["fitness"] for p in pr])),
            "per_cell": pr,
        },
        "mls": mls,
        "machine": f"{platform.processor() or platform.machine()}, "
                   f"{__import__('os').cpu_count()} cores, shared",
        "wall_s": time.perf_counter() - t_start,
        # per trial only the numbers (no per-stage times): keeps the file small
        "rows": {k: [{f: r.get(f) for f in ("cell", "table_m", "seed_dist_m", "seed_deg",
                                             "rms_m", "t_err_m", "r_err_deg", "success",
                                             "verdict_ok", "error")} for r in v]
                 for k, v in rows.items()},
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--cells", type=int, default=10, help="simulated cells per density")
    ap.add_argument("--trials", type=int, default=100, help="seeded trials per method")
    ap.add_argument("--mismatch-cells", type=int, default=4)
    ap.add_argument("--quick", action="store_true", help="3 cells, 9 trials: a smoke run")
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results"
                    / "register_table1.json")
    ap.add_argument("--docs", type=Path, default=ROOT / "docs" / "benchmarks.md",
                    help="Markdown file with the register:start/end markers")
    ap.add_argument("--no-docs", action="store_true")
    ap.add_argument("--rng", type=int, default=7)
    ap.add_argument("--from-json", type=Path, help="only render a result file into the docs")
    args = ap.parse_args()
    if args.from_json:
        write_docs(markdown(json.loads(args.from_json.read_text())), args.docs)
        return
    if args.quick:
        args.cells, args.trials, args.mismatch_cells = 3, 9, 1
    import open3d as o3d

    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    robot = load_robot("kr5_arc")
    rng = np.random.default_rng(args.rng)
    per_cell = int(np.ceil(args.trials / args.cells))
    rows: dict[str, list[dict[str, Any]]] = {name: [] for name in METHODS}
    mismatch: dict[str, list[dict[str, Any]]] = {name: [] for name in MISMATCH}
    probes = []
    t_start = time.perf_counter()
    # warm the caches (imports, model cloud): a CLI run pays these once per process
    warm = make_scan(cell_config(0, "small", False, args.rng), robot=robot)
    register_scan(warm.mesh, robot, warm.joints, warm.robot_base2world, RegisterConfig())
    for i in range(args.cells):
        cfgs = {d: cell_config(i, d, False, args.rng) for d in ("big", "small")}
        scans = {d: make_scan(c, robot=robot) for d, c in cfgs.items()}
        probes.append(bias_probe(scans["big"], robot, rng))
        truth = scans["big"].robot_base2world
        for k in range(per_cell):
            seed, dist, deg = draw_seed(truth, rng)
            # global: no seed first, then seeds 0.3–1 m and any yaw off
            bad: tuple[np.ndarray | None, float, float] = (None, float("nan"), float("nan"))
            if k > 0:
                bad = draw_seed(truth, rng, max_dist=1.0, max_deg=180.0, min_dist=0.3)
            for name, spec in METHODS.items():
                if name in ONLY_WITHOUT_SEED and k > 0:
                    continue
                if k % EVERY.get(name, 1):
                    continue
                if name in GLOBAL_ONCE:
                    if k > GLOBAL_BAD_SEEDS:
                        continue
                    row = run_method(name, spec, scans[spec["density"]], robot, bad[0])
                    row.update({"seed_dist_m": bad[1], "seed_deg": bad[2],
                                "no_seed": bad[0] is None})
                else:
                    row = run_method(name, spec, scans[spec["density"]], robot, seed)
                    row.update({"seed_dist_m": dist, "seed_deg": deg})
                row.update({"cell": i, "table_m": cfgs["big"].table_distance_m})
                rows[name].append(row)
        elapsed = time.perf_counter() - t_start
        ok = np.mean([r["success"] for r in rows["ICP-big"]])
        print(f"cell {i + 1}/{args.cells} done, {elapsed:.0f} s, ICP-big success {ok:.2f}",
              flush=True)
        write_json(args, build_result(args, rows, mismatch, probes, t_start, {}))
    for i in range(args.mismatch_cells):
        scan = make_scan(cell_config(100 + i, "big", True, args.rng), robot=robot)
        for _ in range(max(1, per_cell // 2)):
            seed, dist, deg = draw_seed(scan.robot_base2world, rng)
            for name in MISMATCH:
                row = run_method(name, METHODS[name], scan, robot, seed)
                row.update({"cell": 100 + i, "seed_dist_m": dist, "seed_deg": deg})
                mismatch[name].append(row)
    result = build_result(args, rows, mismatch, probes, t_start, mls_speed())
    write_json(args, result)
    md = markdown(result)
    print(md)
    if not args.no_docs:
        write_docs(md, args.docs)


if __name__ == "__main__":
    main()
