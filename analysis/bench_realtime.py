"""How fast the demo simulates: simulated seconds per wall second.

The demo diagram (``close_range_monitor``: two 640×480 Kinects at 30 Hz,
two lasers, the whole monitor) is built headless (no Meshcat, no replay)
and simulated for ``duration`` seconds after ``warmup`` seconds that are
not timed (first renders, caches). RenderEngineVtk and RenderEngineGl
cannot share a process (``systems/perception/render_engine.py``), so each
renderer runs in its own child process (GL on Xvfb where DISPLAY is unset),
VTK first, then GL; the same scenario, duration and seed. Keys:

* ``realtime_factor``: simulated s / wall s of the demo as shipped (its
  ``renderer:``, gl, where GL starts; ≥ 1: faster than real time);
* ``realtime_factor_cpu``: simulated s / CPU s of the same run (the
  steadier figure on a shared machine; above the wall figure when other
  processes take the cores, below it when threads run in parallel);
* ``realtime_factor_vtk`` / ``_gl`` (and ``_cpu``): each renderer;
  ``realtime_gl_used``: 1 if the GL child rendered with GL, 0 if it fell
  back to VTK (then the ``_gl`` keys are absent).

  python -m closerange.analysis.bench_realtime [--duration 2]
"""

import argparse
import json
import os
import subprocess
import sys
import time

from closerange.analysis.benchutil import print_table

WARMUP = 0.2  # [s] simulated, untimed
DURATION = 2.0  # [s] simulated, timed
SCENARIO = "close_range_monitor"


def measure(renderer, duration=DURATION, warmup=WARMUP):
    """In this process: {"renderer" (the one in use), "wall_s", "cpu_s"}
    of ``duration`` simulated seconds of the demo with ``renderer``."""
    from pydrake.systems.analysis import Simulator

    from closerange.diagrams.scenario import load_scenario
    from closerange.systems.perception.render_engine import (
        use_render_engine,
    )

    used = use_render_engine(renderer)
    module, scenario = load_scenario(SCENARIO)
    scenario.export_bt = "none"
    built = module.build(scenario, None)
    simulator = Simulator(built.diagram)
    simulator.Initialize()
    simulator.AdvanceTo(warmup)
    w0, c0 = time.perf_counter(), time.process_time()
    simulator.AdvanceTo(warmup + duration)
    return {
        "renderer": used,
        "wall_s": time.perf_counter() - w0,
        "cpu_s": time.process_time() - c0,
    }


def measure_in_child(renderer, duration):
    """:func:`measure` in a fresh process (its last stdout line, JSON)."""
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "closerange.analysis.bench_realtime",
            "--child",
            renderer,
            "--duration",
            str(duration),
        ],
        capture_output=True,
        text=True,
        env=dict(os.environ),
    )
    if done.returncode != 0:
        raise RuntimeError(
            f"bench_realtime child ({renderer}) failed: "
            + (done.stderr.strip().splitlines() or ["no output"])[-1]
        )
    return json.loads(done.stdout.strip().splitlines()[-1])


def run(duration=DURATION):
    from closerange.diagrams.scenario import load_scenario

    shipped = load_scenario(SCENARIO)[1].renderer
    runs = {kind: measure_in_child(kind, duration) for kind in ("vtk", "gl")}
    result = {}
    for kind, figures in runs.items():
        if figures["renderer"] != kind:
            continue  # GL fell back to VTK: no GL figure
        result[f"realtime_factor_{kind}"] = duration / figures["wall_s"]
        result[f"realtime_factor_{kind}_cpu"] = duration / figures["cpu_s"]
    result["realtime_gl_used"] = float(runs["gl"]["renderer"] == "gl")
    demo = runs[shipped] if runs[shipped]["renderer"] == shipped else None
    demo = demo or runs["vtk"]
    result.update(
        {
            "realtime_factor": duration / demo["wall_s"],
            "realtime_factor_cpu": duration / demo["cpu_s"],
            "realtime_wall_s": demo["wall_s"],
            "realtime_simulated_s": duration,
        }
    )
    print_table(
        f"{SCENARIO} headless, {duration:g} s simulated, one child process "
        f"per renderer (the demo's: {demo['renderer']})",
        list(result.items()),
        columns=("key", "value"),
    )
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--duration", type=float, default=DURATION)
    parser.add_argument("--child", choices=("vtk", "gl"), default=None)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(measure(args.child, args.duration)))
    else:
        run(args.duration)
