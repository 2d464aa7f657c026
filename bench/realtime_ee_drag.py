"""End-effector drag on simulated drag-tool sessions: how closely the tool follows the hand.

For each seed, `hgcli.sim.simulate` writes a `drag-tool` session (the right hand grasps the
flange and drags it 15 cm forward, 15 cm left, 10 cm down and back, with the simulator's
hand noise, latency, dropouts and glitches); `guide_session` runs it in `--mode ee` at the
true base pose (the ground truth's, so registration error is not measured here), with
collision awareness off and on. Reported per run: the guide stage's fidelity numbers
(grasped point against the ground-truth target path while engaged, each engagement
anchored at its first frame, lag-compensated median and p95), the limit checks of every
command, and, with collision on, the smallest clearance over the commanded trajectory.

A fourth kind of session, **random paths** (no noise or faults): the same two drags with
random 2- or 3-leg paths (8 to 15 cm legs, peak hand speed 0.18 m/s) drawn per seed, so
the drag is also measured on paths it was not developed on (drag-tool's script is fixed:
without noise its seeds are one and the same session).

Two references in the same run:

- **the tracking floor**: the tracked control point itself (the palm as the headset
  recorded it, what the guidance is given) measured against the truth by the same metric
  (same engaged frames, same anchoring, its own best lag): what a robot that reproduced
  the tracked hand exactly would score. The simulator's slow drift (5 mm per axis,
  correlation time 0.8 s) is in it and no filter can remove it.
- **before** (`--before`): the same sessions with the drag's orientation speed budget
  switched off (the drag as it was before it had one), collision off.

    .venv/bin/python bench/realtime_ee_drag.py [--seeds 5] [--before]
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from hgcli.guidance import ee_drag
from hgcli.guidance.config import GuideConfig
from hgcli.guidance.fidelity import best_lag, engagement_anchors, moved_since_engage
from hgcli.guidance.pipeline import guide_session
from hgcli.session.artifacts import GroundTruth, Trajectory, load_ground_truth
from hgcli.session.model import PALM
from hgcli.session.store import load_session
from hgcli.sim import simulate
from hgcli.sim.config import SimulateConfig

RESULTS = Path(__file__).resolve().parent / "results" / "realtime_ee_drag.json"
FAULTS_OFF = {"dropout_rate_per_min": 0.0, "long_dropout_rate_per_min": 0.0,
              "glitch_rate_per_min": 0.0}
VARIANTS: dict[str, dict[str, Any]] = {
    "as simulated": {},
    # the same noise, jitter and latency, without the tracking faults: the drag itself
    # within the workspace (a dropout makes the robot hold and the watchdog stop it, by
    # design; the simulated person does not wait for the robot, so the rest of that drag
    # is never engaged)
    "no dropouts": dict(FAULTS_OFF),
    # and without the tracking error (5 mm slow drift, 2 mm jitter per axis): the drag
    # can only follow the hand it is given, so this is the drag's own error (the 40 ms
    # latency stays, and the lag is reported)
    "no dropouts, no noise": {**FAULTS_OFF, "hand_noise_m": 0.0, "hand_jitter_m": 0.0,
                              "invalid_joint_fraction": 0.0},
    # other drag paths than drag-tool's (held out: the drag was developed on drag-tool),
    # without noise or faults: does the drag's own error stay small elsewhere?
    "random paths, no noise": {**FAULTS_OFF, "hand_noise_m": 0.0, "hand_jitter_m": 0.0,
                               "invalid_joint_fraction": 0.0},
}
RANDOM_PATHS = "random paths, no noise"


def simulate_random(seed: int, tmp: Path, out: Path, extra: dict[str, Any]) -> None:
    """Simulate a random drag script for ``seed``, drawing again while a path leaves the
    robot's reach or limits (the simulator refuses those)."""
    from hgcli.errors import SimulationError

    rng = np.random.default_rng([seed, 77])
    for attempt in range(50):
        script = random_drag_script(rng, tmp / f"script{seed}_{attempt}.toml")
        try:
            simulate(replace(SimulateConfig(), script=str(script), seed_rng=seed, **extra),
                     out, overwrite=True)
            return
        except SimulationError:
            continue
    raise RuntimeError(f"no reachable random drag script for seed {seed}")


def random_drag_script(rng: np.random.Generator, path: Path) -> Path:
    """A gesture script like drag-tool's (two drags of the flange by the right hand, at
    1 s and 10 s) with random paths: 2 or 3 legs of 8 to 15 cm in random directions,
    timed for a peak hand speed of 0.18 m/s (minimum jerk), no random faults."""
    lines = ["duration_s = 18.0", "hands = 1", "random_faults = false"]
    for start in (1.0, 10.0):
        legs = int(rng.integers(2, 4))
        pts = [np.zeros(3)]
        for _ in range(legs):
            d = rng.normal(size=3)
            pts.append(pts[-1] + d / np.linalg.norm(d) * rng.uniform(0.08, 0.15))
        length = sum(float(np.linalg.norm(b - a)) for a, b in itertools.pairwise(pts))
        move = max(2.0, 1.875 * length / 0.18)
        if start + 1.0 + 0.4 + move + 0.4 + 1.0 > (10.0 if start < 10.0 else 18.0):
            move = (10.0 if start < 10.0 else 18.0) - start - 2.9
        path_m = ", ".join(f"[{x:.4f}, {y:.4f}, {z:.4f}]" for x, y, z in pts)
        lines += ["", "[[gesture]]", 'kind = "drag"', 'hand = "right"', f"start_s = {start}",
                  f"move_s = {move:.3f}", f"path_m = [{path_m}]"]
    path.write_text("\n".join(lines) + "\n")
    return path


