"""Timing of the close-range monitor cycle, in the form of seed §3.3's list.

The seed (2.8 GHz i7, 2013): reachability grid 120 ms, URDF filter 40 ms,
occupied/occluded nodes of one Kinect 35 ms, of one laser 7 ms, nodes
occluded by the robot 25 ms, fusion 7 ms (≈ 250 ms for 2 Kinects + 2
lasers). Here: ≥ 20 consecutive camera frames of the demo scene
(``close_range_monitor``, while the person reaches towards the arm), each
step timed once per frame on that frame's data, medians over the frames;
scene rendering (the cameras' own images) excluded, the self-filter's
virtual robot render included (``selffilter_ms`` the first camera's,
``selffilter_cameras_ms`` both cameras'). Leaf sizes 0.09 m (keys without
suffix) and 0.05 m (keys ``*_5cm_ms``); the reachability grid stays at its
0.09 m.

``sensor_sets*_ms``: the four sensors' sets of one frame, one after
another, against ``sensor_sets_2threads*_ms``, one sensor per thread
(``sensor_threads: 2``), on the same frames and views (``_cpu_ms``: process
CPU of both threads).

Baseline in the same process: ``octomap-python``'s ``insertPointCloud`` of
the same Kinect cloud (world frame, same leaf size and max range) into an
empty OcTree (``octomap_insert_ms``), against ``kinect_sets_ms`` (our whole
per-camera ray work).

The camera keys time the default tiled path (``ray_tile_px: 0``, auto);
``*_exact_ms`` time the exact per-ray path (``ray_tile_px: 1``, the
tightest sets) and ``kinect_sets_<variant>*`` the tighter tile options of
``VARIANTS`` (``ray_tile_levels: 3``, ``ray_tile_tight``), all on the same
frames; ``*_cpu_ms`` are process CPU times (the
machine is shared: wall times are noisy). Per frame and camera the tiled
sets are compared with the exact ones: ``tile_unsafe_*`` (leaves the exact
path keeps occluded / robot-hidden / invalid that the tiles free: must be
0; worst frame), ``tile_extra_*`` (the cautious surplus, median) and
``tile_nonadjacent_*`` (surplus leaves not touching an exact-set leaf,
worst frame); ``Ot_*`` and ``coverage*`` compare the fused O(t) and the
coverage on the same C(t).

The whole cycle as it runs (``cycle_ms``, ``cycle_p99_ms``, per stage
``cycle_<stage>_ms``; ``_5cm`` at 0.05 m) comes from
:mod:`closerange.analysis.monitor_cycle`: timers on every monitor
callback of the running demo diagram, one fusion period per cycle.

  python -m closerange.analysis.bench_monitor [--frames 20]
"""

import argparse
import dataclasses
import statistics
import time

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator
from pydrake.systems.sensors import ImageDepth32F
from scipy.ndimage import binary_dilation

from closerange.analysis import monitor_cycle
from closerange.analysis.benchutil import print_table
from closerange.systems.mapping import free_space_expiry
from closerange.systems.mapping._voxel_raycast import (
    FLAG_INVALID,
    FLAG_OCCLUDED,
    FLAG_ROBOT,
)
from closerange.systems.mapping.obstacle_octree import ObstacleOctreeFuser
from closerange.systems.perception.classified_rays import (
    INVALID,
    OBSTACLE,
    ROBOT,
    ClassifiedRays,
)

START_TIME = 2.8  # [s] the person is beside the robot, reaching
N_FRAMES = 20
# Non-default tile options timed against the exact path too.
VARIANTS = {
    "levels3": {"ray_tile_levels": 3},
    "tight": {"ray_tile_tight": True},
    "levels3_tight": {"ray_tile_levels": 3, "ray_tile_tight": True},
}


def _timed(fn):
    start = time.perf_counter()
    result = fn()
    return result, (time.perf_counter() - start) * 1e3


def _timed_cpu(fn):
    """(result, wall ms, process CPU ms) of one call."""
    w0, c0 = time.perf_counter(), time.process_time()
    result = fn()
    return (
        result,
        (time.perf_counter() - w0) * 1e3,
        (time.process_time() - c0) * 1e3,
    )


