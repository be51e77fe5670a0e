"""Cold start in ``make bench``: the first ``closerange run`` of the demo on
an empty numba cache, with and without ``closerange warmup`` (which the
install step runs), and a warm run; each in its own process with its own
empty ``NUMBA_CACHE_DIR`` (``analysis/cold_start.py``, which also writes
the README's block). Keys [s]: ``first_run_no_warmup_s``, ``warmup_s``,
``first_run_after_warmup_s`` (the goal: ≤ 10 s), ``warm_run_s``, and the
machine's ``load_average`` / ``cores`` while it ran. Takes a few minutes
(the warm-up compiles every diagram's kernels).

  python -m closerange.analysis.bench_cold_start
"""

from closerange.analysis.benchutil import print_table
from closerange.analysis.cold_start import measure


def run():
    figures = measure()
    print_table(
        "cold start, closerange run close_range_monitor --duration 0.5 "
        "(each on an empty numba cache) [s]",
        list(figures.items()),
        columns=("key", "value"),
    )
    return figures


if __name__ == "__main__":
    run()