def relative_errors(points: np.ndarray, ok: np.ndarray, t_ns: np.ndarray,
                    gt: GroundTruth) -> dict[str, float]:
    """The fidelity metric (hgcli.guidance.fidelity) for any point track (F, 3) over the
    frames ``ok`` (F,): each run of consecutive frames anchored at its first, the target's
    motion since then seen late by the lag (0 to 1 s, 10 ms steps) that minimises the
    median (fidelity.moved_since_engage); median and p95 in m, lag in s."""
    assert gt.target_t_ns is not None and gt.target_path is not None
    tt = gt.target_t_ns.astype(np.float64)
    idx = np.flatnonzero(ok)
    anchor = engagement_anchors(idx)
    rel = points[idx] - points[anchor]
    t_frames = t_ns[idx].astype(np.float64)
    t_anchor = t_ns[anchor].astype(np.float64)

    def err(shift_s: float) -> np.ndarray:
        moved = moved_since_engage(t_frames, t_anchor, tt, gt.target_path, shift_s)
        return np.asarray(np.linalg.norm(rel - moved, axis=1))

    lag = best_lag(err)
    e = err(lag)
    return {"median_m": float(np.median(e)), "p95_m": float(np.percentile(e, 95)),
            "lag_s": lag}


def tracking_floor(session_dir: Path, traj: Trajectory, gt: GroundTruth) -> dict[str, float]:
    """The tracked palm against the truth, over the frames the robot run was engaged
    (the target hand on the target link) and the palm was tracked."""
    hands = load_session(session_dir).hands
    palm = np.asarray(hands.position[:, gt.target_hand, PALM], np.float64)
    assert gt.target_t_ns is not None
    t = traj.frame_t_ns
    ok = traj.frame_link[:, gt.target_hand] == traj.link_names.index(gt.target_link)
    ok &= (t >= gt.target_t_ns[0]) & (t <= gt.target_t_ns[-1])
    ok &= np.all(np.isfinite(palm), axis=1)
    return relative_errors(palm, ok, t, gt)


