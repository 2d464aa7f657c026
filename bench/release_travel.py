"""Benchmark: how far the grasped point travels after the hand lets go, against its speed.

Random pushes (links 1, 2, 3 and the tool, hand speeds 0.12–0.295 m/s: a faster hand lets
go before it moves anything, and the tool then runs at the Cartesian cap) end in a release
of every kind: tracking lost, a teleport (a
glitch), a fast pull out of the zone. For each, the speed of the grasped point (carried by
the commanded joints) when the stop begins and its path length to rest are recorded.
Prints the envelope per speed band and writes bench/results/release_travel.json; the
figures feed docs/guide.md's release table. Run: .venv/bin/python bench/release_travel.py
[--trials N]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from hgcli.guidance.config import GuideConfig
from hgcli.guidance.offline import run_offline
from hgcli.guidance.solver import GuidanceSolver
from hgcli.robot import load_robot
from tests.guidance.streams import frame_times, hands_from_points

LINKS = (("link_1", (0.1, 0.1, 0.1)), ("link_2", (0.3, 0.0, 0.1)),
         ("link_3", (0.1, 0.0, 0.05)), ("link_6", (0.0, 0.0, 0.0)))


def release_travel(robot, cfg, zones, q0, rng) -> dict | None:
    link, off = LINKS[int(rng.integers(len(LINKS)))]
    pose = robot.link_pose(q0, link)
    start = pose[:3, :3] @ np.array(off) + pose[:3, 3]
    d = rng.normal(size=3)
    d /= np.linalg.norm(d)
    speed = float(rng.uniform(0.12, 0.295))   # faster lets go at once (release speed)
    n = 150
    t = np.arange(n) / 60.0
    pts = start + np.outer(np.minimum(t, 0.6 + 1.2 * rng.random()), d * speed)
    cut = int(rng.integers(20, 110))
    how = ("lost", "glitch", "pull")[int(rng.integers(3))]
    if how == "lost":
        pts[cut:] = np.nan
    elif how == "glitch":
        pts[cut:] += d * 0.5
    else:
        pts[cut:] = pts[cut] + np.outer(t[cut:] - t[cut], d * 1.0)
    res = run_offline(robot, np.eye(4), cfg, hands_from_points(frame_times(n), pts), q0)
    stops = [e for e in res.events if e.kind in ("release_stop", "watchdog_stop")]
    eng = np.flatnonzero(res.frames.link[:, 1] >= 0)
    if not stops or not len(eng):
        return None
    last = eng[-1]
    g, z = res.frames.grasp_local[last, 1], res.frames.link[last, 1]
    seg = robot.segment_frames(res.position)[:, zones.segment[z]]
    p = np.einsum("kij,j->ki", seg[:, :3, :3], g) + seg[:, :3, 3]
    k0 = int(np.searchsorted(res.t_ns, stops[0].t_ns))
    v = float(np.linalg.norm(p[k0] - p[k0 - 1]) / (cfg.cycle_ns * 1e-9))
    still = np.flatnonzero(~np.any(res.velocity[k0:] != 0.0, axis=1))
    rest = k0 + int(still[0]) if still.size else len(p) - 1     # the stop's end
    travel = float(np.sum(np.linalg.norm(np.diff(p[k0 - 1:rest + 1], axis=0), axis=1)))
    return {"link": link, "how": how, "hand_speed_m_s": speed, "speed_m_s": v,
            "travel_m": travel, "max_lead_m": res.lead["max_lead_m"]}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=300)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" /
                                         "release_travel.json"))
    args = ap.parse_args()
    robot = load_robot("kr5_arc")
    cfg = GuideConfig()
    q0 = np.radians([10.0, -80.0, 80.0, 0.0, 30.0, 0.0])
    zones = GuidanceSolver(robot, np.eye(4), cfg, q0).zones
    rng = np.random.default_rng(15)
    rows = [r for _ in range(args.trials)
            if (r := release_travel(robot, cfg, zones, q0, rng)) is not None]
    bands = []
    for lo in np.arange(0.0, 0.25, 0.05):
        sel = [r for r in rows if lo <= r["speed_m_s"] < lo + 0.05]
        if sel:
            bands.append({"speed_from_m_s": float(lo), "speed_to_m_s": float(lo + 0.05),
                          "releases": len(sel),
                          "max_travel_m": max(r["travel_m"] for r in sel),
                          "median_travel_m": float(np.median([r["travel_m"] for r in sel]))})
    out = {"trials": args.trials, "releases": len(rows), "bands": bands,
           "max_travel_m": max(r["travel_m"] for r in rows),
           "max_speed_m_s": max(r["speed_m_s"] for r in rows),
           "max_lead_m": max(r["max_lead_m"] for r in rows), "rows": rows}
    print(f"{len(rows)} releases of {args.trials} pushes; worst travel "
          f"{out['max_travel_m'] * 1e3:.1f} mm, fastest {out['max_speed_m_s'] * 1e3:.0f} mm/s")
    print("speed (mm/s)   releases   median travel   max travel (mm)")
    for b in bands:
        print(f"{b['speed_from_m_s'] * 1e3:4.0f}-{b['speed_to_m_s'] * 1e3:<4.0f}     "
              f"{b['releases']:5d}      {b['median_travel_m'] * 1e3:7.1f}       "
              f"{b['max_travel_m'] * 1e3:7.1f}")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
