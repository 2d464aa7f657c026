"""Benchmark the first runs after set-up: cold ``hgcli demo`` and the first
``guide --mode ee --collision``, with this branch's set-up ("after": kernels compiled and
the built-in robot compiled into the robot cache by ``hgcli warmup``, files verified
once) and as before it ("before": the hgcli of a checkout of main, ``--before``), side by
side in one run.

Cases (``--cases``, default all):

- ``demo``: cold ``hgcli demo``, "before" with an empty numba cache (as a fresh clone of
  main had once);
- ``guide-cold``: the first ee + collision guide on the shipped drag session, "before"
  with an empty numba cache;
- ``guide``: the same guide with both sides set up (each side's kernels compiled into
  its own scratch cache first, not timed), ``--runs`` each, alternated; also the largest
  difference between the two sides' guided trajectories;
- ``compile``: the cold compile time of each kernel group (``hgcli warmup`` into an
  empty cache), and whether numba's optimisation level (``NUMBA_OPT``) cuts it.

Both sides keep compiled bytecode in one scratch folder (``PYTHONPYCACHEPREFIX``: nothing
is written into the "before" checkout) and the user cache in another.

    .venv/bin/python bench/first_run.py [--runs 3] [--quick] [--cases guide]

Writes bench/results/first_run.json (a run of some cases keeps the others' last figures).
Wall times on the shared machine swing with other jobs; CPU seconds (user + system of
the command's process tree) are steadier.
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
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
HGCLI = [str(Path(sys.executable).parent / "hgcli")]


BASE_ENV: dict[str, str] = {}   # the scratch bytecode and user cache folders (main())


def timed(args: list[str], env: dict[str, str] | None = None, cwd: Path | None = None,
          exe: list[str] = HGCLI) -> dict[str, float]:
    """Wall and CPU seconds (this command's process tree) of one hgcli command."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    full = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    proc = subprocess.run([*exe, *args], env={**full, **BASE_ENV, **(env or {})}, cwd=cwd,
                          capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"hgcli {' '.join(args)} failed ({proc.returncode}):\n{proc.stderr}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    said = [ln for ln in proc.stderr.splitlines() if "compiling" in ln]
    return {"wall_s": round(wall, 3), "cpu_s": round(cpu, 3),
            "load_average": round(os.getloadavg()[0], 2), "said_compiling": said,
            "stdout": proc.stdout}  # type: ignore[dict-item]


def median(runs: list[dict[str, float]], key: str) -> float:
    return round(statistics.median(r[key] for r in runs), 3)


def cold_env(tmp: Path, name: str) -> dict[str, str]:
    """An empty numba cache: what a fresh clone of the code before #13's first change
    had (its set-up compiled nothing)."""
    cache = tmp / f"cache-{name}"
    shutil.rmtree(cache, ignore_errors=True)
    return {"NUMBA_CACHE_DIR": str(cache)}


def newest_trajectory(session: Path) -> dict[str, Any]:
    """The arrays of the trajectory a guide run just wrote into ``session``."""
    import numpy as np

    path = max(session.glob("trajectory-*.npz"), key=lambda p: p.stat().st_mtime_ns)
    with np.load(path) as npz:
        return {k: npz[k] for k in npz.files}


def max_difference(a: dict[str, Any], b: dict[str, Any]) -> dict[str, float | str]:
    """The largest absolute difference per array of two trajectories."""
    import numpy as np

    out: dict[str, float | str] = {}
    for key in sorted(set(a) | set(b)):
        if key not in a or key not in b or a[key].shape != b[key].shape:
            out[key] = "shapes differ"
            continue
        diff = np.abs(a[key].astype(np.float64) - b[key].astype(np.float64))
        out[key] = float(diff.max()) if diff.size else 0.0
    return out


def guide_side_by_side(tmp: Path, drag: Path, old: list[str], runs: int
                       ) -> dict[str, object]:
    """The ee + collision guide with both sides set up, alternated; and how far apart
    their trajectories are."""
    guide = ["guide", str(drag), "--mode", "ee", "--collision", "--json"]
    warm_main = {"NUMBA_CACHE_DIR": str(tmp / "cache-main-warm")}
    timed(guide, env=warm_main, exe=old)  # compiles main's kernels (not timed)
    before_traj = newest_trajectory(drag)
    timed(guide)                          # bytecode written, stamps recorded
    after_traj = newest_trajectory(drag)
    runs_by: dict[str, list[dict[str, float]]] = {"before": [], "after": []}
    stages: dict[str, list[dict[str, float]]] = {"before": [], "after": []}
    for _ in range(runs):
        for side in ("before", "after"):
            r = timed(guide, env=warm_main, exe=old) if side == "before" else timed(guide)
            runs_by[side].append(r)
            doc = json.loads(r["stdout"])  # type: ignore[arg-type]
            hooks = {f"setup_{k}": v for k, v in doc.get("hook_setup_s", {}).items()}
            stages[side].append({**doc["timing_s"], **hooks})
    out: dict[str, object] = {}
    for side, rs in runs_by.items():
        out[side] = {"runs": [{k: r[k] for k in ("wall_s", "cpu_s", "load_average")}
                              for r in rs],
                     "median_wall_s": median(rs, "wall_s"),
                     "median_cpu_s": median(rs, "cpu_s"),
                     "median_stage_s": {k: round(statistics.median(st[k] for st in
                                                                   stages[side]), 3)
                                        for k, v in stages[side][0].items()
                                        if isinstance(v, (int, float))}}
    out["ratio_wall"] = round(out["before"]["median_wall_s"]  # type: ignore[index]
                              / out["after"]["median_wall_s"], 2)  # type: ignore[index]
    out["ratio_cpu"] = round(out["before"]["median_cpu_s"]  # type: ignore[index]
                             / out["after"]["median_cpu_s"], 2)  # type: ignore[index]
    out["trajectory_max_abs_difference"] = max_difference(before_traj, after_traj)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3, help="'after' runs per case (median)")
    ap.add_argument("--quick", action="store_true",
                    help="one 'after' run per case, no compile-time study")
    ap.add_argument("--before", type=Path, default=Path("/work/main/.venv/bin/hgcli"),
                    help="the hgcli of a checkout before this change (its own venv)")
    ap.add_argument("--before-commit", help="what --before runs, when it is not a git "
                    "checkout (default: its checkout's last commit)")
    ap.add_argument("--cases", default="demo,guide-cold,guide,compile",
                    help="comma-separated: demo, guide-cold, guide, compile")
    args = ap.parse_args()
    cases = set(args.cases.split(","))
    old = [str(args.before)]
    base = subprocess.run(["git", "-C", str(args.before.parent.parent.parent), "log",
                           "--oneline", "-1"], capture_output=True, text=True, check=False)
    runs = 1 if args.quick else args.runs
    out = ROOT / "bench" / "results" / "first_run.json"
    results: dict[str, object] = json.loads(out.read_text()) if out.is_file() else {}
    results.update({"cores": os.cpu_count(), "load_average_at_start": os.getloadavg(),
                    "runs": runs, "cases": sorted(cases),
                    "before": {"hgcli": str(args.before),
                               "commit": args.before_commit or base.stdout.strip()}})
    with tempfile.TemporaryDirectory(prefix="hgcli-bench-first-") as t:
        tmp = Path(t)
        BASE_ENV.update(PYTHONPYCACHEPREFIX=str(tmp / "pycache"),
                        XDG_CACHE_HOME=str(tmp / "xdg"))
        timed(["warmup"])  # what set-up fills: kernels and the robot cache (not timed)
        drag = tmp / "drag"
        shutil.copytree(ROOT / "sessions" / "kr5_tool_drag", drag)
        timed(["register", str(drag)])
        guide = ["guide", str(drag), "--mode", "ee", "--collision", "--json"]
        if "guide" in cases:
            g = guide_side_by_side(tmp, drag, old, runs)
            results["guide_ee_collision_set_up" + ("_quick" if args.quick else "")] = g
            b, a = g["before"], g["after"]
            print(f"guide --mode ee --collision, both set up: before "
                  f"{b['median_wall_s']:.2f} s wall ({b['median_cpu_s']:.2f} CPU s), "  # type: ignore[index]
                  f"after {a['median_wall_s']:.2f} s ({a['median_cpu_s']:.2f} CPU s); "  # type: ignore[index]
                  f"trajectories differ by at most {g['trajectory_max_abs_difference']}")
        if "demo" in cases:
            # cold demo: a fresh working folder each time (demo writes its copy there)
            work = tmp / "demo-before"
            work.mkdir()
            before = timed(["demo"], env=cold_env(tmp, "demo"), cwd=work, exe=old)
            after = []
            for i in range(runs):
                w = tmp / f"demo-after-{i}"
                w.mkdir()
                after.append(timed(["demo"], cwd=w))
            demo: dict[str, object] = {
                "before": {k: before[k] for k in ("wall_s", "cpu_s", "load_average",
                                                  "said_compiling")},
                "after": [{k: r[k] for k in ("wall_s", "cpu_s", "load_average",
                                             "said_compiling")} for r in after],
                "after_median_wall_s": median(after, "wall_s"),
                "after_median_cpu_s": median(after, "cpu_s")}
            demo["speedup_wall"] = round(before["wall_s"] / median(after, "wall_s"), 2)
            demo["speedup_cpu"] = round(before["cpu_s"] / median(after, "cpu_s"), 2)
            results["demo"] = demo
            print(f"cold demo: before {before['wall_s']:.1f} s wall ({before['cpu_s']:.1f} "
                  f"CPU s), after {demo['after_median_wall_s']:.1f} s "
                  f"({demo['after_median_cpu_s']:.1f} CPU s)")
        if "guide-cold" in cases:
            # the first ee + collision guide, "before" compiling all it needs
            before = timed(guide, env=cold_env(tmp, "guide"), exe=old)
            after = [timed(guide) for _ in range(runs)]
            inner = [json.loads(r["stdout"])["timing_s"]["guide"] for r in after]  # type: ignore[arg-type]
            g = {"before": {k: before[k] for k in ("wall_s", "cpu_s", "load_average",
                                                    "said_compiling")},
                 "after": [{k: r[k] for k in ("wall_s", "cpu_s", "load_average")}
                           for r in after],
                 "after_median_wall_s": median(after, "wall_s"),
                 "after_median_cpu_s": median(after, "cpu_s"),
                 "after_median_guide_stage_s": round(statistics.median(inner), 3)}
            g["speedup_wall"] = round(before["wall_s"] / median(after, "wall_s"), 2)
            g["speedup_cpu"] = round(before["cpu_s"] / median(after, "cpu_s"), 2)
            results["guide_ee_collision"] = g
            print(f"first guide --mode ee --collision: before {before['wall_s']:.1f} s wall "
                  f"({before['cpu_s']:.1f} CPU s), after {g['after_median_wall_s']:.1f} s "
                  f"({g['after_median_cpu_s']:.1f} CPU s)")
        if "compile" in cases and not args.quick:
            # cold compile per group, and NUMBA_OPT
            study: dict[str, object] = {}
            for opt in ("3", "0"):
                env = {"NUMBA_CACHE_DIR": str(tmp / f"opt{opt}"), "NUMBA_OPT": opt}
                w = timed(["warmup", "--json"], env=env)
                rep = json.loads(w["stdout"])  # type: ignore[arg-type]
                runs_g = [timed(guide, env=env) for _ in range(runs)]
                stage = [json.loads(r["stdout"])["timing_s"]["guide"]  # type: ignore[arg-type]
                         for r in runs_g]
                study[f"NUMBA_OPT={opt}"] = {
                    "warmup_wall_s": w["wall_s"], "warmup_cpu_s": w["cpu_s"],
                    "group_wall_s": {k: round(v, 2) for k, v in rep["seconds"].items()},
                    "guide_stage_median_s": round(statistics.median(stage), 3),
                    "guide_median_cpu_s": median(runs_g, "cpu_s")}
                print(f"NUMBA_OPT={opt}: cold warm-up {w['wall_s']:.1f} s wall "
                      f"({w['cpu_s']:.1f} CPU s), groups {study[f'NUMBA_OPT={opt}']}")
            results["compile_study"] = study
    results["load_average_at_end"] = os.getloadavg()
    out.write_text(json.dumps(results, indent=2, sort_keys=True) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