class _NoBudgetHook(ee_drag.EeDragHook):
    """The drag hook without the orientation's speed budget (the drag before it had one)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs["speed_points"] = None
        kwargs["speed_budget_m_s"] = None
        super().__init__(*args, **kwargs)


def run(out: Path, gt: GroundTruth, variant: str, seed: int, collision: bool,
        before: bool = False) -> dict[str, Any]:
    base = GuideConfig(mode="ee")
    cfg = replace(base, collision=replace(base.collision, enabled=collision))
    hook = ee_drag.EeDragHook
    if before:
        ee_drag.EeDragHook = _NoBudgetHook  # type: ignore[misc]
    try:
        started = time.perf_counter()
        traj = guide_session(out, cfg, base2world=gt.robot_base2world)
        wall = time.perf_counter() - started
    finally:
        ee_drag.EeDragHook = hook  # type: ignore[misc]
    s = traj.summary
    fid = s.get("fidelity", {})
    safety = s["safety"]
    row: dict[str, Any] = {
        "variant": variant, "seed": seed, "collision": collision, "before": before,
        "median_mm": 1e3 * fid.get("median_m", float("nan")),
        "p95_mm": 1e3 * fid.get("p95_m", float("nan")),
        "lag_s": fid.get("lag_s"),
        "median_abs_mm": 1e3 * fid.get("median_m_absolute", float("nan")),
        "motion_realised": fid.get("motion_realised"),
        "engaged_frames": fid.get("engaged_frames"),
        "violations": sum(v for k, v in safety.items() if k.endswith("violations")),
        "max_link_speed_m_s": safety["max_link_speed_m_s"],
        "events": s["events"],
        "wall_s": wall,
    }
    for key in ("drift_floor", "tracked"):   # the guide stage's own, where it has them
        if key in fid:
            row[key] = {(k[:-2] + "_mm" if k.endswith("_m") else k):
                        (1e3 * v if k.endswith("_m") else v) for k, v in fid[key].items()}
    if not collision and not before:
        floor = tracking_floor(out, traj, gt)
        row["floor_median_mm"] = 1e3 * floor["median_m"]
        row["floor_p95_mm"] = 1e3 * floor["p95_m"]
        row["floor_lag_s"] = floor["lag_s"]
    if collision:
        c = s["collision"]
        row["min_clearance_mm"] = 1e3 * c["min_clearance_m"]
        row["margin_mm"] = 1e3 * c["margin_m"]
        row["setup_s"] = s.get("hook_setup_s", {}).get("collision")
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--name", default="realtime_ee_drag",
                    help="results file name (bench/results/NAME.json)")
    ap.add_argument("--collision", choices=("both", "off", "on"), default="both")
    ap.add_argument("--before", action="store_true",
                    help="also run without the orientation speed budget (collision off)")
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for (variant, extra), seed in [(v, s) for v in VARIANTS.items()
                                       for s in range(args.seeds)]:
            out = Path(tmp) / f"drag{seed}_{list(VARIANTS).index(variant)}"
            if variant == RANDOM_PATHS:
                simulate_random(seed, Path(tmp), out, extra)
            else:
                simulate(replace(SimulateConfig(), scenario="drag-tool", seed_rng=seed,
                                 **extra), out)
            gt = load_ground_truth(out)
            assert gt is not None
            runs = [(c, False) for c in (False, True)
                    if args.collision == "both" or c == (args.collision == "on")]
            runs += [(False, True)] if args.before else []
            for collision, before in runs:
                row = run(out, gt, variant, seed, collision, before)
                rows.append(row)
                print(json.dumps({k: v for k, v in row.items() if k != "events"}), flush=True)

    def med(sel: list[dict[str, Any]], key: str) -> float:
        return float(np.median([r[key] for r in sel])) if sel else float("nan")

    summary = {}
    for variant in VARIANTS:
        for collision, before in [(False, False), (True, False), (False, True)]:
            sel = [r for r in rows if r["variant"] == variant
                   and r["collision"] == collision and r["before"] == before]
            if not sel:
                continue
            name = f"{variant}, collision {'on' if collision else 'off'}" + (
                ", before" if before else "")
            summary[name] = {
                "median_mm_median": med(sel, "median_mm"),
                "p95_mm_median": med(sel, "p95_mm"),
                "p95_mm_worst": float(np.max([r["p95_mm"] for r in sel])),
                "motion_realised_median": med(sel, "motion_realised"),
                "violations": int(sum(r["violations"] for r in sel)),
                **({"floor_median_mm_median": med(sel, "floor_median_mm"),
                    "floor_p95_mm_median": med(sel, "floor_p95_mm")}
                   if "floor_median_mm" in sel[0] else {}),
                **({f"{key}_{m}_median": float(np.median([r[key][m] for r in sel]))
                    for key in ("tracked", "drift_floor") if all(key in r for r in sel)
                    for m in ("median_mm", "p95_mm")}),
                **({"min_clearance_mm": float(min(r["min_clearance_mm"] for r in sel))}
                   if collision else {}),
            }
    def pair(r: dict[str, Any], key: str) -> str:
        v = r.get(key)
        return f"{v['median_mm']:.1f} / {v['p95_mm']:.1f}" if v else ""

    print("\nper seed, collision off (mm, median / p95; palm floor: the tracked palm against"
          " the truth; drift floor and vs tracked hand: the guide stage's, where reported)")
    print("| sessions | seed | median / p95 | lag (s) | realised | palm floor | drift floor | "
          "vs tracked hand |" + (" before |" if args.before else ""))
    print("|---|---|---|---|---|---|---|---|" + ("---|" if args.before else ""))
    for r in rows:
        if r["collision"] or r["before"] or "floor_median_mm" not in r:
            continue
        b = [x for x in rows if x["before"] and x["variant"] == r["variant"]
             and x["seed"] == r["seed"]]
        extra = (f" {b[0]['median_mm']:.1f} / {b[0]['p95_mm']:.1f} |" if b else "")
        print(f"| {r['variant']} | {r['seed']} | {r['median_mm']:.1f} / {r['p95_mm']:.1f} | "
              f"{r['lag_s']:.2f} | {r['motion_realised']:.2f} | "
              f"{r['floor_median_mm']:.1f} / {r['floor_p95_mm']:.1f} | "
              f"{pair(r, 'drift_floor')} | {pair(r, 'tracked')} |{extra}")
    print("\n| run | median of medians (mm) | median p95 (mm) | worst p95 (mm) | realised | "
          "limit violations | floor median / p95 (mm) | min clearance (mm) |")
    print("|---|---|---|---|---|---|---|---|")
    for key, v in summary.items():
        floor = (f"{v['floor_median_mm_median']:.1f} / {v['floor_p95_mm_median']:.1f}"
                 if "floor_median_mm_median" in v else "")
        print(f"| {key} | {v['median_mm_median']:.1f} | {v['p95_mm_median']:.1f} | "
              f"{v['p95_mm_worst']:.1f} | {v['motion_realised_median']:.2f} | "
              f"{v['violations']} | {floor} | {v.get('min_clearance_mm', float('nan')):.1f} |")
    results = RESULTS.with_name(f"{args.name}.json")
    results.parent.mkdir(parents=True, exist_ok=True)
    results.write_text(json.dumps({"runs": rows, "summary": summary}, indent=1) + "\n")


if __name__ == "__main__":
    main()