def _only(rays, keep_class):
    """The rays with every valid ray not of ``keep_class`` pushed beyond
    the box (its in-box part becomes free: it costs one comparison, as a
    point outside the box does), so one class's work is timed alone."""
    ranges = rays.ranges.copy()
    other = (rays.classes != INVALID) & (rays.classes != keep_class)
    ranges[other] = 1e9
    classes = rays.classes.copy()
    if keep_class == ROBOT:
        classes[classes == INVALID] = OBSTACLE  # invalid work belongs to
        ranges[rays.classes == INVALID] = 1e9  # the obstacle step
    return ClassifiedRays(
        rays.directions_S,
        ranges,
        classes,
        rays.min_range,
        rays.max_range,
        rays.time,
        rays.sensor_name,
        rays.image_shape,
    )


def _build(leaf_sizes):
    from closerange.diagrams.runner import make_meshcat
    from closerange.diagrams.scenario import load_scenario

    module, scenario = load_scenario("close_range_monitor")
    scenario.export_bt = "none"
    built = module.build(scenario, make_meshcat())
    fusers = {}
    for h in leaf_sizes:
        config = dataclasses.replace(
            scenario.octree, leaf_size=h, ray_threads=1
        )
        fusers[h] = ObstacleOctreeFuser(config)
        fusers[(h, "threads")] = ObstacleOctreeFuser(
            dataclasses.replace(config, ray_threads=2)
        )
        # Every sensor's sets at once, one sensor per thread.
        fusers[(h, "sensor_threads")] = ObstacleOctreeFuser(
            dataclasses.replace(config, sensor_threads=2)
        )
        # The exact per-ray path (ray_tile_px: 1).
        fusers[(h, "exact")] = ObstacleOctreeFuser(
            dataclasses.replace(config, ray_tile_px=1)
        )
        # Tighter (slower) tile options: narrower boundary layer.
        for name, kw in VARIANTS.items():
            fusers[(h, name)] = ObstacleOctreeFuser(
                dataclasses.replace(config, **kw)
            )
    return scenario, built, fusers


