"""Benchmark ``hgcli register`` as a process against the registration itself in-process,
on the big example (``hgcli simulate --density big``), this branch ("after") and main
("before") side by side in one run.

"before" is a clean copy of ``--base`` (default main, ``git archive``, nothing checked
out) run with this venv's libraries, or ``--before``: another tree or an ``hgcli``
executable. A tree runs as ``python -P -m hgcli`` with it first on ``PYTHONPATH``; this
branch runs the same way from its own tree, so both sides start alike.

In-process: one Python process per side loads the session and the robot, registers once
(not timed: first-call costs), then times ``register_scan`` ``--runs`` times, each time
twice: with the model cloud the first call cached (a repeat of the same session), and
with that cache cleared (what registering another session costs). As a
process: ``hgcli register SESSION --json``, ``--runs`` times each, alternated (after one
untimed run each, which records the files' stamps and fills the robot cache). Between
them, this branch's library does the same registration and saves the same outputs in a
fresh ``python -c`` process with no command line: what a process costs even with a CLI
that cost nothing.
Both sides keep their compiled bytecode in one scratch folder (``PYTHONPYCACHEPREFIX``:
nothing is written into the "before" checkout) and the user cache in another. The
overhead of a process is its time over the in-process median; where it goes is read
from the command's own ``timing_s`` and from ``python -X importtime`` on the command.

    .venv/bin/python bench/register_process.py [--runs 5] [--session DIR] [--base main]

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

sys.path.insert(0, str(Path(__file__).resolve().parent))

from register_speed import ROOT, export_tree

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
try:
    from hgcli.registration.sampling import _MODEL_CACHE
except ImportError:  # a tree from before the model cloud was cached
    _MODEL_CACHE = {}
walls, cpus, fresh_walls, fresh_cpus = [], [], [], []
for _ in range(int(sys.argv[2])):
    t, c = time.perf_counter(), time.process_time()
    register_scan(*args)
    walls.append(time.perf_counter() - t); cpus.append(time.process_time() - c)
    _MODEL_CACHE.clear()  # as for another session: the model cloud sampled again
    t, c = time.perf_counter(), time.process_time()
    register_scan(*args)
    fresh_walls.append(time.perf_counter() - t); fresh_cpus.append(time.process_time() - c)
print(json.dumps({"wall": walls, "cpu": cpus, "fresh_wall": fresh_walls,
                  "fresh_cpu": fresh_cpus}))
"""

# The library's own work in a fresh process, no command line: what a process costs beyond
# the registration even with a CLI that cost nothing (interpreter, numpy, the session and
# robot, the model cloud, first calls, the saved outputs).
LIBRARY_PROCESS = """
import sys
from hgcli.registration import RegisterConfig, register_session
from hgcli.session.artifacts import save_registration
save_registration(sys.argv[1], register_session(sys.argv[1], RegisterConfig()))
"""


def bench_env(tmp: Path) -> dict[str, str]:
    """The same conditions for both sides: compiled bytecode kept outside the checkouts
    (nothing is written into the "before" one), the user cache in a scratch folder."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env.update(PYTHONPYCACHEPREFIX=str(tmp / "pycache"), XDG_CACHE_HOME=str(tmp / "xdg"))
    return env


def command(side: Path, env: dict[str, str]) -> tuple[list[str], dict[str, str]]:
    """How to run one side's hgcli: a tree as ``python -P -m hgcli``, else the executable."""
    if side.is_dir():
        return [sys.executable, "-P", "-m", "hgcli"], {**env, "PYTHONPATH": str(side)}
    return [str(side)], env


