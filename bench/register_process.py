"""Benchmark ``hgcli register`` as a process against the registration itself in-process,
on the big example (``hgcli simulate --density big``), this branch ("after") and a
checkout of main ("before", ``--before``) side by side in one run.

In-process: one Python process loads the session and the robot, registers once (not
timed: first-call costs), then times ``register_scan`` ``--runs`` times. As a process:
``hgcli register SESSION --json`` from the shell, ``--runs`` times each, alternated
(after one untimed run each, which records the files' stamps and fills the robot cache).
Both sides keep their compiled bytecode in one scratch folder (``PYTHONPYCACHEPREFIX``:
nothing is written into the "before" checkout) and the user cache in another. The
overhead of a process is its time over the in-process median; where it goes is read
from the command's own ``timing_s`` and from ``python -X importtime`` on the command.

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


def bench_env(tmp: Path) -> dict[str, str]:
    """The same conditions for both sides: compiled bytecode kept outside the checkouts
    (nothing is written into the "before" one), the user cache in a scratch folder."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env.update(PYTHONPYCACHEPREFIX=str(tmp / "pycache"), XDG_CACHE_HOME=str(tmp / "xdg"))
    return env


def process_run(exe: str, session: Path, env: dict[str, str]) -> dict[str, object]:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run([exe, "register", str(session), "--json"], capture_output=True,
                          text=True, env=env, check=False)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"{exe} register failed:\n{proc.stderr}")
    timing = json.loads(proc.stdout)["timing_s"]
    return {"wall_s": wall, "cpu_s": (after.ru_utime - before.ru_utime)
            + (after.ru_stime - before.ru_stime), "timing_s": timing}


HEAVY = ("hgcli.cli", "open3d", "trimesh", "yourdfpy", "small_gicp", "scipy.spatial",
         "numpy", "numba", "lxml.etree", "hgcli.registration.pipeline")


def imports_s(exe_python: str, session: Path, env: dict[str, str]) -> dict[str, float]:
    """Cumulative import seconds of the heavy libraries that ``hgcli register`` itself
    loads (``python -X importtime`` on the command; a library it does not load is
    absent)."""
    # -P: the checkout the benchmark runs from must not shadow the other side's hgcli
    proc = subprocess.run([exe_python, "-P", "-X", "importtime", "-m", "hgcli", "register",
                           str(session), "--json"], capture_output=True, text=True,
                          check=True, env={**os.environ, **env})
    out: dict[str, float] = {}
    for line in proc.stderr.splitlines():
        parts = [p.strip() for p in line.split("|")]
        if len(parts) == 3 and parts[2] in HEAVY and parts[2] not in out:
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
    ap.add_argument("--before-commit", default="", help="what --before runs")
    args = ap.parse_args()
    results: dict[str, object] = {"load_average_at_start": os.getloadavg(),
                                  "runs": args.runs, "before": str(args.before),
                                  "before_commit": args.before_commit}
    with tempfile.TemporaryDirectory(prefix="hgcli-bench-reg-") as t:
        tmp = Path(t)
        session = tmp / "big"
        if args.session:
            shutil.copytree(args.session, session)
        else:
            subprocess.run([HGCLI, "simulate", str(session), "--density", "big"], check=True,
                           stdout=subprocess.DEVNULL)
        env = bench_env(tmp)
        inproc = subprocess.run([sys.executable, "-c", IN_PROCESS, str(session),
                                 str(args.runs)], capture_output=True, text=True, check=True,
                                env=env)
        ip = json.loads(inproc.stdout)
        base_wall, base_cpu = med(ip["wall"]), med(ip["cpu"])
        cases = {"after": (HGCLI, env), "before": (str(args.before), env)}
        for exe, env in cases.values():
            process_run(exe, session, env)  # untimed: stamps, bytecode and robot cache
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
        results["imports_s"] = {
            "after": imports_s(sys.executable, session, env),
            "before": imports_s(str(args.before.parent / "python"), session, env)}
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
