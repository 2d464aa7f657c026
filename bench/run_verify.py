"""Benchmark ``hgcli run`` on the 10-minute two-hand session (big mesh): the session's
files checked and loaded once for all stages ("after") against every stage checking and
loading them again ("before"), side by side in one run.

1. Counted, in one process (``run_one`` with the stages in this process): SHA-256
   hashes of files, bytes hashed, files trusted by their stamp, session loads. "before"
   is the same code with ``HGCLI_VERIFY=full`` (every check hashes, nothing is kept).
2. Timed, as processes: ``hgcli run SESSION --out DIR --json`` of this branch and of a
   checkout of main (``--before``), alternated, ``--runs`` each.

    .venv/bin/python bench/run_verify.py [--minutes 10] [--runs 2]

Writes bench/results/run_verify.json. The machine is shared: medians and ratios.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
HGCLI = str(Path(sys.executable).parent / "hgcli")

COUNTED = """
import json, sys, time
from hgcli.batch import RunConfig, RunOptions, run_one
from hgcli.session import store, verify
loads = [0]
real = store.load_mesh
def counting(path):
    loads[0] += 1
    return real(path)
store.load_mesh = counting
t = time.perf_counter()
rep = run_one(sys.argv[1], RunOptions(None, RunConfig(), sys.argv[2], workers=1))
print(json.dumps({"seconds": time.perf_counter() - t, "ok": rep["ok"],
                  "stages": {k: round(v["seconds"], 2) for k, v in rep["stages"].items()},
                  "session_loads": loads[0], **verify.verification_counts()}))
"""


def counted(session: Path, out: Path, full: bool) -> dict[str, object]:
    env = {**os.environ, **({"HGCLI_VERIFY": "full"} if full else {})}
    proc = subprocess.run([sys.executable, "-c", COUNTED, str(session), str(out)],
                          capture_output=True, text=True, env=env, check=True)
    result: dict[str, object] = json.loads(proc.stdout.splitlines()[-1])
    return result


def timed_run(exe: str, session: Path, out: Path) -> dict[str, float]:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run([exe, "run", str(session), "--out", str(out), "--json"],
                          capture_output=True, text=True, check=False,
                          env={**os.environ, "PYTHONDONTWRITEBYTECODE": "1"})
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    report = json.loads(proc.stdout)
    stages = report["sessions"][0]["stages"]
    return {"wall_s": round(wall, 2), "cpu_s": round((after.ru_utime - before.ru_utime)
                                                     + (after.ru_stime - before.ru_stime), 2),
            "exit_code": proc.returncode,
            "stages_s": {k: round(v["seconds"], 2) for k, v in stages.items()}}  # type: ignore[dict-item]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--runs", type=int, default=2)
    ap.add_argument("--session", type=Path, help="use this session instead of simulating")
    ap.add_argument("--before", type=Path, default=Path("/work/main/.venv/bin/hgcli"))
    args = ap.parse_args()
    results: dict[str, object] = {"load_average_at_start": os.getloadavg(),
                                  "minutes": args.minutes, "before": str(args.before)}
    with tempfile.TemporaryDirectory(prefix="hgcli-bench-run-") as t:
        tmp = Path(t)
        session = args.session or tmp / "long"
        if args.session is None:
            subprocess.run([HGCLI, "simulate", str(session), "--scenario", "two-hands",
                            "--duration-s", str(args.minutes * 60), "--density", "big"],
                           check=True, stdout=subprocess.DEVNULL)
        c_after = counted(session, tmp / "count_after", full=False)
        c_before = counted(session, tmp / "count_before", full=True)
        results["counted"] = {"after": c_after, "before": c_before}
        print(f"in one process: after {c_after['hashed']} files hashed "
              f"({int(c_after['hashed_bytes']) / 1e6:.0f} MB), {c_after['trusted']} trusted, "  # type: ignore[call-overload]
              f"{c_after['session_loads']} session loads, {c_after['seconds']:.1f} s; before "
              f"{c_before['hashed']} hashed ({int(c_before['hashed_bytes']) / 1e6:.0f} MB), "  # type: ignore[call-overload]
              f"{c_before['session_loads']} loads, {c_before['seconds']:.1f} s")
        runs: dict[str, list[dict[str, float]]] = {"after": [], "before": []}
        for i in range(args.runs):
            runs["after"].append(timed_run(HGCLI, session, tmp / f"after{i}"))
            runs["before"].append(timed_run(str(args.before), session, tmp / f"before{i}"))
        summary: dict[str, object] = {}
        for name, rs in runs.items():
            summary[name] = {"wall_median_s": round(statistics.median(r["wall_s"] for r in rs), 2),
                             "cpu_median_s": round(statistics.median(r["cpu_s"] for r in rs), 2),
                             "runs": rs}
        a, b = summary["after"], summary["before"]
        saved = b["wall_median_s"] - a["wall_median_s"]  # type: ignore[index,operator]
        results["process"] = summary
        results["saved_wall_s"] = round(saved, 2)
        results["saved_cpu_s"] = round(b["cpu_median_s"] - a["cpu_median_s"], 2)  # type: ignore[index,operator]
        print(f"hgcli run as a process: after {a['wall_median_s']} s wall "  # type: ignore[index]
              f"({a['cpu_median_s']} CPU s), before {b['wall_median_s']} s "  # type: ignore[index]
              f"({b['cpu_median_s']} CPU s): saved {saved:.1f} s wall, "  # type: ignore[index]
              f"{results['saved_cpu_s']} CPU s")
    results["load_average_at_end"] = os.getloadavg()
    out = ROOT / "bench" / "results" / "run_verify.json"
    out.write_text(json.dumps(results, indent=2, sort_keys=True) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
