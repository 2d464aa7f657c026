"""End-effector drag: time per engaged frame of the drag hook, numpy against compiled.

The shipped drag session (`sessions/kr5_tool_drag`, the robot at the world origin) is
guided in `--mode ee`; every frame the solver hands to the end-effector hook is recorded
(its `EeRequest`). The recorded frames are then replayed through two fresh hooks side by
side, the numpy drag (`EeDragHook(compiled=False)`, the drag as it was) and the compiled
one (`hgcli.guidance.ee_kernels.drag_step`), alternating which goes first, `--repeats`
times; each call of `EeDragHook.__call__` is timed with `perf_counter_ns`. The two hooks'
joint targets are compared frame by frame (they must agree to float noise). With
`--collision` the hooks also get the session's collision checker (each its own), as the
real-time loop's do.

    .venv/bin/python bench/ee_step.py [--repeats 5] [--collision]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from hgcli.guidance.config import GuideConfig
from hgcli.guidance.ee_drag import EeDragHook
from hgcli.guidance.hooks import attach_hooks
from hgcli.guidance.solver import EeRequest, GuidanceSolver
from hgcli.robot import load_robot
from hgcli.session.store import load_session

ROOT = Path(__file__).resolve().parent.parent
SESSION = ROOT / "sessions" / "kr5_tool_drag"
RESULTS = ROOT / "bench" / "results"


def record_requests(cfg: GuideConfig, collision: bool) -> tuple[list[EeRequest], dict[str, Any]]:
    """The session's frames that go to the ee hook, and what the replay hooks need."""
    session = load_session(SESSION)
    robot = load_robot(session.manifest.robot)
    q0 = np.clip(np.asarray(session.manifest.joints_at_seed, np.float64), robot.lower,
                 robot.upper)
    cfg = replace(cfg, collision=replace(cfg.collision, enabled=collision))
    solver = GuidanceSolver(robot, np.eye(4), cfg, q0)
    hooks = attach_hooks(solver, cfg, mesh=session.mesh, q_seed=q0,
                         t0_ns=int(session.hands.t_ns[0]))
    assert hooks.ee is not None
    live = hooks.ee
    seen: list[EeRequest] = []

    def recorder(req: EeRequest) -> tuple[np.ndarray, list[Any]]:
        seen.append(req)
        return live(req)

    solver.ee = recorder
    h = session.hands
    solver.run(h.t_ns, h.position, h.flags, h.orientation)
    z = solver.zones
    setup = {"robot": robot, "cfg": cfg.ee, "links": z.link_names,
             "world2base": solver.world2base, "checker": hooks.checker,
             "speed_points": (z.check_points, z.check_segment),
             "speed_budget_m_s": cfg.speed_margin * cfg.cartesian_speed_limit_m_s}
    return seen, setup


def hook(setup: dict[str, Any], compiled: bool) -> EeDragHook:
    checker = setup["checker"]
    return EeDragHook(setup["robot"], setup["cfg"], setup["links"], setup["world2base"],
                      None if checker is None else checker.fork(),
                      speed_points=setup["speed_points"],
                      speed_budget_m_s=setup["speed_budget_m_s"], compiled=compiled)


def stats_us(ns: np.ndarray) -> dict[str, float]:
    us = ns * 1e-3
    return {"median_us": float(np.median(us)), "p99_us": float(np.percentile(us, 99)),
            "max_us": float(np.max(us)), "mean_us": float(np.mean(us))}


def measure(orientation: str, collision: bool, repeats: int) -> dict[str, Any]:
    base = GuideConfig(mode="ee")
    cfg = replace(base, ee=replace(base.ee, orientation=orientation))
    requests, setup = record_requests(cfg, collision)
    times: dict[str, list[int]] = {"numpy": [], "compiled": []}
    worst = 0.0
    for rep in range(repeats):
        hooks = {"numpy": hook(setup, False), "compiled": hook(setup, True)}
        for i, req in enumerate(requests):
            order = ("numpy", "compiled") if (i + rep) % 2 == 0 else ("compiled", "numpy")
            out = {}
            for name in order:
                started = time.perf_counter_ns()
                q, _ = hooks[name](req)
                times[name].append(time.perf_counter_ns() - started)
                out[name] = q
            worst = max(worst, float(np.max(np.abs(out["numpy"] - out["compiled"]))))
    a, b = (stats_us(np.asarray(times[k], np.float64)) for k in ("numpy", "compiled"))
    return {"orientation": orientation, "collision_check": collision,
            "engaged_frames": len(requests), "repeats": repeats, "numpy": a, "compiled": b,
            "ratio_median": a["median_us"] / b["median_us"],
            "ratio_p99": a["p99_us"] / b["p99_us"], "max_abs_dq_difference_rad": worst}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--collision", action="store_true",
                    help="also time the hooks with the session's collision checker")
    ap.add_argument("--name", default="ee_step")
    args = ap.parse_args()
    cases = [("hold", False), ("follow", False)] + ([("hold", True)] if args.collision else [])
    rows = [measure(o, c, args.repeats) for o, c in cases]
    print("| orientation | collision | frames × repeats | numpy median / p99 (µs) | "
          "compiled median / p99 (µs) | ratio median / p99 | max |Δq| (rad) |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        a, b = r["numpy"], r["compiled"]
        print(f"| {r['orientation']} | {'on' if r['collision_check'] else 'off'} | "
              f"{r['engaged_frames']} × {r['repeats']} | {a['median_us']:.0f} / "
              f"{a['p99_us']:.0f} | {b['median_us']:.1f} / {b['p99_us']:.1f} | "
              f"{r['ratio_median']:.1f} / {r['ratio_p99']:.1f} | "
              f"{r['max_abs_dq_difference_rad']:.1e} |")
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / f"{args.name}.json").write_text(json.dumps({"rows": rows}, indent=1) + "\n")


if __name__ == "__main__":
    main()
