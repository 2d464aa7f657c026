"""Registration with a model whose shape is 1–2 cm off the real robot's.

The scan is of the built-in KR 5 arc (hgcli.sim, big density, a table 2–10 cm away); the
model registered into it is the same URDF with every mesh scaled by 2 % and 3 % about its
link frame (surfaces up to about 1.3 and 2 cm off at the forearm's end). Reported per
scale: ground-truth error, success (<= 10 mm and <= 1 deg), the verdict and its confidence,
and the per-link spread that flags the mismatch.

    .venv/bin/python bench/register_approx_model.py [--cells 2] [--seeds 3]
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from hgcli.registration import RegisterConfig, register_scan  # noqa: E402
from hgcli.registration.seeded import yaw_about  # noqa: E402
from hgcli.robot import load_robot  # noqa: E402
from hgcli.robot.description import resolve_robot_path  # noqa: E402
from hgcli.sim import SimulateConfig, make_scan  # noqa: E402


def scaled_robot(scale: float, folder: Path) -> Any:
    """The built-in robot with every mesh scaled by ``scale`` (a copy in ``folder``)."""
    src = resolve_robot_path("kr5_arc")
    dst = folder / f"kr5_{scale}"
    shutil.copytree(src.parent, dst)
    urdf = dst / src.name
    urdf.write_text(re.sub(r'(<mesh filename="[^"]+")\s*/>',
                           rf'\1 scale="{scale} {scale} {scale}"/>', urdf.read_text()))
    return load_robot(urdf)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--cells", type=int, default=2)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results"
                    / "register_approx_model.json")
    args = ap.parse_args()
    import open3d as o3d

    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    truth_robot = load_robot("kr5_arc")
    rng = np.random.default_rng(11)
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp:
        models = {s: scaled_robot(s, Path(tmp)) for s in (1.0, 1.02, 1.03)}
        for i in range(args.cells):
            scan = make_scan(SimulateConfig(
                density="big", table_distance_m=float(rng.uniform(0.02, 0.1)), tool=False,
                cables=False, seed_rng=500 + i, seed_error=(0.0, 0.0),
                base_pose=(0.0, 0.0, 0.0, float(rng.uniform(-180, 180))),
                joints_deg=(float(rng.uniform(-60, 60)), float(rng.uniform(-110, -50)),
                            float(rng.uniform(50, 120)), 0.0, float(rng.uniform(-60, 60)),
                            0.0)), robot=truth_robot)
            for _ in range(args.seeds):
                seed = yaw_about(scan.robot_base2world, float(rng.uniform(-60, 60)))
                ang = rng.uniform(-np.pi, np.pi)
                seed[:2, 3] += rng.uniform(0, 0.3) * np.array([np.cos(ang), np.sin(ang)])
                for scale, model in models.items():
                    for method in ("seeded", "global"):
                        reg = register_scan(scan.mesh, model, scan.joints, seed,
                                            RegisterConfig(method=method),
                                            true_base2world=scan.robot_base2world)
                        g = reg.ground_truth_error or {}
                        rows.append({
                            "scale": scale, "method": method, "cell": i,
                            "t_err_m": g["translation_m"], "r_err_deg": g["rotation_deg"],
                            "success": g["translation_m"] <= 0.01 and g["rotation_deg"] <= 1.0,
                            "verdict_ok": reg.success,
                            "confidence": reg.verdict["confidence"],
                            "link_spread_m": reg.metrics["link_spread_m"],
                            "bias_m": reg.metrics["bias_m"]})
    summary = []
    print("| model scale | method | trials | success | t err median (mm) | rot err median "
          "(deg) | verdict ok | median confidence | median link spread (mm) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for scale in (1.0, 1.02, 1.03):
        for method in ("seeded", "global"):
            sel = [r for r in rows if r["scale"] == scale and r["method"] == method]
            row = {"scale": scale, "method": method, "trials": len(sel),
                   "success_rate": float(np.mean([r["success"] for r in sel])),
                   "t_err_median_m": float(np.median([r["t_err_m"] for r in sel])),
                   "r_err_median_deg": float(np.median([r["r_err_deg"] for r in sel])),
                   "verdict_ok_rate": float(np.mean([r["verdict_ok"] for r in sel])),
                   "confidence_median": float(np.median([r["confidence"] for r in sel])),
                   "link_spread_median_m": float(np.median([r["link_spread_m"] for r in sel]))}
            summary.append(row)
            print(f"| {scale:.2f} | {method} | {row['trials']} | "
                  f"{100 * row['success_rate']:.0f} % | {1000 * row['t_err_median_m']:.1f} | "
                  f"{row['r_err_median_deg']:.2f} | {100 * row['verdict_ok_rate']:.0f} % | "
                  f"{row['confidence_median']:.2f} | "
                  f"{1000 * row['link_spread_median_m']:.1f} |")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"command": "python bench/register_approx_model.py "
                                               f"--cells {args.cells} --seeds {args.seeds}",
                                    "summary": summary}, indent=1) + "\n")


if __name__ == "__main__":
    main()
