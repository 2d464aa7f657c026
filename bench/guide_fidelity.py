"""Fidelity of joint-mode guidance on the simulator's push scenarios, over seeds.

For each scenario and seed, `hgcli.sim.simulate` writes a session (30 s by default) with
the simulator's default tracking noise and again with the noise off (no drift, no jitter;
latency, dropouts and glitches stay); `guide_session` guides it at the true base pose.
Reported per run, from the guide stage's fidelity summary (docs/guide.md, "Fidelity"):

- **truth**: the grasped point against the true hand path (median, p95, lag);
- **tracked**: against the hand as the headset tracked it (the truth plus the part of the
  headset's slow drift the engaged link can follow): the guidance's own error;
- **floor**: that drift alone, measured the same way: what a robot that followed the
  tracked hand perfectly would score against the truth.

Targets (issue 6): median <= 5 mm, p95 <= 15 mm.

    .venv/bin/python bench/guide_fidelity.py [--seeds 6] [--duration-s 30]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from hgcli.guidance.config import GuideConfig
from hgcli.guidance.pipeline import guide_session
from hgcli.session.artifacts import load_ground_truth
from hgcli.sim import SimulateConfig, simulate

SCENARIOS = ("push-a1", "push-a3-forearm")


def run(scenario: str, seed: int, duration_s: float, noise: bool, root: Path) -> dict[str, Any]:
    extra = {} if noise else {"hand_noise_m": 0.0, "hand_jitter_m": 0.0}
    out = simulate(SimulateConfig(scenario=scenario, duration_s=duration_s, seed_rng=seed,
                                  **extra), root / f"{scenario}-{seed}-{int(noise)}")
    gt = load_ground_truth(out)
    assert gt is not None
    t0 = time.perf_counter()
    traj = guide_session(out, GuideConfig(), base2world=gt.robot_base2world)
    fid = traj.summary["fidelity"]
    row: dict[str, Any] = {
        "scenario": scenario, "seed": seed, "noise": noise,
        "truth_median_mm": fid["median_m"] * 1e3, "truth_p95_mm": fid["p95_m"] * 1e3,
        "lag_s": fid["lag_s"], "motion_realised": fid["motion_realised"],
        "engaged_frames": fid["engaged_frames"],
        "contacts": f"{fid['contacts']['matched']}/{fid['contacts']['scripted']}",
        "violations": sum(v for k, v in traj.summary["safety"].items()
                          if k.endswith("_violations")),
        "guide_s": time.perf_counter() - t0,
    }
    if "tracked" in fid:
        row.update({"tracked_median_mm": fid["tracked"]["median_m"] * 1e3,
                    "tracked_p95_mm": fid["tracked"]["p95_m"] * 1e3,
                    "floor_median_mm": fid["drift_floor"]["median_m"] * 1e3,
                    "floor_p95_mm": fid["drift_floor"]["p95_m"] * 1e3})
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=6)
    ap.add_argument("--duration-s", type=float, default=30.0)
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for scenario in SCENARIOS:
            for noise in (False, True):
                for seed in range(args.seeds):
                    rows.append(run(scenario, seed, args.duration_s, noise, Path(tmp)))
    head = ("scenario", "noise", "seed", "truth med", "truth p95", "tracked med",
            "tracked p95", "floor med", "floor p95", "lag s", "contacts", "viol.")
    print(" | ".join(head))
    for r in rows:
        def mm(key: str, row: dict[str, Any] = r) -> str:
            return f"{row[key]:.1f}" if key in row else "-"
        print(" | ".join([r["scenario"], "on" if r["noise"] else "off", str(r["seed"]),
                          mm("truth_median_mm"), mm("truth_p95_mm"), mm("tracked_median_mm"),
                          mm("tracked_p95_mm"), mm("floor_median_mm"), mm("floor_p95_mm"),
                          f"{r['lag_s']:.2f}", r["contacts"], str(r["violations"])]))
    summary: dict[str, Any] = {}
    for scenario in SCENARIOS:
        for noise in (False, True):
            sel = [r for r in rows if r["scenario"] == scenario and r["noise"] == noise]
            key = f"{scenario}, noise {'on' if noise else 'off'}"
            summary[key] = {
                k: max(r[k] for r in sel)
                for k in ("truth_median_mm", "truth_p95_mm", "tracked_median_mm",
                          "tracked_p95_mm", "floor_median_mm") if k in sel[0]}
    print("\nworst over seeds:")
    for key, worst in summary.items():
        print(f"  {key}: " + ", ".join(f"{k} {v:.1f}" for k, v in worst.items()))
    out = Path(__file__).resolve().parent / "results" / "guide_fidelity.json"
    out.write_text(json.dumps({"seeds": args.seeds, "duration_s": args.duration_s,
                               "runs": rows, "worst": summary}, indent=1) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