def timed(argv: list[str], env: dict[str, str]) -> tuple[float, float, str]:
    """Wall and CPU seconds of a child process, and its standard output."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(argv, capture_output=True, text=True, env=env, check=False)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} failed:\n{proc.stderr}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, proc.stdout


def process_run(cmd: list[str], session: Path, env: dict[str, str]) -> dict[str, object]:
    wall, cpu, out = timed([*cmd, "register", str(session), "--json"], env)
    return {"wall_s": wall, "cpu_s": cpu, "timing_s": json.loads(out)["timing_s"]}


def library_run(cmd: list[str], session: Path, env: dict[str, str]) -> dict[str, float]:
    """The same registration and saved outputs from the library in a fresh process."""
    python = cmd[0] if len(cmd) > 1 else str(Path(cmd[0]).parent / "python")
    wall, cpu, _ = timed([python, "-P", "-c", LIBRARY_PROCESS, str(session)], env)
    return {"wall_s": wall, "cpu_s": cpu}


HEAVY = ("hgcli.cli", "open3d", "trimesh", "yourdfpy", "small_gicp", "scipy.spatial",
         "scipy", "numpy", "numba", "lxml.etree", "hgcli.registration.pipeline", "typer",
         "pydantic", "typer._adapters")


def imports_s(cmd: list[str], session: Path, env: dict[str, str]) -> dict[str, float]:
    """Cumulative import seconds of the heavy libraries that ``hgcli register`` itself
    loads (``python -X importtime`` on the command; a library it does not load is
    absent)."""
    python = cmd[0] if len(cmd) > 1 else str(Path(cmd[0]).parent / "python")
    # -P: the checkout the benchmark runs from must not shadow the other side's hgcli
    proc = subprocess.run([python, "-P", "-X", "importtime", "-m", "hgcli", "register",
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


def in_process(side: Path, session: Path, runs: int, env: dict[str, str]) -> dict[str, float]:
    """Median wall and CPU seconds of ``register_scan`` in one process of a side's code."""
    extra = {"PYTHONPATH": str(side)} if side.is_dir() else {}
    python = sys.executable if side.is_dir() else str(side.parent / "python")
    proc = subprocess.run([python, "-P", "-c", IN_PROCESS, str(session), str(runs)],
                          capture_output=True, text=True, check=True, env={**env, **extra})
    ip = json.loads(proc.stdout)
    return {"register_scan_wall_median_s": med(ip["wall"]),
            "register_scan_cpu_median_s": med(ip["cpu"]),
            "register_scan_model_resampled_wall_median_s": med(ip["fresh_wall"]),
            "register_scan_model_resampled_cpu_median_s": med(ip["fresh_cpu"])}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--session", type=Path, help="a big-mesh session (default: simulate "
                    "one)")
    ap.add_argument("--base", default="main", help="the revision to compare against")
    ap.add_argument("--before", type=Path, help="instead of --base: a tree or an hgcli "
                    "executable")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="hgcli-bench-reg-") as t:
        tmp = Path(t)
        before = args.before or export_tree(args.base, tmp)
        base_rev = "" if args.before else subprocess.run(
            ["git", "-C", str(ROOT), "rev-parse", "--short", args.base], capture_output=True,
            text=True, check=True).stdout.strip()
        results: dict[str, object] = {
            "load_average_at_start": os.getloadavg(), "runs": args.runs,
            "before_source": str(args.before or f"{args.base} at {base_rev} (git archive)"),
            "after_commit": subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short",
                                            "HEAD"], capture_output=True, text=True,
                                           check=True).stdout.strip()}
        session = tmp / "big"
        if args.session:
            shutil.copytree(args.session, session)
        else:
            subprocess.run([HGCLI, "simulate", str(session), "--density", "big"], check=True,
                           stdout=subprocess.DEVNULL)
        env = bench_env(tmp)
        sides = {"after": ROOT, "before": before}
        cases = {name: command(side, env) for name, side in sides.items()}
        inproc = {name: in_process(side, session, args.runs, env)
                  for name, side in sides.items()}
        for cmd, cenv in cases.values():
            process_run(cmd, session, cenv)  # untimed: stamps, bytecode and robot cache
        runs: dict[str, list[dict[str, object]]] = {k: [] for k in cases}
        library: list[dict[str, float]] = []
        for _ in range(args.runs):  # alternate, so both see the same load
            for name, (cmd, cenv) in cases.items():
                runs[name].append(process_run(cmd, session, cenv))
            library.append(library_run(cases["after"][0], session, cases["after"][1]))
        for name in cases:
            walls = [float(r["wall_s"]) for r in runs[name]]  # type: ignore[arg-type]
            cpus = [float(r["cpu_s"]) for r in runs[name]]  # type: ignore[arg-type]
            loads = [float(r["timing_s"]["load"]) for r in runs[name]]  # type: ignore[index]
            own = inproc[name]
            results[name] = {
                "process_wall_median_s": med(walls), "process_cpu_median_s": med(cpus),
                "session_and_robot_load_median_s": med(loads), "in_process": own,
                "ratio_wall_to_in_process": round(
                    med(walls) / own["register_scan_wall_median_s"], 2),
                "ratio_cpu_to_in_process": round(
                    med(cpus) / own["register_scan_cpu_median_s"], 2),
                "walls_s": [round(w, 3) for w in walls], "cpus_s": [round(c, 3) for c in cpus]}
        lib_wall = med([r["wall_s"] for r in library])
        lib_cpu = med([r["cpu_s"] for r in library])
        own = inproc["after"]
        results["after_library_process"] = {
            "wall_median_s": lib_wall, "cpu_median_s": lib_cpu,
            "ratio_wall_to_in_process": round(lib_wall / own["register_scan_wall_median_s"], 2),
            "ratio_cpu_to_in_process": round(lib_cpu / own["register_scan_cpu_median_s"], 2)}
        results["imports_s"] = {name: imports_s(cmd, session, cenv)
                                for name, (cmd, cenv) in cases.items()}
    results["load_average_at_end"] = os.getloadavg()
    for name in cases:
        r = results[name]
        ip = inproc[name]
        print(f"{name}: in-process register_scan {ip['register_scan_wall_median_s']:.2f} s "
              f"wall ({ip['register_scan_cpu_median_s']:.2f} CPU s); as a process "
              f"{r['process_wall_median_s']:.2f} s wall "  # type: ignore[index]
              f"({r['ratio_wall_to_in_process']}x), {r['process_cpu_median_s']:.2f} CPU s "  # type: ignore[index]
              f"({r['ratio_cpu_to_in_process']}x); session + robot load "  # type: ignore[index]
              f"{r['session_and_robot_load_median_s']:.2f} s")  # type: ignore[index]
    lp = results["after_library_process"]
    print(f"after, the library in a fresh process (no command line): {lp['wall_median_s']:.2f} s "  # type: ignore[index]
          f"wall ({lp['ratio_wall_to_in_process']}x), {lp['cpu_median_s']:.2f} CPU s "  # type: ignore[index]
          f"({lp['ratio_cpu_to_in_process']}x)")  # type: ignore[index]
    own = inproc["after"]
    print(f"after, in-process with the model cloud sampled again each time: "
          f"{own['register_scan_model_resampled_wall_median_s']:.2f} s wall, "
          f"{own['register_scan_model_resampled_cpu_median_s']:.2f} CPU s")
    print("imports (s, cumulative):", results["imports_s"])
    out = ROOT / "bench" / "results" / "register_process.json"
    out.write_text(json.dumps(results, indent=2, sort_keys=True) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
