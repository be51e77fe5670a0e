"""``closerange warmup``: compile the numba kernels once, ahead of the first
run.

The kernels are ``@njit(cache=True)``: numba compiles each on its first
call, for the argument types it meets, and caches the machine code (in
``__pycache__`` next to the sources, or in ``NUMBA_CACHE_DIR``). Without a
cache the first ``closerange run close_range_monitor`` spends most of its
time compiling. The warm-up runs each diagram of the shipped scenarios for
a few fused frames (the kernels meet the same types as in a real run) and
says what it is doing and how long it took; ``make`` runs it once at install.
A first run that finds no cached kernel says it is compiling.
"""

import contextlib
import tempfile
import time
from pathlib import Path

#: Simulated time of each warm-up run [s]: a few frames of every sensor and
#: fusion (the demo's periods are 1/30 s and shorter).
WARMUP_DURATION = 0.15
#: Diagrams warmed first: the README's demo.
FIRST = ("close_range_monitor",)
#: Diagrams not run: the calibration needs its whole pose sequence, and
#: its kernels (camera, self-filter) are the monitor's.
SKIP = ("arm_calibration",)


def kernel_cache_is_empty():
    """True when numba has no cached kernel of closerange at all (a fresh
    install, or a new ``NUMBA_CACHE_DIR``)."""
    from numba.core import config

    if config.CACHE_DIR:
        roots = [Path(config.CACHE_DIR)]
    else:
        import closerange.systems

        roots = [Path(p) for p in closerange.systems.__path__]
    return not any(
        next(root.rglob("*.nbi"), None) for root in roots if root.exists()
    )


class CompileTime:
    """Seconds numba spent compiling (not loading from its cache)."""

    seconds = 0.0


@contextlib.contextmanager
def numba_compile_time():
    """Measures numba's compile time inside the block (its top-level
    ``numba:compile`` events; nested compiles count once)."""
    from numba.core import event

    measured = CompileTime()

    def add(seconds):
        measured.seconds += seconds

    with event.install_timer("numba:compile", add):
        yield measured


def warmup_scenarios():
    """One shipped scenario per diagram module (the first by name), the
    demo's first."""
    from closerange.diagrams.scenario import (
        resolve_scenario_path,
        scenario_chain,
        scenario_names,
    )

    chosen = {}
    for name in scenario_names():
        chain = scenario_chain(resolve_scenario_path(name))
        diagram = next(
            (raw["diagram"] for _, raw in reversed(chain) if "diagram" in raw),
            None,
        )
        if diagram is not None and diagram not in SKIP:
            chosen.setdefault(diagram, name)
    order = [d for d in FIRST if d in chosen]
    order += sorted(d for d in chosen if d not in FIRST)
    return [chosen[d] for d in order]


def warm_up(verbose=True, names=None):
    """Runs each of ``names`` (default :func:`warmup_scenarios`) for
    WARMUP_DURATION without plots. Returns {name: (wall time, compile
    time) [s]}; a scenario that fails is reported and left out."""
    from closerange.diagrams.runner import make_meshcat, run_scenario
    from closerange.diagrams.scenario import load_scenario

    names = list(names or warmup_scenarios())
    say = print if verbose else (lambda *a, **k: None)
    say(
        f"closerange warmup: compiling the numba kernels of {len(names)} "
        "diagrams (once; cached for later runs)",
        flush=True,
    )
    meshcat = make_meshcat()
    times = {}
    start_all = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="closerange_warmup_") as tmp:
        for name in names:
            start = time.perf_counter()
            try:
                _, scenario = load_scenario(name)
                with numba_compile_time() as compiled:
                    run_scenario(
                        name,
                        Path(tmp) / name,
                        duration=min(scenario.duration, WARMUP_DURATION),
                        meshcat=meshcat,
                        progress=False,
                        plots=False,
                    )
            except Exception as error:  # a warm-up never blocks set-up
                first_line = (str(error).splitlines() or [""])[0]
                say(
                    f"  {name}: skipped ({type(error).__name__}: "
                    f"{first_line[:120]})"
                )
                continue
            wall = time.perf_counter() - start
            times[name] = (wall, compiled.seconds)
            say(
                f"  {name}: {wall:.1f} s ({compiled.seconds:.1f} s compiling)",
                flush=True,
            )
    total = time.perf_counter() - start_all
    say(f"closerange warmup: done in {total:.0f} s", flush=True)
    return times


def first_run_notice():
    """The line a run prints when no kernel is cached yet (or None)."""
    if not kernel_cache_is_empty():
        return None
    return (
        "closerange: no compiled kernels cached yet: numba compiles them "
        "during this run (`closerange warmup` does it ahead of time)"
    )
