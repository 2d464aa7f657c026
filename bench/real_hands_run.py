"""One guide run for bench/real_hands.py, by whichever hgcli the interpreter imports (the
branch's or main's): guide a session and measure, from the trajectory and the session's
hands only (so both versions are measured the same way), the lead and lag at the grasped
point, the travel after each release and the re-anchors. Prints one JSON line.

Usage: PYTHON bench/real_hands_run.py SESSION_DIR MODE
"""

from __future__ import annotations

import json
import sys
import time
import tomllib
from pathlib import Path

import numpy as np


def main() -> None:
    from hgcli.guidance.config import GuideConfig
    from hgcli.guidance.pipeline import guide_session
    from hgcli.robot import load_robot
    from hgcli.session.store import load_session

    d, mode = Path(sys.argv[1]), sys.argv[2]
    b2w = np.asarray(tomllib.loads((d / "ground_truth.toml").read_text())["robot_base2world"])
    started = time.perf_counter()
    traj = guide_session(d, GuideConfig(mode=mode), base2world=b2w)
    wall = time.perf_counter() - started
    session = load_session(d)
    robot = load_robot(session.manifest.robot)
    w2b = np.linalg.inv(b2w)
    hands = session.hands
    palm = hands.position[:, :, 0, :].astype(np.float64)        # (F, 2, 3) world
    ft, link = traj.frame_t_ns, traj.frame_link
    zone_links = list(traj.link_names)
    q_cmd = np.stack([np.interp(ft, traj.t_ns, traj.position[:, j])
                      for j in range(robot.dof)], axis=1)
    frame_of = {int(t): i for i, t in enumerate(hands.t_ns)}
    leads: list[float] = []
    lags: list[float] = []
    engagements = 0
    travels: list[float] = []
    for h in range(2):
        held = link[:, h] >= 0
        starts = np.flatnonzero(held & ~np.concatenate([[False], held[:-1]]))
        for s in starts:
            e = s
            while e + 1 < len(ft) and link[e + 1, h] == link[s, h]:
                e += 1
            engagements += 1
            name = zone_links[int(link[s, h])]
            i0 = frame_of.get(int(ft[s]))
            if i0 is None or not np.all(np.isfinite(palm[i0, h])):
                continue
            # the grasp: the palm where it engaged, fixed to the link at the commanded pose
            pose0 = robot.link_pose(q_cmd[s], name)
            g = np.linalg.inv(pose0) @ np.append(w2b[:3, :3] @ palm[i0, h] + w2b[:3, 3], 1.0)
            sel = np.arange(s, e + 1)
            tgt = robot.link_pose(traj.frame_target[sel], name) @ g
            cmd = robot.link_pose(q_cmd[sel], name) @ g
            leads += np.linalg.norm(tgt[:, :3] - cmd[:, :3], axis=1).tolist()
            idx = [frame_of.get(int(t)) for t in ft[sel]]
            hp = np.array([palm[i, h] if i is not None else np.full(3, np.nan) for i in idx])
            hb = hp @ w2b[:3, :3].T + w2b[:3, 3]
            lag = np.linalg.norm(hb - cmd[:, :3], axis=1)
            lags += lag[np.isfinite(lag)].tolist()
            # after the release: the grasped point's path until the robot is at rest
            k0 = int(np.searchsorted(traj.t_ns, ft[e]))
            moving = np.any(traj.velocity[k0:] != 0.0, axis=1)
            still = np.flatnonzero(~moving)
            k1 = k0 + (int(still[0]) if still.size else len(moving) - 1)
            nxt = ft[e + 1:][(link[e + 1:] >= 0).any(axis=1)]
            if nxt.size:
                k1 = min(k1, int(np.searchsorted(traj.t_ns, nxt[0])))
            pts = (robot.link_pose(traj.position[k0:k1 + 1], name) @ g)[:, :3]
            travels.append(float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1))))
    s = traj.summary
    fid = s.get("fidelity", {})
    out = {
        "engagements": engagements,
        "lead_median_m": float(np.median(leads)) if leads else 0.0,
        "lead_p95_m": float(np.percentile(leads, 95)) if leads else 0.0,
        "lead_max_m": float(np.max(leads)) if leads else 0.0,
        "lag_median_m": float(np.median(lags)) if lags else 0.0,
        "lag_p95_m": float(np.percentile(lags, 95)) if lags else 0.0,
        "release_travel_max_m": max(travels, default=0.0),
        "reanchors": int(s.get("lead", {}).get("reanchors", 0)),
        "reanchor_events": sum(e.kind == "reanchor" for e in traj.events),
        "release_stops": sum(e.kind == "release_stop" for e in traj.events),
        "engaged_share": s.get("engaged_share"),
        "fidelity_median_m": fid.get("median_m"),
        "fidelity_p95_m": fid.get("p95_m"),
        "fidelity_lag_s": fid.get("lag_s"),
        "motion_realised": fid.get("motion_realised"),
        "speed_violations": s["safety"].get("speed_violations"),
        "wall_s": wall,
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
