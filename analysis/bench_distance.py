"""ObstacleDistance kernel timing on the monitor demo's own trees (issue 5).

Captures ≥ 20 consecutive fused obstacle trees of the ``close_range_monitor``
demo scene (the frames ``closerange.analysis.bench_monitor`` times, t = 2.8 s
on, the
person reaching towards the arm) at leaf sizes 0.09 m and 0.05 m, with the
robot geometry poses of each frame, then times ``ObstacleDistance.compute``
on them: the default kernel (``distance*_ms``) against the previous one,
kept as the reference (``distance_reference*_ms``, bounding-sphere pruning
+ GJK for every candidate), interleaved in the same process so that both
see the same machine load. Wall and process-CPU medians over the frames.

  python -m closerange.analysis.bench_distance [--frames 20]
"""

import argparse
import statistics
import time

import numpy as np

from closerange.analysis.benchutil import print_table

N_FRAMES = 20
LEAF_SIZES = (0.09, 0.05)


def capture(n_frames=N_FRAMES, leaf_sizes=LEAF_SIZES):
    """(ObstacleDistance system, [{leaf size: tree}], [X_WG list]) of
    ``n_frames`` consecutive monitor frames."""
    from pydrake.systems.analysis import Simulator

    from closerange.analysis.bench_monitor import START_TIME, _build
    from closerange.systems.mapping.obstacle_octree import close_range_mask

    scenario, built, fusers = _build(leaf_sizes)
    diagram = built.diagram
    sys_ = {s.get_name(): s for s in diagram.GetSystems()}
    reach = sys_["reachability"]
    fuser_demo = sys_["octree_fuser"]
    distance = sys_["obstacle_distance"]
    names_all = [c.name for c in scenario.cameras] + [
        s.name for s in scenario.lasers
    ]
    simulator = Simulator(diagram)
    root = simulator.get_mutable_context()
    root.SetTime(START_TIME)
    simulator.Initialize()
    period = scenario.octree.update_period
    views = {h: [None] * len(fusers[h].config.sensors) for h in leaf_sizes}
    trees, poses = [], []
    for k in range(n_frames):
        simulator.AdvanceTo(START_TIME + (k + 0.5) * period)
        f_ctx = fuser_demo.GetMyContextFromRoot(root)
        X_WB = fuser_demo.GetInputPort("X_WB").Eval(f_ctx)
        X_BW = X_WB.inverse()
        rays = {
            n: fuser_demo.GetInputPort(f"rays_{n}").Eval(f_ctx)
            for n in names_all
        }
        X_WS = {
            n: fuser_demo.GetInputPort(f"X_WS_{n}").Eval(f_ctx)
            for n in names_all
        }
        r_ctx = reach.GetMyContextFromRoot(root)
        grid = reach.sweep_model.compute(
            reach._plant_context_entry.Eval(r_ctx), time=root.get_time()
        )
        frame_trees = {}
        for h in leaf_sizes:
            fuser = fusers[h]
            names = [s.name for s in fuser.config.sensors]
            flags = np.zeros((len(names), fuser.grid.n_leaves), np.uint8)
            for i, n in enumerate(names):
                flags[i], views[h][i] = fuser.sensor_flags(
                    i, rays[n], X_BW.multiply(X_WS[n]), views[h][i]
                )
            C, missing = close_range_mask(grid, fuser.grid, X_WB)
            frame_trees[h] = fuser.fuse(
                flags,
                np.zeros(len(names), np.int64),
                C,
                missing,
                X_WB,
                root.get_time(),
            )
        d_ctx = distance.GetMyContextFromRoot(root)
        query = distance.GetInputPort("query_object").Eval(d_ctx)
        trees.append(frame_trees)
        poses.append([query.GetPoseInWorld(g) for g in distance._ids])
    return distance, trees, poses


def _interleaved(fns, frames, rounds=2):
    """{name: (wall median, CPU median)} [s], each fn timed once per frame,
    the functions alternating in blocks of frames."""
    samples = {name: ([], []) for name in fns}
    for name, fn in fns.items():  # warm-up (JIT, caches)
        fn(frames[0])
    block = max(1, len(frames) // rounds)
    for r in range(rounds):
        for name, fn in fns.items():
            wall, cpu = samples[name]
            for frame in frames[r * block : (r + 1) * block]:
                w0, c0 = time.perf_counter(), time.process_time()
                fn(frame)
                cpu.append(time.process_time() - c0)
                wall.append(time.perf_counter() - w0)
    return {
        name: (statistics.median(w), statistics.median(c))
        for name, (w, c) in samples.items()
    }


def run(n_frames=N_FRAMES):
    distance, trees, poses = capture(n_frames)
    results = {}
    rows = []
    for h in LEAF_SIZES:
        suffix = "" if h == 0.09 else "_5cm"
        frames = [(t[h], X) for t, X in zip(trees, poses)]
        timed = _interleaved(
            {
                "fast": lambda f: distance.compute(f[0], f[1]),
                "reference": lambda f: distance.compute(
                    f[0], f[1], reference=True
                ),
            },
            frames,
        )
        n_leaves = statistics.median(
            len(t.obstacle_indices()) for t, _ in frames
        )
        for name, key in (
            ("fast", f"distance{suffix}_ms"),
            ("reference", f"distance_reference{suffix}_ms"),
        ):
            wall, cpu = timed[name]
            results[key] = 1e3 * wall
            results[key.replace("_ms", "_cpu_ms")] = 1e3 * cpu
        results[f"obstacle_leaves{suffix}"] = float(n_leaves)
        base = results[f"distance_reference{suffix}_ms"]
        base_cpu = results[f"distance_reference{suffix}_cpu_ms"]
        for key in (f"distance{suffix}_ms", f"distance_reference{suffix}_ms"):
            cpu_key = key.replace("_ms", "_cpu_ms")
            rows.append(
                (
                    f"{key} ({h} m, {n_leaves:.0f} leaves)",
                    results[key],
                    results[cpu_key],
                    base,
                    results[cpu_key] / base_cpu,
                )
            )
    results["frames"] = float(n_frames)
    print_table(
        f"ObstacleDistance.compute on {n_frames} monitor frames "
        f"[ms]; baseline: the previous kernel (reference=True), "
        f"ratio = CPU / baseline CPU",
        rows,
        columns=(
            "metric",
            "wall median",
            "CPU median",
            "baseline wall",
            "CPU ratio",
        ),
    )
    return results


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=N_FRAMES)
    run(parser.parse_args().frames)
