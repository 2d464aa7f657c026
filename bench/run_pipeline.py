"""Benchmark ``hgcli run``: one long session end to end, and a batch with --jobs 1 vs 2.

1. A 10-minute two-hand session with the big mesh (``hgcli simulate --scenario two-hands
   --duration-s 600 --density big``): ``hgcli run`` with every stage, replay and all three
   exports; wall time and the peak memory of the whole process tree (sampled every 50 ms).
2. A batch of short sessions (``--sessions``, default 20): ``hgcli run --jobs 1`` and
   ``--jobs 2``; wall time, speed-up and CPU utilisation (user + system CPU of every
   process of the run over wall time x cores).

Sessions are simulated first (not timed) into a scratch folder. Usage::

    .venv/bin/python bench/run_pipeline.py [--sessions 20] [--minutes 10] [--skip-long]

Writes bench/results/run_pipeline.json.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import psutil

ROOT = Path(__file__).resolve().parent.parent
HGCLI = [sys.executable, "-m", "hgcli"]


def simulate(out: Path, *args: str) -> None:
    subprocess.run([*HGCLI, "simulate", str(out), *args], check=True,
                   stdout=subprocess.DEVNULL)


def timed_run(args: list[str]) -> dict[str, float | int | dict[str, object]]:
    """Run ``hgcli run ARGS --json``; wall, CPU of all descendants, peak tree memory."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.Popen([*HGCLI, "run", *args, "--json"], stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL)
    peak = [0]

    def sample() -> None:
        root = psutil.Process(proc.pid)
        while proc.poll() is None:
            try:
                tree = [root, *root.children(recursive=True)]
                peak[0] = max(peak[0], sum(p.memory_info().rss for p in tree))
            except psutil.Error:
                pass
            time.sleep(0.05)

    watcher = threading.Thread(target=sample, daemon=True)
    watcher.start()
    out, _ = proc.communicate()
    wall = time.perf_counter() - t0
    watcher.join()
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    report = json.loads(out)
    return {"wall_s": wall, "cpu_s": cpu, "cpu_utilisation": cpu / (wall * (os.cpu_count() or 1)),
            "cores_busy": cpu / wall, "load_average": os.getloadavg()[0],
            "peak_tree_rss_mb": peak[0] / 1e6, "exit_code": proc.returncode, "report": report}


def stage_seconds(report: dict[str, object]) -> dict[str, float]:
    sessions = report["sessions"]  # type: ignore[index]
    s = sessions[0]  # type: ignore[index]
    return {k: round(v["seconds"], 2) for k, v in s["stages"].items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sessions", type=int, default=20)
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--skip-long", action="store_true")
    ap.add_argument("--skip-batch", action="store_true")
    args = ap.parse_args()
    out = ROOT / "bench" / "results" / "run_pipeline.json"
    # a partial run (--skip-long / --skip-batch) keeps the other part's last numbers
    results: dict[str, object] = json.loads(out.read_text()) if out.exists() else {}
    results.update({"cores": os.cpu_count(), "load_average_at_start": os.getloadavg()})
    with tempfile.TemporaryDirectory(prefix="hgcli-bench-") as tmp:
        work = Path(tmp)
        if not args.skip_long:
            long = work / "long"
            t = time.perf_counter()
            simulate(long, "--scenario", "two-hands", "--duration-s",
                     str(args.minutes * 60), "--density", "big")
            sim_s = time.perf_counter() - t
            r = timed_run([str(long), "--out", str(work / "long_out")])
            sess = r["report"]["sessions"][0]  # type: ignore[index]
            export = sess["stages"].get("export", {}).get("result", {})
            results["long"] = {
                "minutes": args.minutes, "simulate_s": sim_s, "wall_s": r["wall_s"],
                "cpu_s": r["cpu_s"], "peak_tree_rss_mb": r["peak_tree_rss_mb"],
                "load_average": r["load_average"],
                "exit_code": r["exit_code"], "stages_s": stage_seconds(r["report"]),  # type: ignore[arg-type]
                "gates": sess["gates"],
                "outputs": [{k: o[k] for k in ("format", "bytes", "seconds")}
                            for o in export.get("outputs", [])],
                "messages": sum(t["count"] for t in export["outputs"][0]["topics"].values())
                if export.get("outputs") else 0,
            }
            print(f"long session ({args.minutes:g} min, big mesh): {r['wall_s']:.1f} s wall, "
                  f"{r['cpu_s']:.1f} CPU s, peak {r['peak_tree_rss_mb']:.0f} MB, exit "
                  f"{r['exit_code']}, load average {r['load_average']:.1f}")
            print("  stages:", stage_seconds(r["report"]))  # type: ignore[arg-type]
        if not args.skip_batch:
            short = []
            for i in range(args.sessions):
                d = work / f"short_{i:02d}"
                simulate(d, "--seed-rng", str(i))
                short.append(str(d))
            runs = {}
            for jobs in (1, 2):
                r = timed_run([*short, "--jobs", str(jobs), "--out", str(work / f"j{jobs}")])
                rep = r["report"]
                runs[jobs] = {"wall_s": r["wall_s"], "cpu_s": r["cpu_s"],
                              "cpu_utilisation": r["cpu_utilisation"],
                              "cores_busy": r["cores_busy"],
                              "load_average": r["load_average"],
                              "peak_tree_rss_mb": r["peak_tree_rss_mb"],
                              "passed": rep["passed"], "failed": rep["failed"]}  # type: ignore[index]
                print(f"batch of {args.sessions}, --jobs {jobs}: {r['wall_s']:.1f} s wall, "
                      f"{r['cpu_s']:.1f} CPU s ({r['cores_busy']:.2f} cores busy, "
                      f"{100 * r['cpu_utilisation']:.0f} % of {os.cpu_count()}), "
                      f"{rep['passed']} passed, load average "  # type: ignore[index]
                      f"{r['load_average']:.1f}")
            results["batch"] = {"sessions": args.sessions, "runs": runs,
                                "speedup_jobs2": runs[1]["wall_s"] / runs[2]["wall_s"]}
            print(f"speed-up --jobs 2 vs 1: {runs[1]['wall_s'] / runs[2]['wall_s']:.2f}x")
    results["load_average_at_end"] = os.getloadavg()
    out.write_text(json.dumps(results, indent=2, sort_keys=True) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
