"""End-effector drag: time per engaged frame of the drag hook, numpy against compiled.

The shipped drag session (`sessions/kr5_tool_drag`, the robot at the world origin) is
guided in `--mode ee`; every frame the solver hands to the end-effector hook is recorded
(its `EeRequest`). The recorded frames are then replayed through two fresh hooks side by
side, the numpy drag (`EeDragHook(compiled=False)`, the drag as it was) and the compiled
one (`hgcli.guidance.ee_kernels.drag_step`), alternating which goes first, `--repeats`
times; each call of `EeDragHook.__call__` is timed with `perf_counter_ns`. The two hooks'
joint targets are compared frame by frame (they must agree to float noise). With
`--collision` the hooks also get the session's collision checker (each its own), as the
real-time loop's do, and the whole frame is timed too as the real-time loop computes it
(`GuidanceSolver.step` with the hook, then the loop's own collision check), two solvers
side by side, one per drag path. With `--minutes M` the recording is instead the one
`bench/realtime_latency.py` replays (M minutes of the hand holding the tool along a slow
Lissajous figure, a 50 ms dropout every 20 s, at its ground-truth base pose).

    .venv/bin/python bench/ee_step.py [--repeats 5] [--collision] [--minutes M]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from hgcli.guidance.config import GuideConfig
from hgcli.guidance.ee_drag import EeDragHook
from hgcli.guidance.hooks import attach_hooks
from hgcli.guidance.solver import GuidanceSolver
from hgcli.guidance.types import EeRequest
from hgcli.robot import load_robot
from hgcli.session.artifacts import load_registration
from hgcli.session.store import load_session

ROOT = Path(__file__).resolve().parent.parent
SESSION = ROOT / "sessions" / "kr5_tool_drag"
RESULTS = ROOT / "bench" / "results"


def record_requests(cfg: GuideConfig, collision: bool, path: Path, base2world: np.ndarray
                    ) -> tuple[list[EeRequest], dict[str, Any]]:
    """The session's frames that go to the ee hook, and what the replay hooks need."""
    session = load_session(path)
    robot = load_robot(session.manifest.robot)
    q0 = np.clip(np.asarray(session.manifest.joints_at_seed, np.float64), robot.lower,
                 robot.upper)
    cfg = replace(cfg, collision=replace(cfg.collision, enabled=collision))
    solver = GuidanceSolver(robot, base2world, cfg, q0)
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


def measure(orientation: str, collision: bool, repeats: int, path: Path,
            base2world: np.ndarray) -> dict[str, Any]:
    base = GuideConfig(mode="ee")
    cfg = replace(base, ee=replace(base.ee, orientation=orientation))
    requests, setup = record_requests(cfg, collision, path, base2world)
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


def measure_frames(path: Path, base2world: np.ndarray) -> dict[str, Any]:
    """Per frame: solver step (with the ee hook) and the real-time loop's collision check
    and cut-back, numpy and compiled drag side by side (alternating which goes first)."""
    session = load_session(path)
    robot = load_robot(session.manifest.robot)
    q0 = np.clip(np.asarray(session.manifest.joints_at_seed, np.float64), robot.lower,
                 robot.upper)
    base = GuideConfig(mode="ee")
    cfg = replace(base, collision=replace(base.collision, enabled=True))
    loops = {}
    for name in ("numpy", "compiled"):
        solver = GuidanceSolver(robot, base2world, cfg, q0)
        hooks = attach_hooks(solver, cfg, mesh=session.mesh, q_seed=q0,
                             t0_ns=int(session.hands.t_ns[0]))
        assert hooks.ee is not None and hooks.checker is not None
        hooks.ee.compiled = name == "compiled"   # the drag built at each grasp follows it
        loops[name] = (solver, hooks.checker, [q0.copy(), hooks.checker.clearance(q0)])
    h = session.hands
    times: dict[str, list[int]] = {"numpy": [], "compiled": []}
    for i in range(len(h)):
        for name in (("numpy", "compiled") if i % 2 == 0 else ("compiled", "numpy")):
            solver, checker, state = loops[name]
            started = time.perf_counter_ns()
            res = solver.step(int(h.t_ns[i]), h.position[i], h.flags[i], h.orientation[i])
            verdict = checker.check(state[0], res.target_q, state[1])
            state[1] = verdict.clearance
            if verdict.status == "stop":
                solver.q[:] = verdict.q
            state[0] = np.array(verdict.q if verdict.status == "stop" else res.target_q)
            times[name].append(time.perf_counter_ns() - started)
    a, b = (stats_us(np.asarray(times[k], np.float64)) for k in ("numpy", "compiled"))
    return {"frames": len(h), "numpy": a, "compiled": b,
            "ratio_median": a["median_us"] / b["median_us"],
            "ratio_p99": a["p99_us"] / b["p99_us"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--collision", action="store_true",
                    help="also time the hooks with the session's collision checker")
    ap.add_argument("--minutes", type=float, default=None,
                    help="replay bench/realtime_latency.py's recording of this length instead")
    ap.add_argument("--name", default="ee_step")
    args = ap.parse_args()
    cases = [("hold", False), ("follow", False)] + ([("hold", True)] if args.collision else [])
    with tempfile.TemporaryDirectory() as tmp:
        if args.minutes is None:
            path, base2world, source = SESSION, np.eye(4), "sessions/kr5_tool_drag"
        else:
            from realtime_latency import long_session

            path = long_session(Path(tmp) / "long", args.minutes)
            base2world = load_registration(path).robot_base2world
            source = f"bench/realtime_latency.py recording, {args.minutes:g} min"
        rows = [measure(o, c, args.repeats, path, base2world) for o, c in cases]
        frames = measure_frames(path, base2world) if args.collision else None
    print(f"recording: {source}")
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
    if frames is not None:
        a, b = frames["numpy"], frames["compiled"]
        print(f"whole frame (solver step + collision check), {frames['frames']} frames: "
              f"numpy median {a['median_us']:.0f} / p99 {a['p99_us']:.0f} µs, compiled "
              f"{b['median_us']:.0f} / {b['p99_us']:.0f} µs, ratio "
              f"{frames['ratio_median']:.1f} / {frames['ratio_p99']:.1f}")
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / f"{args.name}.json").write_text(json.dumps(
        {"recording": source, "rows": rows, "whole_frame": frames}, indent=1) + "\n")


if __name__ == "__main__":
    main()