def run(n_frames=N_FRAMES):
    import octomap

    leaf_sizes = (0.09, 0.05)
    scenario, built, fusers = _build(leaf_sizes)
    diagram = built.diagram
    sys_ = {s.get_name(): s for s in diagram.GetSystems()}
    reach = sys_["reachability"]
    fuser_demo = sys_["octree_fuser"]
    distance = sys_["obstacle_distance"]
    cameras = [c.name for c in scenario.cameras]
    lasers = [s.name for s in scenario.lasers]
    filters = {c: sys_[f"self_filter_{c}"] for c in cameras}
    simulator = Simulator(diagram)
    root = simulator.get_mutable_context()
    root.SetTime(START_TIME)
    simulator.Initialize()
    period = scenario.octree.update_period
    views = {key: [None] * len(f.config.sensors) for key, f in fusers.items()}
    samples = {}

    def add(key, value):
        samples.setdefault(key, []).append(value)

    for k in range(n_frames + 1):  # frame 0 warms caches and JIT
        simulator.AdvanceTo(START_TIME + (k + 0.5) * period)
        f_ctx = fuser_demo.GetMyContextFromRoot(root)
        X_WB = fuser_demo.GetInputPort("X_WB").Eval(f_ctx)
        X_BW = X_WB.inverse()
        rays = {
            n: fuser_demo.GetInputPort(f"rays_{n}").Eval(f_ctx)
            for n in cameras + lasers
        }
        X_WS = {
            n: fuser_demo.GetInputPort(f"X_WS_{n}").Eval(f_ctx)
            for n in cameras + lasers
        }
        # Reachability grid (the close range C(t)).
        r_ctx = reach.GetMyContextFromRoot(root)
        plant_context = reach._plant_context_entry.Eval(r_ctx)
        grid, t_reach = _timed(
            lambda: reach.sweep_model.compute(
                plant_context, time=root.get_time()
            )
        )
        # Self-filter: virtual robot render(s) + classification.
        t_filter = {}
        for c in cameras:
            classifier = filters[c].GetSubsystemByName(
                f"self_filter_classifier_{c}"
            )
            c_ctx = classifier.GetMyContextFromRoot(root)
            w, h_px = (
                classifier._camera_config.width,
                classifier._camera_config.height,
            )
            value = AbstractValue.Make(ImageDepth32F(w, h_px))
            t = _timed(lambda: classifier._CalcVirtual(c_ctx, value))[1]
            holder = classifier._class_cache.Eval(c_ctx)
            t += _timed(
                lambda: classifier._CalcClassified(
                    c_ctx, AbstractValue.Make(holder)
                )
            )[1]
            t_filter[c] = t
        add("reachability_ms", t_reach)
        add("selffilter_ms", t_filter[cameras[0]])
        # Every camera's: kinect_right sees the arm close up, so its cast
        # of the moving primitives and of the pixels seen through the
        # padded shell costs about twice kinect_left's.
        add("selffilter_cameras_ms", sum(t_filter.values()))
        for h in leaf_sizes:
            fuser = fusers[h]
            suffix = "" if h == 0.09 else "_5cm"
            names = [s.name for s in fuser.config.sensors]
            flags = np.zeros((len(names), fuser.grid.n_leaves), np.uint8)
            flags_exact = flags.copy()
            flags_var = {v: flags.copy() for v in VARIANTS}
            t_sets = 0.0
            for i, n in enumerate(names):
                X_BS = X_BW.multiply(X_WS[n])
                # V_i is traced once (sensors fixed on the platform).
                _, views[h][i] = fuser.sensor_flags(
                    i, rays[n], X_BS, views[h][i]
                )
                (flags[i], views[h][i]), t = _timed(
                    lambda: fuser.sensor_flags(i, rays[n], X_BS, views[h][i])
                )
                t_sets += t
                if n not in cameras:
                    flags_exact[i] = flags[i]  # lasers: always per beam
                    for v in VARIANTS:
                        flags_var[v][i] = flags[i]
                if n in cameras:
                    # The exact per-ray path on the same data: leaves the
                    # tiles add (cautious) and free (unsafe: must be 0).
                    ex = fusers[(h, "exact")]
                    v_ex = views[(h, "exact")]
                    f_ex, v_ex[i] = ex.sensor_flags(i, rays[n], X_BS, v_ex[i])
                    flags_exact[i] = f_ex
                    for v in VARIANTS:
                        fv, vv = fusers[(h, v)], views[(h, v)]
                        _, vv[i] = fv.sensor_flags(i, rays[n], X_BS, vv[i])
                        (flags_var[v][i], vv[i]), t_v, c_v = _timed_cpu(
                            lambda: fv.sensor_flags(i, rays[n], X_BS, vv[i])
                        )
                        if n == cameras[0]:
                            add(f"kinect_sets_{v}{suffix}_ms", t_v)
                            add(f"kinect_sets_{v}{suffix}_cpu_ms", c_v)
                        add(
                            f"tile_extra_{v}{suffix}",
                            float(
                                sum(
                                    np.count_nonzero(
                                        (flags_var[v][i] & b > 0)
                                        & ~(f_ex & b > 0)
                                    )
                                    for b in (
                                        FLAG_OCCLUDED,
                                        FLAG_ROBOT,
                                        FLAG_INVALID,
                                    )
                                )
                            ),
                        )
                    for bit, name in (
                        (FLAG_OCCLUDED, "O"),
                        (FLAG_ROBOT, "R"),
                        (FLAG_INVALID, "I"),
                    ):
                        a, b = flags[i] & bit > 0, f_ex & bit > 0
                        add(
                            f"tile_extra_{name}{suffix}",
                            float(np.count_nonzero(a & ~b)),
                        )
                        add(
                            f"exact_{name}{suffix}", float(np.count_nonzero(b))
                        )
                        add(
                            f"tile_unsafe_{name}{suffix}",
                            float(np.count_nonzero(b & ~a)),
                        )
                        # extra leaves not touching an exact-set leaf
                        near = binary_dilation(
                            b.reshape(fuser.grid.shape),
                            np.ones((3, 3, 3), bool),
                        ).ravel()
                        add(
                            f"tile_nonadjacent_{name}{suffix}",
                            float(np.count_nonzero(a & ~b & ~near)),
                        )
                if n == cameras[0]:
                    add(f"tile_px{suffix}", float(views[h][i].tile_px))
                    sets = fuser._sensors[i]
                    view = views[h][i]
                    o_rays = _only(rays[n], OBSTACLE)
                    r_rays = _only(rays[n], ROBOT)
                    _, t_obst, c_obst = _timed_cpu(
                        lambda: sets.measurements(o_rays, X_BS, view)
                    )
                    _, t_robot, c_robot = _timed_cpu(
                        lambda: sets.measurements(r_rays, X_BS, view)
                    )
                    _, t_all, c_all = _timed_cpu(
                        lambda: sets.measurements(rays[n], X_BS, view)
                    )
                    add(f"occupancy_kinect{suffix}_ms", t_obst)
                    add(f"robot_occlusion{suffix}_ms", t_robot)
                    add(f"kinect_sets{suffix}_ms", t)
                    add(f"occupancy_kinect{suffix}_cpu_ms", c_obst)
                    add(f"robot_occlusion{suffix}_cpu_ms", c_robot)
                    add(f"kinect_sets{suffix}_cpu_ms", c_all)
                    e_sets = ex._sensors[i]
                    e_view = views[(h, "exact")][i]
                    for key, rr in (
                        ("occupancy_kinect", o_rays),
                        ("robot_occlusion", r_rays),
                        ("kinect_sets", rays[n]),
                    ):
                        _, tw, tc = _timed_cpu(
                            lambda: e_sets.measurements(rr, X_BS, e_view)
                        )
                        add(f"{key}_exact{suffix}_ms", tw)
                        add(f"{key}_exact{suffix}_cpu_ms", tc)
                    par = fusers[(h, "threads")]
                    v_par = views[(h, "threads")]
                    _, v_par[i] = par.sensor_flags(i, rays[n], X_BS, v_par[i])
                    add(
                        f"kinect_sets_2threads{suffix}_ms",
                        _timed(
                            lambda: par.sensor_flags(
                                i, rays[n], X_BS, v_par[i]
                            )
                        )[1],
                    )
                if n == lasers[0]:
                    add(f"occupancy_laser{suffix}_ms", t)
            # All four sensors' sets of this frame: one after another
            # against one sensor per thread (sensor_threads: 2), the views
            # traced above.
            jobs = [
                (i, rays[n], X_BW.multiply(X_WS[n]), views[h][i])
                for i, n in enumerate(names)
            ]
            for key, f in (
                ("sensor_sets", fuser),
                ("sensor_sets_2threads", fusers[(h, "sensor_threads")]),
            ):
                _, t_w, t_c = _timed_cpu(lambda: f.sensors_flags(jobs))
                add(f"{key}{suffix}_ms", t_w)
                add(f"{key}{suffix}_cpu_ms", t_c)
            fault = np.zeros(len(names), np.int64)

            def fuse():
                from closerange.systems.mapping.obstacle_octree import (
                    close_range_mask,
                )

                C, missing = close_range_mask(grid, fuser.grid, X_WB)
                return fuser.fuse(
                    flags, fault, C, missing, X_WB, root.get_time()
                )

            tree, t_fuse = _timed(fuse)
            add(f"fusion{suffix}_ms", t_fuse)
            # Fused O(t) of the exact path on the same C(t) and data.
            tree_ex = fuser.fuse(
                flags_exact,
                fault,
                tree.in_close_range,
                False,
                X_WB,
                root.get_time(),
            )
            O_t, O_e = tree.labels >= 2, tree_ex.labels >= 2
            add(f"Ot_exact{suffix}", float(np.count_nonzero(O_e)))
            add(f"Ot_tile_extra{suffix}", float(np.count_nonzero(O_t & ~O_e)))
            add(f"Ot_tile_unsafe{suffix}", float(np.count_nonzero(O_e & ~O_t)))
            add(f"coverage{suffix}", tree.coverage)
            add(f"coverage_exact{suffix}", tree_ex.coverage)
            for v in VARIANTS:
                tree_v = fuser.fuse(
                    flags_var[v],
                    fault,
                    tree.in_close_range,
                    False,
                    X_WB,
                    root.get_time(),
                )
                add(f"coverage_{v}{suffix}", tree_v.coverage)
                add(
                    f"Ot_tile_extra_{v}{suffix}",
                    float(np.count_nonzero((tree_v.labels >= 2) & ~O_e)),
                )
            d_ctx = distance.GetMyContextFromRoot(root)
            query = distance.GetInputPort("query_object").Eval(d_ctx)
            X_WG = [query.GetPoseInWorld(g) for g in distance._ids]
            _, t_dist = _timed(lambda: distance.compute(tree, X_WG))
            add(f"distance{suffix}_ms", t_dist)
            # The blind-spot output: the distance to U(t) (fusion_ms holds
            # the expiry rule's distance transform; timed alone here).
            _, t_unobs = _timed(
                lambda: distance.compute(tree, X_WG, leaves="unobserved")
            )
            add(f"unobserved_distance{suffix}_ms", t_unobs)
            add(
                f"expiry{suffix}_ms",
                _timed(
                    lambda: free_space_expiry.free_until(
                        tree.labels == 1,
                        np.full(fuser.grid.n_leaves, -np.inf),
                        root.get_time(),
                        fuser.grid,
                        fuser.config.floor_z,
                        fuser.config.human_speed,
                    )
                )[1],
            )
            # The timed steps summed (cycle_ms is the running diagram's).
            add(
                f"steps_sum{suffix}_ms",
                t_reach
                + sum(t_filter.values())
                + t_sets
                + t_fuse
                + t_dist
                + t_unobs,
            )
            # OctoMap baseline on the first camera's cloud, in W.
            r0 = rays[cameras[0]]
            valid = r0.classes != INVALID
            p_S = r0.directions_S[valid] * r0.ranges[valid, None]
            p_W = X_WS[cameras[0]].multiply(p_S.T).T
            origin = X_WS[cameras[0]].translation()

            def octomap_insert():
                tree_om = octomap.OcTree(h)
                tree_om.insertPointCloud(p_W, origin, maxrange=r0.max_range)

            add(f"octomap_insert{suffix}_ms", _timed(octomap_insert)[1])
        if k == 0:
            samples = {}
    result = {key: statistics.median(v) for key, v in samples.items()}
    maxima = {key: max(v) for key, v in samples.items()}
    for key in list(result):
        if "unsafe" in key or "nonadjacent" in key:
            result[key] = maxima[key]  # the unsafe counts: the worst frame
    result["frames"] = float(n_frames)
    rows = []
    for suffix, label in (("", "0.09 m"), ("_5cm", "0.05 m")):
        base = result[f"octomap_insert{suffix}_ms"]
        for key in (
            "reachability_ms",
            "selffilter_ms",
            "selffilter_cameras_ms",
            f"occupancy_kinect{suffix}_ms",
            f"robot_occlusion{suffix}_ms",
            f"kinect_sets{suffix}_ms",
            f"kinect_sets_2threads{suffix}_ms",
            f"occupancy_laser{suffix}_ms",
            f"sensor_sets{suffix}_ms",
            f"sensor_sets_2threads{suffix}_ms",
            f"fusion{suffix}_ms",
            f"expiry{suffix}_ms",
            f"distance{suffix}_ms",
            f"unobserved_distance{suffix}_ms",
            f"steps_sum{suffix}_ms",
            f"octomap_insert{suffix}_ms",
        ):
            ratio = result[key] / base if key.startswith("kinect_sets") else ""
            if key.startswith("octomap"):
                ratio = ""
            rows.append(
                (
                    f"{key} ({label})",
                    result[key],
                    base if ratio != "" else "",
                    ratio,
                )
            )
        # Tiled default against the exact per-ray path (same frames).
        for key in ("occupancy_kinect", "robot_occlusion", "kinect_sets"):
            for cpu in ("", "_cpu"):
                new = result[f"{key}{suffix}{cpu}_ms"]
                old = result[f"{key}_exact{suffix}{cpu}_ms"]
                rows.append(
                    (
                        f"{key}{suffix}{cpu}_ms vs exact ({label})",
                        new,
                        old,
                        new / old,
                    )
                )
        for v in VARIANTS:
            for cpu in ("", "_cpu"):
                new = result[f"kinect_sets_{v}{suffix}{cpu}_ms"]
                old = result[f"kinect_sets_exact{suffix}{cpu}_ms"]
                rows.append(
                    (
                        f"kinect_sets_{v}{suffix}{cpu}_ms vs exact ({label})",
                        new,
                        old,
                        new / old,
                    )
                )
        for key in ("O", "R", "I"):
            rows.append(
                (
                    f"tile_extra_{key}{suffix} / exact_{key}{suffix} "
                    f"({label})",
                    result[f"tile_extra_{key}{suffix}"],
                    result[f"exact_{key}{suffix}"],
                    result[f"tile_extra_{key}{suffix}"]
                    / max(result[f"exact_{key}{suffix}"], 1),
                )
            )
        rows.append(
            (
                f"Ot_tile_extra{suffix} / Ot_exact{suffix} ({label})",
                result[f"Ot_tile_extra{suffix}"],
                result[f"Ot_exact{suffix}"],
                result[f"Ot_tile_extra{suffix}"]
                / max(result[f"Ot_exact{suffix}"], 1),
            )
        )
        n_ex = sum(result[f"exact_{k}{suffix}"] for k in "ORI")
        n_tile = sum(result[f"tile_extra_{k}{suffix}"] for k in "ORI")
        rows.append(
            (
                f"tile_extra_ORI{suffix} / exact_ORI{suffix} ({label})",
                n_tile,
                n_ex,
                n_tile / n_ex,
            )
        )
        for v in VARIANTS:
            rows.append(
                (
                    f"tile_extra_{v}{suffix} / exact_ORI{suffix} ({label})",
                    result[f"tile_extra_{v}{suffix}"],
                    n_ex,
                    result[f"tile_extra_{v}{suffix}"] / n_ex,
                )
            )
            rows.append(
                (
                    f"Ot_tile_extra_{v}{suffix} / Ot_exact{suffix} ({label})",
                    result[f"Ot_tile_extra_{v}{suffix}"],
                    result[f"Ot_exact{suffix}"],
                    result[f"Ot_tile_extra_{v}{suffix}"]
                    / max(result[f"Ot_exact{suffix}"], 1),
                )
            )
            rows.append(
                (
                    f"coverage_{v}{suffix} / coverage_exact{suffix} ({label})",
                    result[f"coverage_{v}{suffix}"],
                    result[f"coverage_exact{suffix}"],
                    result[f"coverage_{v}{suffix}"]
                    / max(result[f"coverage_exact{suffix}"], 1e-9),
                )
            )
        rows.append(
            (
                f"coverage{suffix} / coverage_exact{suffix} ({label})",
                result[f"coverage{suffix}"],
                result[f"coverage_exact{suffix}"],
                result[f"coverage{suffix}"]
                / max(result[f"coverage_exact{suffix}"], 1e-9),
            )
        )
        for key in (
            "tile_px",
            "tile_unsafe_O",
            "tile_unsafe_R",
            "tile_unsafe_I",
            "Ot_tile_unsafe",
            "tile_nonadjacent_O",
            "tile_nonadjacent_R",
            "tile_nonadjacent_I",
        ):
            rows.append(
                (
                    f"{key}{suffix} ({label}, max)",
                    maxima[f"{key}{suffix}"],
                    "",
                    "",
                )
            )
    print_table(
        f"close-range monitor, median of {n_frames} frames "
        f"(seed §3.3: 120 / 40 / 35 / 7 / 25 / 7 ms); ratio = ours / "
        f"octomap insertPointCloud, or tiled default / exact per-ray "
        f"path (ray_tile_px: 1) on the same frames",
        rows,
    )
    # The whole cycle as it runs in the diagram (timers on every monitor
    # callback): cycle_ms, its p99 and its stages.
    result.update(monitor_cycle.run())
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=N_FRAMES)
    run(parser.parse_args().frames)
