"""Runs every benchmark module ``analysis/bench_*.py`` and writes a JSON file.

Each module defines ``run() -> dict[str, float]`` (medians; the key's suffix
gives the unit, ``_ms`` or ``_us``) and prints its own table.

  python -m closerange.analysis.bench [--out out/bench.json] [--only NAME ...]
"""

import argparse
import importlib
import json
import platform
import sys
import time
from pathlib import Path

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
    results = {}
    for name in names:
        module = importlib.import_module(f"closerange.analysis.{name}")
        start = time.perf_counter()
        results[name] = module.run()
        print(f"[{name}: {time.perf_counter() - start:.1f} s]", flush=True)
    report = {
        "machine": {
            "python": sys.version.split()[0],
            "platform": platform.platform(),
            "processor": platform.processor(),
        },
        "results": results,
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2))
    print(f"\nwrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
