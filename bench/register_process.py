"""Benchmark ``hgcli register`` as a process against the registration itself in-process,
on the big example (``hgcli simulate --density big``), this branch ("after") and a
checkout of main ("before", ``--before``) side by side in one run.

In-process: one Python process loads the session and the robot, registers once (not
timed: first-call costs), then times ``register_scan`` ``--runs`` times. As a process:
``hgcli register SESSION --json`` from the shell, ``--runs`` times each (after one
untimed run, which records the files' stamps). The overhead of a process is its wall
time over the in-process median; where it goes is read from the command's own
``timing_s`` and from ``python -X importtime``.

    .venv/bin/python bench/register_process.py [--runs 5] [--session DIR]

Writes bench/results/register_process.json. The machine is shared: medians, and ratios
measured in the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
HGCLI = str(Path(sys.executable).parent / "hgcli")

IN_PROCESS = """
import json, sys, time
import numpy as np
from hgcli.registration import RegisterConfig
from hgcli.registration.pipeline import register_scan
from hgcli.robot import load_robot
from hgcli.session.store import load_session
s = load_session(sys.argv[1]); m = s.manifest
robot = load_robot(m.robot); cfg = RegisterConfig()
args = (s.mesh, robot, np.asarray(m.joints_at_seed, float), m.seed_base2world, cfg)
register_scan(*args)
walls, cpus = [], []
for _ in range(int(sys.argv[2])):
    t, c = time.perf_counter(), time.process_time()
    register_scan(*args)
    walls.append(time.perf_counter() - t); cpus.append(time.process_time() - c)
print(json.dumps({"wall": walls, "cpu": cpus}))
"""


def process_run(exe: str, session: Path, env: dict[str, str]) -> dict[str, object]:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run([exe, "register", str(session), "--json"], capture_output=True,
                          text=True, env={**os.environ, **env}, check=False)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"{exe} register failed:\n{proc.stderr}")
    timing = json.loads(proc.stdout)["timing_s"]
    return {"wall_s": wall, "cpu_s": (after.ru_utime - before.ru_utime)
            + (after.ru_stime - before.ru_stime), "timing_s": timing}


def imports_s(exe_python: str) -> dict[str, float]:
    """Cumulative import seconds of the heavy libraries a register process loads."""
    code = ("import hgcli.cli, hgcli.registration.pipeline, hgcli.robot.description, "
            "open3d, trimesh, yourdfpy, small_gicp, scipy.spatial")
    proc = subprocess.run([exe_python, "-X", "importtime", "-c", code], capture_output=True,
                          text=True, check=True, env={**os.environ,
                                                      "PYTHONDONTWRITEBYTECODE": "1"})
    out: dict[str, float] = {}
    for line in proc.stderr.splitlines():
        parts = [p.strip() for p in line.split("|")]
        if len(parts) == 3 and parts[2] in ("hgcli.cli", "open3d", "trimesh", "yourdfpy",
                                             "small_gicp", "scipy.spatial", "numpy",
                                             "hgcli.registration.pipeline"):
            out[parts[2]] = int(parts[1]) / 1e6
    return out


def med(values: list[float]) -> float:
    return round(statistics.median(values), 3)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--session", type=Path, help="a big-mesh session (default: simulate "
                    "one)")
    ap.add_argument("--before", type=Path, default=Path("/work/main/.venv/bin/hgcli"))
    args = ap.parse_args()
    results: dict[str, object] = {"load_average_at_start": os.getloadavg(),
                                  "runs": args.runs, "before": str(args.before)}
    with tempfile.TemporaryDirectory(prefix="hgcli-bench-reg-") as t:
        tmp = Path(t)
        session = tmp / "big"
        if args.session:
            shutil.copytree(args.session, session)
        else:
            subprocess.run([HGCLI, "simulate", str(session), "--density", "big"], check=True,
                           stdout=subprocess.DEVNULL)
        inproc = subprocess.run([sys.executable, "-c", IN_PROCESS, str(session),
                                 str(args.runs)], capture_output=True, text=True, check=True)
        ip = json.loads(inproc.stdout)
        base_wall, base_cpu = med(ip["wall"]), med(ip["cpu"])
        cases = {"after": (HGCLI, {}), "before": (str(args.before),
                                                  {"PYTHONDONTWRITEBYTECODE": "1"})}
        for exe, env in cases.values():
            process_run(exe, session, env)  # untimed: stamps recorded, caches warm
        runs: dict[str, list[dict[str, object]]] = {k: [] for k in cases}
        for _ in range(args.runs):  # alternate, so both see the same load
            for name, (exe, env) in cases.items():
                runs[name].append(process_run(exe, session, env))
        for name in cases:
            walls = [float(r["wall_s"]) for r in runs[name]]  # type: ignore[arg-type]
            cpus = [float(r["cpu_s"]) for r in runs[name]]  # type: ignore[arg-type]
            loads = [float(r["timing_s"]["load"]) for r in runs[name]]  # type: ignore[index]
            results[name] = {"process_wall_median_s": med(walls),
                             "process_cpu_median_s": med(cpus),
                             "session_and_robot_load_median_s": med(loads),
                             "ratio_wall_to_in_process": round(med(walls) / base_wall, 2),
                             "ratio_cpu_to_in_process": round(med(cpus) / base_cpu, 2),
                             "walls_s": [round(w, 3) for w in walls]}
        results["in_process"] = {"register_scan_wall_median_s": base_wall,
                                 "register_scan_cpu_median_s": base_cpu}
        results["imports_s"] = {"after": imports_s(sys.executable),
                                "before": imports_s(str(args.before.parent / "python"))}
    results["load_average_at_end"] = os.getloadavg()
    print(f"in-process register_scan: {base_wall:.2f} s wall ({base_cpu:.2f} CPU s)")
    for name in cases:
        r = results[name]
        print(f"hgcli register as a process, {name}: {r['process_wall_median_s']:.2f} s wall "  # type: ignore[index]
              f"({r['ratio_wall_to_in_process']}x), {r['process_cpu_median_s']:.2f} CPU s "  # type: ignore[index]
              f"({r['ratio_cpu_to_in_process']}x); session + robot load "  # type: ignore[index]
              f"{r['session_and_robot_load_median_s']:.2f} s")  # type: ignore[index]
    print("imports (s, cumulative):", results["imports_s"])
    out = ROOT / "bench" / "results" / "register_process.json"
    out.write_text(json.dumps(results, indent=2, sort_keys=True) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
