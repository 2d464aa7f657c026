"""End-effector drag on simulated drag-tool sessions: how closely the tool follows the hand.

For each seed, `hgcli.sim.simulate` writes a `drag-tool` session (the right hand grasps the
flange and drags it 15 cm forward, 15 cm left, 10 cm down and back, with the simulator's
hand noise, latency, dropouts and glitches); `guide_session` runs it in `--mode ee` at the
true base pose (the ground truth's, so registration error is not measured here), with
collision awareness off and on. Reported per run: the guide stage's fidelity numbers
(grasped point against the ground-truth target path while engaged, lag-compensated median
and p95), the limit checks of every command, and, with collision on, the smallest
clearance over the commanded trajectory.

    .venv/bin/python bench/realtime_ee_drag.py [--seeds 3]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from hgcli.guidance.config import GuideConfig
from hgcli.guidance.pipeline import guide_session
from hgcli.session.artifacts import load_ground_truth
from hgcli.sim import simulate
from hgcli.sim.config import SimulateConfig

RESULTS = Path(__file__).resolve().parent / "results" / "realtime_ee_drag.json"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        variants = {
            "as simulated": {},
            # the same noise, jitter and latency, without the tracking faults: the drag
            # itself within the workspace (a dropout makes the robot hold and the watchdog
            # stop it, by design; the hand moves on, so the tool ends up off the path)
            "no dropouts": {"dropout_rate_per_min": 0.0, "long_dropout_rate_per_min": 0.0,
                            "glitch_rate_per_min": 0.0},
            # and without the tracking error (5 mm slow drift, 2 mm jitter per axis): the
            # drag can only follow the hand it is given, so this is the drag's own error
            # (the 40 ms latency stays, and the lag is reported)
            "no dropouts, no noise": {"dropout_rate_per_min": 0.0,
                                      "long_dropout_rate_per_min": 0.0,
                                      "glitch_rate_per_min": 0.0, "hand_noise_m": 0.0,
                                      "hand_jitter_m": 0.0, "invalid_joint_fraction": 0.0},
        }
        for (variant, extra), seed in [(v, s) for v in variants.items()
                                       for s in range(args.seeds)]:
            out = Path(tmp) / f"drag{seed}_{len(extra)}_{len(variant)}"
            simulate(replace(SimulateConfig(), scenario="drag-tool", seed_rng=seed, **extra),
                     out)
            gt = load_ground_truth(out)
            assert gt is not None
            for collision in (False, True):
                base = GuideConfig(mode="ee")
                cfg = replace(base, collision=replace(base.collision, enabled=collision))
                started = time.perf_counter()
                traj = guide_session(out, cfg, base2world=gt.robot_base2world)
                wall = time.perf_counter() - started
                s = traj.summary
                fid = s.get("fidelity", {})
                safety = s["safety"]
                row = {
                    "variant": variant, "seed": seed, "collision": collision,
                    "median_mm": 1e3 * fid.get("median_m", float("nan")),
                    "p95_mm": 1e3 * fid.get("p95_m", float("nan")),
                    "lag_s": fid.get("lag_s"),
                    "motion_realised": fid.get("motion_realised"),
                    "engaged_frames": fid.get("engaged_frames"),
                    "violations": sum(v for k, v in safety.items() if k.endswith("violations")),
                    "max_link_speed_m_s": safety["max_link_speed_m_s"],
                    "events": s["events"],
                    "wall_s": wall,
                }
                if collision:
                    c = s["collision"]
                    row["min_clearance_mm"] = 1e3 * c["min_clearance_m"]
                    row["margin_mm"] = 1e3 * c["margin_m"]
                    row["setup_s"] = s.get("hook_setup_s", {}).get("collision")
                rows.append(row)
                print(json.dumps({k: v for k, v in row.items() if k != "events"}), flush=True)
    summary = {}
    for variant, collision in [(v, c) for v in variants for c in (False, True)]:
        sel = [r for r in rows if r["collision"] == collision and r["variant"] == variant]
        summary[f"{variant}, collision {'on' if collision else 'off'}"] = {
            "median_mm_median": float(np.median([r["median_mm"] for r in sel])),
            "p95_mm_median": float(np.median([r["p95_mm"] for r in sel])),
            "p95_mm_worst": float(np.max([r["p95_mm"] for r in sel])),
            "violations": int(sum(r["violations"] for r in sel)),
            **({"min_clearance_mm": float(min(r["min_clearance_mm"] for r in sel))}
               if collision else {}),
        }
    print("\n| run | median of medians (mm) | median p95 (mm) | worst p95 (mm) | "
          "limit violations | min clearance (mm) |")
    print("|---|---|---|---|---|---|")
    for key, v in summary.items():
        print(f"| {key} | {v['median_mm_median']:.1f} | {v['p95_mm_median']:.1f} | "
              f"{v['p95_mm_worst']:.1f} | {v['violations']} | "
              f"{v.get('min_clearance_mm', float('nan')):.1f} |")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({"runs": rows, "summary": summary}, indent=1) + "\n")


if __name__ == "__main__":
    main()
