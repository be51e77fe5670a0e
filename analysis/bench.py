"""Runs every benchmark module ``analysis/bench_*.py`` and writes a JSON file.

Each module defines ``run() -> dict[str, float]`` (medians; the key's suffix
gives the unit, ``_ms`` or ``_us``) and prints its own table. The file also
says when, at which commit and under which load the numbers were taken:
the timing tables in docs/ (``analysis/timing_tables.py``) quote it.

  python -m closerange.analysis.bench [--out out/bench.json] [--only NAME ...]
"""

import argparse
import datetime
import importlib
import json
import os
import platform
import sys
import time
from pathlib import Path

from closerange.analysis.evidence import git_commit

ANALYSIS_DIR = Path(__file__).resolve().parent


def benchmark_modules():
    return sorted(p.stem for p in ANALYSIS_DIR.glob("bench_*.py"))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", default="out/bench.json")
    parser.add_argument(
        "--only",
        nargs="*",
        default=None,
        help="module names (bench_xyz) to run",
    )
    args = parser.parse_args(argv)
    names = args.only or benchmark_modules()
    out = Path(args.out)
    # --only refreshes those modules and keeps the others' results.
    previous = (
        json.loads(out.read_text()) if args.only and out.exists() else {}
    )
    results = previous.get("results", {})
    runs = previous.get("runs", {})
    for name in names:
        module = importlib.import_module(f"closerange.analysis.{name}")
        load_before = os.getloadavg()[0]
        started = datetime.datetime.now(datetime.UTC)
        start = time.perf_counter()
        results[name] = module.run()
        seconds = time.perf_counter() - start
        # When, at which commit and how shared the machine was (1-minute
        # load average before and after) while these numbers were taken.
        runs[name] = {
            "started_utc": started.strftime("%Y-%m-%d %H:%M"),
            "commit": git_commit(),
            "load_average": [
                round(load_before, 2),
                round(os.getloadavg()[0], 2),
            ],
            "seconds": round(seconds, 1),
        }
        print(f"[{name}: {seconds:.1f} s]", flush=True)
    report = {
        "machine": {
            "python": sys.version.split()[0],
            "platform": platform.platform(),
            "processor": platform.processor(),
            "cpus": os.cpu_count(),
        },
        "runs": runs,
        "results": results,
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2))
    print(f"\nwrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
