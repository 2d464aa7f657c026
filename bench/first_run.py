"""Benchmark the first runs after set-up: cold ``hgcli demo`` and the first
``guide --mode ee --collision``, with this branch's set-up ("after": kernels compiled by
``hgcli warmup``, files verified once) and as before it ("before": the hgcli of a checkout
of main, ``--before``, with an empty numba cache as a fresh clone had), side by side in
one run.

Also the cold compile time of each kernel group (``hgcli warmup`` into an empty cache),
and whether numba's optimisation level (``NUMBA_OPT``) cuts it and what it costs the
kernels' speed. "After" uses the cache ``sh dev.sh setup`` filled; the script warms it
first (not timed) in case it is cold.

    .venv/bin/python bench/first_run.py [--runs 3] [--quick]

Writes bench/results/first_run.json. Wall times on the shared machine swing with other
jobs; CPU seconds (user + system of the command's process tree) are steadier.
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
HGCLI = [str(Path(sys.executable).parent / "hgcli")]


def timed(args: list[str], env: dict[str, str] | None = None, cwd: Path | None = None,
          exe: list[str] = HGCLI) -> dict[str, float]:
    """Wall and CPU seconds (this command's process tree) of one hgcli command."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run([*exe, *args], env={**os.environ, **(env or {})}, cwd=cwd,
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
    """An empty numba cache: what a fresh clone of the code before this change had (its
    set-up compiled nothing). No .pyc is written into the other checkout."""
    cache = tmp / f"cache-{name}"
    shutil.rmtree(cache, ignore_errors=True)
    return {"NUMBA_CACHE_DIR": str(cache), "PYTHONDONTWRITEBYTECODE": "1"}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3, help="'after' runs per case (median)")
    ap.add_argument("--quick", action="store_true",
                    help="one 'after' run per case, no compile-time study")
    ap.add_argument("--before", type=Path, default=Path("/work/main/.venv/bin/hgcli"),
                    help="the hgcli of a checkout before this change (its own venv)")
    args = ap.parse_args()
    old = [str(args.before)]
    base = subprocess.run(["git", "-C", str(args.before.parent.parent.parent), "log",
                           "--oneline", "-1"], capture_output=True, text=True, check=False)
    runs = 1 if args.quick else args.runs
    out = ROOT / "bench" / "results" / "first_run.json"
    results: dict[str, object] = {"cores": os.cpu_count(),
                                  "load_average_at_start": os.getloadavg(), "runs": runs,
                                  "before": {"hgcli": str(args.before),
                                             "commit": base.stdout.strip()}}
    timed(["warmup"])  # the cache set-up fills (not timed)
    with tempfile.TemporaryDirectory(prefix="hgcli-bench-first-") as t:
        tmp = Path(t)
        # 1. cold demo: a fresh working folder each time (demo writes its copy there)
        demo: dict[str, object] = {}
        work = tmp / "demo-before"
        work.mkdir()
        before = timed(["demo"], env=cold_env(tmp, "demo"), cwd=work, exe=old)
        after = []
        for i in range(runs):
            w = tmp / f"demo-after-{i}"
            w.mkdir()
            after.append(timed(["demo"], cwd=w))
        demo = {"before": {k: before[k] for k in ("wall_s", "cpu_s", "load_average",
                                                   "said_compiling")},
                "after": [{k: r[k] for k in ("wall_s", "cpu_s", "load_average",
                                             "said_compiling")} for r in after],
                "after_median_wall_s": median(after, "wall_s"),
                "after_median_cpu_s": median(after, "cpu_s")}
        demo["speedup_wall"] = round(before["wall_s"] / demo["after_median_wall_s"], 2)
        demo["speedup_cpu"] = round(before["cpu_s"] / demo["after_median_cpu_s"], 2)
        results["demo"] = demo
        print(f"cold demo: before {before['wall_s']:.1f} s wall ({before['cpu_s']:.1f} CPU s), "
              f"after {demo['after_median_wall_s']:.1f} s ({demo['after_median_cpu_s']:.1f} "
              f"CPU s): {demo['speedup_wall']}x wall, {demo['speedup_cpu']}x CPU")
        # 2. the first ee + collision guide on the shipped drag session (registered first)
        drag = tmp / "drag"
        shutil.copytree(ROOT / "sessions" / "kr5_tool_drag", drag)
        timed(["register", str(drag)])
        guide = ["guide", str(drag), "--mode", "ee", "--collision", "--json"]
        before = timed(guide, env=cold_env(tmp, "guide"), exe=old)
        after = [timed(guide) for _ in range(runs)]
        inner = [json.loads(r["stdout"])["timing_s"]["guide"] for r in after]  # type: ignore[arg-type]
        g = {"before": {k: before[k] for k in ("wall_s", "cpu_s", "load_average",
                                                "said_compiling")},
             "after": [{k: r[k] for k in ("wall_s", "cpu_s", "load_average")} for r in after],
             "after_median_wall_s": median(after, "wall_s"),
             "after_median_cpu_s": median(after, "cpu_s"),
             "after_median_guide_stage_s": round(statistics.median(inner), 3)}
        g["speedup_wall"] = round(before["wall_s"] / g["after_median_wall_s"], 2)
        g["speedup_cpu"] = round(before["cpu_s"] / g["after_median_cpu_s"], 2)
        results["guide_ee_collision"] = g
        print(f"first guide --mode ee --collision: before {before['wall_s']:.1f} s wall "
              f"({before['cpu_s']:.1f} CPU s), after {g['after_median_wall_s']:.1f} s "
              f"({g['after_median_cpu_s']:.1f} CPU s): {g['speedup_wall']}x wall")
        # 3. cold compile per group, and NUMBA_OPT (skipped with --quick)
        if not args.quick:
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
