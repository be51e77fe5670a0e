"""The timing tables of docs/ and the README, made from ``out/bench.json``.

Each function is an evidence producer (``analysis/evidence.py``): it reads
the results ``make bench`` wrote and returns a block's Markdown, starting
with when, at which commit and under which load the numbers were taken.
A row whose key the benchmark no longer reports is left out with a warning
on stderr (a benchmark that renames a key shows up there, not as a
KeyError halfway through ``make evidence``).
"""

import math
import re
import sys

# Seed §3.3, the computation times on a 2.8 GHz quad-core i7 (2013) [ms].
SEED_MONITOR_MS = {
    "reachability": 120.0,
    "selffilter": 40.0,
    "occupancy_kinect": 35.0,
    "occupancy_laser": 7.0,
    "robot_occlusion": 25.0,
    "fusion": 7.0,
}


# The budgets the project set per step (key, limit in the key's unit): the
# monitor cycle well within one 30 Hz Kinect frame, the filter and the grid
# inside it, the observer and the NSB step inside their control periods.
TARGETS = {
    # The cycle as it runs (monitor_cycle): 15 ms at 0.09 m, 25 at 0.05 m.
    "bench_monitor": (
        ("cycle_ms", 15.0),
        ("cycle_5cm_ms", 25.0),
        ("occupancy_kinect_5cm_ms", 3.0),
    ),
    "bench_distance": (("distance_ms", 1.5), ("distance_5cm_ms", 4.0)),
    "bench_perception": (("selffilter_cpu_ms", 10.0),),
    "bench_reachability": (("reachability_cpu_ms", 10.0),),
    "bench_contact": (("observer_step_cpu_us", 50.0),),
    "bench_nsb": (("nsb_step_cpu_us", 200.0),),
}


def targets(context, module):
    """One line per budget of ``module``: the value, its share of the
    budget, met or not."""
    results = context.bench(module)
    lines = []
    for key, limit in TARGETS.get(module, ()):
        if key not in results:
            continue
        unit = "µs" if key.endswith("_us") else "ms"
        value = results[key]
        verdict = "**met**" if value <= limit else "**not met**"
        lines.append(
            f"* `{key}` = {number(value)} {unit}: {value / limit:.2f} of the "
            f"≤ {limit:g} {unit} budget, {verdict}."
        )
    return "\n".join(lines)


def number(value):
    """Three significant digits, no exponent for timing-sized values."""
    if value is None:
        return "–"
    value = float(value)
    if not math.isfinite(value):
        return str(value)
    magnitude = abs(value)
    if magnitude >= 100 or value == int(value):
        return f"{value:,.0f}".replace(",", " ")
    if magnitude >= 10:
        return f"{value:.1f}"
    if magnitude >= 1:
        return f"{value:.2f}"
    return f"{value:.3g}"


def ratio(a, b):
    if a is None or b is None or b == 0:
        return "–"
    r = a / b
    return f"{r:.3f}" if r < 0.1 else f"{r:.2f}" if r < 10 else f"{r:.1f}"


def provenance(context, *modules):
    """One sentence: which command, when, which commit, what load."""
    report = context.bench_report()
    runs = report.get("runs", {})
    cpus = report.get("machine", {}).get("cpus") or "?"
    parts = []
    for module in modules:
        run = runs.get(module)
        if run is None:
            parts.append(f"`{module}`: time, commit and load not recorded")
            continue
        load = run["load_average"]
        parts.append(
            f"`{module}` {run['started_utc']} UTC at commit "
            f"`{run['commit']}`, load average {load[0]:g} → {load[-1]:g} "
            f"on {cpus} cores"
        )
    commands = ", ".join(
        f"`python -m closerange.analysis.{m}`" for m in modules
    )
    # Its own paragraph, so a description can follow on the next line.
    return (
        f"_From `make bench` (`out/bench.json`; {commands}): "
        + "; ".join(parts)
        + ". One run on a shared machine: compare numbers within a table._\n"
    )


class _Lookup:
    """results[key] or None, remembering the keys that were missing."""

    def __init__(self, module, results):
        self.module, self.results, self.missing = module, results, []

    def __call__(self, key):
        if key not in self.results:
            self.missing.append(key)
            return None
        return self.results[key]

    def warn(self):
        if self.missing:
            print(
                f"timing_tables: {self.module} lacks "
                f"{', '.join(sorted(set(self.missing)))}; rows left out",
                file=sys.stderr,
            )


def comparison_table(context, module, rows, unit):
    """| key | median | baseline | ratio | rows of (key, label, baseline
    key, baseline label); a row without its key is left out."""
    get = _Lookup(module, context.bench(module))
    lines = [
        f"| key | median [{unit}] | baseline [{unit}] | ratio |",
        "|---|---|---|---|",
    ]
    for key, label, base_key, base_label in rows:
        value = get(key)
        if value is None:
            continue
        base = get(base_key) if base_key else None
        base_text = f"{number(base)} ({base_label})" if base_key else "–"
        lines.append(
            f"| `{key}` ({label}) | {number(value)} | {base_text} | "
            f"{ratio(value, base) if base_key else '–'} |"
        )
    get.warn()
    return "\n".join(lines)


# --- The close-range monitor (README, docs/close_range_monitor.md) ----


def _monitor_key(base, fine=False, cpu=False, exact=False):
    return (
        base
        + ("_exact" if exact else "")
        + ("_5cm" if fine else "")
        + ("_cpu" if cpu else "")
        + "_ms"
    )


def readme_timing(context):
    """The seed's §3.3 list of step times against ours (README)."""
    get = _Lookup("bench_monitor", context.bench("bench_monitor"))
    rows = [
        (
            "reachability grid (OmniRob + LWR, 0.5 + 0.1 s horizon)",
            "reachability",
        ),
        ("URDF / self-filter, one Kinect (virtual render)", "selffilter"),
        ("occupied + occluded leaves, one Kinect", "occupancy_kinect"),
        ("occupied + occluded leaves, one laser", "occupancy_laser"),
        ("leaves occluded by the robot, one Kinect", "robot_occlusion"),
        ("fusion (with C(t) on the leaves)", "fusion"),
        ("minimum distance", "distance"),
    ]
    lines = [
        provenance(context, "bench_monitor"),
        "| step | seed (2013, quad-core i7) [ms] | closerange [ms], 0.09 m "
        "leaves | 0.05 m leaves |",
        "|---|---|---|---|",
    ]
    for label, base in rows:
        coarse = get(_monitor_key(base))
        if coarse is None:
            continue
        fine = context.bench("bench_monitor").get(_monitor_key(base, True))
        seed = SEED_MONITOR_MS.get(base)
        lines.append(
            f"| {label} | {number(seed)} | {number(coarse)} | "
            f"{number(fine) if fine is not None else 'same grid'} |"
        )
    lines += ["", *cycle_rows(context, get)]
    lines += ["", *peer_rows(context)]
    get.warn()
    lines += ["", *third_party_rows(context)]
    return "\n".join(lines)


# The stages of the cycle as it runs (analysis/monitor_cycle.py).
CYCLE_STAGES = (
    ("camera_self_filter", "self-filters, 2 Kinects (virtual renders)"),
    ("laser_self_filter", "self-filters, 2 lasers"),
    ("camera_sets", "occupied + occluded + free leaves, 2 Kinects"),
    ("laser_sets", "occupied + occluded + free leaves, 2 lasers"),
    ("fusion", "fusion (with C(t) on the leaves)"),
    ("reachability", "reachability grid C(t)"),
    ("distance", "minimum distance"),
    ("glue", "glue (poses, holds, muxes, scan → rays)"),
)


def cycle_rows(context, get):
    """The whole cycle in the running diagram: per stage mean wall and CPU
    per 1/30 s cycle, the sum (= the mean cycle), the median and p99."""
    if get("cycle_ms") is None:
        return []
    lines = [
        "The whole cycle as it runs: timers on every monitor callback of "
        "the demo diagram, one 1/30 s fusion period per cycle "
        "(`python -m closerange.analysis.monitor_cycle`); stages are means "
        "per cycle and sum to the mean cycle.",
        "",
        "| stage | 0.09 m wall [ms] | CPU [ms] | 0.05 m wall [ms] | "
        "CPU [ms] |",
        "|---|---|---|---|---|",
    ]
    for stage, label in CYCLE_STAGES:
        lines.append(
            f"| {label} | {number(get(f'cycle_{stage}_ms'))} | "
            f"{number(get(f'cycle_{stage}_cpu_ms'))} | "
            f"{number(get(f'cycle_5cm_{stage}_ms'))} | "
            f"{number(get(f'cycle_5cm_{stage}_cpu_ms'))} |"
        )
    lines += [
        f"| **cycle, mean** (sum of the stages) | "
        f"**{number(get('cycle_mean_ms'))}** | – | "
        f"{number(get('cycle_5cm_mean_ms'))} | – |",
        f"| **cycle, median** (`cycle_ms`) | **{number(get('cycle_ms'))}**"
        f" | {number(get('cycle_cpu_ms'))} | "
        f"{number(get('cycle_5cm_ms'))} | "
        f"{number(get('cycle_5cm_cpu_ms'))} |",
        f"| cycle, p99 | {number(get('cycle_p99_ms'))} | "
        f"{number(get('cycle_cpu_p99_ms'))} | "
        f"{number(get('cycle_5cm_p99_ms'))} | "
        f"{number(get('cycle_5cm_cpu_p99_ms'))} |",
    ]
    return lines


def _bench_or_none(context, module):
    from closerange.analysis.evidence import EvidenceError

    try:
        return context.bench(module)
    except EvidenceError as error:  # no results for the module
        print(f"timing_tables: {error}; rows left out", file=sys.stderr)
        return None


def peer_rows(context):
    """Our per-camera update against OctoMap and Open3D on the same frame
    (analysis/bench_peers.py), and the demo's real-time factor."""
    lines = []
    peers = _bench_or_none(context, "bench_peers")
    if peers is not None and "kinect_sets_ms" in peers:
        ours, ours_cpu = peers["kinect_sets_ms"], peers["kinect_sets_cpu_ms"]
        lines += [
            "Same frame, one process (`python -m "
            "closerange.analysis.bench_peers`), per Kinect frame:",
            "",
            "| update | wall [ms] | CPU [ms] | ours / it (CPU) |",
            "|---|---|---|---|",
            f"| ours: occupied + occluded + free, in the field of view "
            f"(`kinect_sets_ms`) | {number(ours)} | {number(ours_cpu)} | 1 |",
        ]
        for key, label in (
            (
                "octomap_same_points",
                "OctoMap `insertPointCloud`, the same obstacle points, "
                "default (`discretize=False`)",
            ),
            (
                "octomap_same_points_discretize",
                "OctoMap, same points, `discretize=True`",
            ),
            (
                "open3d_tsdf",
                "Open3D TSDF `integrate`, same depth image, one thread "
                "(no occlusion)",
            ),
        ):
            if f"{key}_ms" in peers:
                lines.append(
                    f"| {label} | {number(peers[f'{key}_ms'])} | "
                    f"{number(peers[f'{key}_cpu_ms'])} | "
                    f"{number(ours_cpu / peers[f'{key}_cpu_ms'])} |"
                )
        if peers.get("open3d_missing"):
            lines.append(
                "| Open3D TSDF | not installed (`pip install open3d-cpu`) | "
                "– | – |"
            )
    realtime = _bench_or_none(context, "bench_realtime")
    if realtime is not None and "realtime_factor" in realtime:
        lines += [
            "",
            f"The demo simulates headless at "
            f"{number(realtime['realtime_factor'])}× real time "
            f"(`realtime_factor`; simulated s per CPU s: "
            f"{number(realtime['realtime_factor_cpu'])}; "
            "`python -m closerange.analysis.bench_realtime`).",
        ]
        per_renderer = [
            f"{name} {number(realtime[f'realtime_factor_{kind}'])}× "
            f"({number(realtime[f'realtime_factor_{kind}_cpu'])} per CPU s)"
            for kind, name in (("vtk", "VTK"), ("gl", "GL"))
            if f"realtime_factor_{kind}" in realtime
        ]
        if per_renderer:
            lines[-1] += (
                " By renderer (one process each): "
                + ", ".join(per_renderer)
                + "."
            )
    return lines


# (bench module, key, what, goal, unit): the figures on robots no one here
# wrote (the iiwa 14 with mesh collision everywhere, the UR3e).
THIRD_PARTY = (
    (
        "bench_mesh_robots",
        "selffilter_mesh_ms",
        "self-filter, iiwa 14 meshes, one 640 × 480 Kinect",
        10.0,
        "ms",
    ),
    (
        "bench_mesh_robots",
        "selffilter_mesh_accuracy",
        "its valid pixels right against the label image",
        0.995,
        "share ≥",
    ),
    (
        "bench_mesh_robots",
        "selffilter_ur3e_ms",
        "self-filter, UR3e",
        10.0,
        "ms",
    ),
    (
        "bench_mesh_robots",
        "selffilter_ur3e_accuracy",
        "its valid pixels right",
        0.995,
        "share ≥",
    ),
    (
        "bench_reachability",
        "reachability_iiwa_cpu_ms",
        "reachability, iiwa 14 meshes, 0.09 m, 0.5 s (CPU)",
        10.0,
        "ms",
    ),
    (
        "bench_reachability",
        "reachability_ur3e_cpu_ms",
        "reachability, UR3e (CPU)",
        10.0,
        "ms",
    ),
    (
        "bench_reachability",
        "reachability_iiwa_tightness",
        "grid / converged Monte Carlo cells, iiwa 14",
        1.6,
        "ratio",
    ),
    (
        "bench_reachability",
        "reachability_ur3e_tightness",
        "the same, UR3e",
        1.6,
        "ratio",
    ),
    (
        "bench_distance",
        "distance_mesh_error_mm",
        "distance, iiwa 14 meshes: largest error against Drake's narrow phase",
        1.0,
        "mm",
    ),
)


def third_party_rows(context):
    """The table of THIRD_PARTY's figures with their goals (rows whose
    benchmark did not run, e.g. without ../shared, are left out)."""
    report = context.bench_report()["results"]
    rows = []
    for module, key, what, goal, unit in THIRD_PARTY:
        value = report.get(module, {}).get(key)
        if value is None:
            continue
        met = value >= goal if unit == "share ≥" else value <= goal
        bound = f"≥ {goal:g}" if unit == "share ≥" else f"≤ {goal:g} {unit}"
        rows.append(
            f"| {what} | `{key}` | {number(value)} | {bound} | "
            f"{'met' if met else '**not met**'} |"
        )
    if not rows:
        return []
    return [
        "On robots no one here wrote (Drake's `drake_models`; "
        "`python -m closerange.analysis.bench_mesh_robots`, "
        "`bench_reachability`, `bench_distance`):",
        "",
        "| figure | key | value | goal | |",
        "|---|---|---|---|---|",
        *rows,
    ]


def monitor_timing(context):
    """Every step of the monitor cycle at both leaf sizes, the exact
    per-ray path beside the default tiles (docs/close_range_monitor.md)."""
    results = context.bench("bench_monitor")
    get = _Lookup("bench_monitor", results)
    frames = results.get("frames")

    def wall_cpu(base, fine):
        wall = get(_monitor_key(base, fine))
        cpu = results.get(_monitor_key(base, fine, cpu=True))
        if wall is None:
            return "–"
        return number(wall) + (f" / {number(cpu)}" if cpu is not None else "")

    def exact(base):
        coarse = results.get(_monitor_key(base, cpu=True, exact=True))
        fine = results.get(_monitor_key(base, True, cpu=True, exact=True))
        if coarse is None:
            return ""
        return f"{number(coarse)} / {number(fine)}"

    rows = [
        ("`occupancy_kinect` (obstacle + invalid rays)", "occupancy_kinect"),
        ("`robot_occlusion` (robot rays)", "robot_occlusion"),
        ("`kinect_sets` (all sets, one pass: the cycle's)", "kinect_sets"),
        ("`kinect_sets_tight` (`ray_tile_tight: true`)", "kinect_sets_tight"),
        (
            "`kinect_sets_levels3` (`ray_tile_levels: 3`)",
            "kinect_sets_levels3",
        ),
        ("`kinect_sets_levels3_tight` (both)", "kinect_sets_levels3_tight"),
        ("`kinect_sets_2threads` (`ray_threads: 2`)", "kinect_sets_2threads"),
        ("`occupancy_laser` (one laser, always exact)", "occupancy_laser"),
        (
            "`fusion` (C(t) from the grid + fusion pass + expiry rule)",
            "fusion",
        ),
        ("`expiry` (the expiry rule's distance transform alone)", "expiry"),
        ("`distance`", "distance"),
        ("`unobserved_distance` (robot ↔ U(t))", "unobserved_distance"),
        ("`reachability` (grid, 0.09 m at both leaf sizes)", "reachability"),
        ("`selffilter` (one Kinect, virtual render included)", "selffilter"),
        (
            "**`cycle`** (2 filters + 2 cameras + 2 lasers + grid + fusion "
            "+ distance)",
            "cycle",
        ),
        ("`octomap_insert` (octomap-python, same cloud)", "octomap_insert"),
    ]
    lines = [
        provenance(context, "bench_monitor"),
        f"{number(frames)} consecutive frames of the demo scene (the person "
        "beside the robot, reaching), 640 × 480 Kinects, each step once per "
        "frame on that frame's data, medians. Keys end in `_ms` (0.09 m "
        "leaves) or `_5cm_ms`; CPU is process CPU time (`_cpu_ms`). The "
        "last column is the exact per-ray path (`ray_tile_px: 1`, "
        "`*_exact_cpu_ms`) on the same frames in the same process.",
        "",
        "| step (one camera unless noted) | 0.09 m wall / CPU [ms] | "
        "0.05 m wall / CPU [ms] | exact path CPU, 0.09 / 0.05 m [ms] |",
        "|---|---|---|---|",
    ]
    for label, base in rows:
        if _monitor_key(base) not in results:
            get(_monitor_key(base))
            continue
        fine = (
            wall_cpu(base, True)
            if _monitor_key(base, True) in results
            else "same"
        )
        lines.append(
            f"| {label} | {wall_cpu(base, False)} | {fine} | {exact(base)} |"
        )
    get.warn()
    lines += ["", targets(context, "bench_monitor")]
    return "\n".join(lines)


def monitor_tiles(context):
    """The tiled sets against the exact per-ray sets on the same frames."""
    results = context.bench("bench_monitor")
    get = _Lookup("bench_monitor", results)

    def both(fmt):
        return " | ".join(fmt(suffix) for suffix in ("", "_5cm"))

    def value(key):
        return get(key)

    rows = [
        ("auto tile edge s [px]", lambda s: number(value(f"tile_px{s}"))),
        (
            "leaves the exact path keeps occluded / robot-hidden / invalid "
            "that the tiles free (unsafe; worst frame)",
            lambda s: " / ".join(
                f"**{number(value(f'tile_unsafe_{c}{s}'))}**" for c in "ORI"
            ),
        ),
        (
            "fused O(t) leaves of the exact path missing from the tiles "
            "(worst frame)",
            lambda s: f"**{number(value(f'Ot_tile_unsafe{s}'))}**",
        ),
        (
            "surplus O / R / invalid leaves (cautious) of the exact sets' "
            "sizes (median)",
            lambda s: (
                " / ".join(number(value(f"tile_extra_{c}{s}")) for c in "ORI")
                + " of "
                + " / ".join(number(value(f"exact_{c}{s}")) for c in "ORI")
            ),
        ),
        (
            "surplus leaves not touching (26-neighbourhood) an exact-set "
            "leaf (worst frame)",
            lambda s: " / ".join(
                number(value(f"tile_nonadjacent_{c}{s}")) for c in "ORI"
            ),
        ),
        (
            "surplus in the fused O(t) (of the exact O(t))",
            lambda s: _share(
                value(f"Ot_tile_extra{s}"), value(f"Ot_exact{s}")
            ),
        ),
        (
            "… with `ray_tile_tight` / `ray_tile_levels: 3` / both",
            lambda s: " / ".join(
                _share(value(f"Ot_tile_extra_{v}{s}"), value(f"Ot_exact{s}"))
                for v in ("tight", "levels3", "levels3_tight")
            ),
        ),
        (
            "coverage of C(t), tiles / exact",
            lambda s: (
                f"{number(value(f'coverage{s}'))} / "
                f"{number(value(f'coverage_exact{s}'))}"
            ),
        ),
        (
            "… with `ray_tile_tight` / `ray_tile_levels: 3` / both",
            lambda s: " / ".join(
                number(value(f"coverage_{v}{s}"))
                for v in ("tight", "levels3", "levels3_tight")
            ),
        ),
    ]
    lines = [
        provenance(context, "bench_monitor"),
        "Set differences of the default tiles against the exact path on the "
        "same frames, per camera (the exact path itself is checked against "
        "a brute-force ray marcher in the tests).",
        "",
        "| | 0.09 m | 0.05 m |",
        "|---|---|---|",
    ]
    lines += [f"| {label} | {both(fmt)} |" for label, fmt in rows]
    get.warn()
    return "\n".join(lines)


def _fraction(value):
    return "–" if value is None else f"{value:.3f}"


def _share(extra, total):
    if extra is None or total is None:
        return "–"
    return f"+{number(extra)} ({extra / total:.0%})" if total else "–"


def distance(context):
    """The minimum distance on the demo's own fused trees, and on the iiwa
    14 with mesh collision against Drake's own signed-distance query
    (docs/close_range_monitor.md)."""
    results = context.bench("bench_distance")
    get = _Lookup("bench_distance", results)
    lines = [
        provenance(context, "bench_distance"),
        f"{number(results.get('frames'))} fused trees of the demo, medians "
        "(OmniRob's primitive geometry):",
        "",
        "| key | leaves | wall [ms] | CPU [ms] |",
        "|---|---|---|---|",
    ]
    for suffix, leaves_key in (
        ("", "obstacle_leaves"),
        ("_5cm", "obstacle_leaves_5cm"),
    ):
        wall = get(f"distance{suffix}_ms")
        if wall is None:
            continue
        lines.append(
            f"| `distance{suffix}_ms` | {number(results.get(leaves_key))} "
            f"| {number(wall)} | "
            f"{number(results.get(f'distance{suffix}_cpu_ms'))} |"
        )
    mesh = get("distance_mesh_ms")
    if mesh is not None:
        lines += [
            "",
            "The iiwa 14 with mesh collision everywhere, 20 random "
            "configurations, "
            f"{number(results.get('distance_mesh_leaves'))} leaves of "
            "0.05 m; the peer is Drake's "
            "`ComputeSignedDistancePairwiseClosestPoints` (1 m) on the same "
            "leaves as anchored boxes, in the same process:",
            "",
            "| key | wall [ms] | CPU [ms] | CPU ratio to Drake |",
            "|---|---|---|---|",
        ]
        drake_cpu = results.get("distance_mesh_drake_cpu_ms")
        for key in ("distance_mesh", "distance_mesh_drake"):
            cpu = results.get(f"{key}_cpu_ms")
            lines.append(
                f"| `{key}_ms` | {number(results.get(f'{key}_ms'))} | "
                f"{number(cpu)} | {ratio(cpu, drake_cpu)} |"
            )
        lines += [
            "",
            "Largest error against Drake's narrow phase: "
            f"{number(results.get('distance_mesh_error_mm'))} mm; against "
            "the exact convex QP: "
            f"{number(results.get('distance_mesh_qp_error_mm'))} mm.",
        ]
    get.warn()
    lines += ["", targets(context, "bench_distance")]
    return "\n".join(lines)


# --- Topic pages ---------------------------------------------------------


def perception(context):
    """Camera, noise, self-filter and laser steps against Drake's C++
    DepthImageToPointCloud on the same image (docs/perception.md)."""
    results = context.bench("bench_perception")
    get = _Lookup("bench_perception", results)
    base = get("depth_to_cloud_baseline_ms")
    lines = [
        provenance(context, "bench_perception"),
        "640 × 480, medians of 20 frames, the robot moved every frame; the "
        "baseline is Drake's C++ `DepthImageToPointCloud` on the same image "
        "in the same process.",
        "",
        "| key | wall median [ms] | CPU median [ms] | ratio to baseline "
        "(wall) |",
        "|---|---|---|---|",
    ]
    keys = [k for k in results if k.endswith("_ms") and "_cpu_" not in k]
    for key in keys:
        cpu = results.get(key.replace("_ms", "_cpu_ms"))
        lines.append(
            f"| `{key}` | {number(results[key])} | {number(cpu)} | "
            f"{ratio(results[key], base)} |"
        )
    get.warn()
    lines += ["", targets(context, "bench_perception")]
    return "\n".join(lines)


# What the stable bench_reachability keys time; other keys are listed by
# name (the benchmark's docstring says what each configuration is).
REACHABILITY_KEYS = {
    "reachability_ms": "OmniRob + LWR (10 DoF), 0.09 m, 0.5 s, min times",
    "reachability_lwr_ms": "LWR alone",
    "reachability_youbot_ms": "youBot",
    "reachability_boolean_ms": "boolean mode",
    "reachability_0045_ms": "OmniRob + LWR at 0.045 m",
    "reachability_direct_ms": "`RobotSweepModel.compute` without the "
    "LeafSystem",
}


def reachability(context):
    """Every configuration bench_reachability times, and its interleaved
    table (docs/reachability.md)."""
    results = context.bench("bench_reachability")
    lines = [
        provenance(context, "bench_reachability"),
        "Medians over random states, one core; CPU is process CPU time "
        "(the figure to compare on a shared machine).",
        "",
        "| key | what | CPU median [ms] | wall median [ms] |",
        "|---|---|---|---|",
    ]
    for key, wall in results.items():
        if not key.endswith("_ms") or key.endswith("_cpu_ms"):
            continue
        cpu = results.get(key[: -len("_ms")] + "_cpu_ms")
        bold = "**" if key == "reachability_ms" else ""
        lines.append(
            f"| {bold}`{key}`{bold} | {REACHABILITY_KEYS.get(key, '')} | "
            f"{bold}{number(cpu)}{bold} | {number(wall)} |"
        )
    pattern = re.compile(r"reachability_interleaved_(.+)_([^_]+)_cpu_ms")
    interleaved = {}
    for key, value in results.items():
        match = pattern.fullmatch(key)
        if match:
            interleaved.setdefault(match[1], {})[match[2]] = value
    if interleaved:
        configs = list(next(iter(interleaved.values())))
        lines += [
            "",
            "Interleaved: each state timed with every configuration in turn, "
            "so they share the machine's load (CPU medians [ms]):",
            "",
            "| robot | " + " | ".join(configs) + " |",
            "|---|" + "---|" * len(configs),
        ]
        for robot, row in interleaved.items():
            lines.append(
                f"| {robot} | "
                + " | ".join(number(row.get(c)) for c in configs)
                + " |"
            )
    lines += ["", targets(context, "bench_reachability")]
    return "\n".join(lines)


def calibration(context):
    """The multi-start registration against a single-start ICP."""
    rows = [
        (
            "calibration_registration_ms",
            "6-pose test arm, 160 × 120, 5 cm / 5° start",
            "calibration_single_start_ms",
            "single-start ICP, same process",
        ),
    ]
    return (
        provenance(context, "bench_calibration")
        + "\n"
        + comparison_table(context, "bench_calibration", rows, "ms")
    )


def contact(context):
    """Observer and force estimate per control step (docs/contact.md)."""
    reference = "the tests' Drake references"
    rows = [
        (
            "observer_step_cpu_us",
            "observer update + force estimate, stepped by the Simulator, CPU",
            "observer_step_reference_cpu_us",
            reference,
        ),
        (
            "observer_step_us",
            "the same, wall",
            "observer_step_reference_us",
            reference,
        ),
        (
            "observer_compute_cpu_us",
            "the same arithmetic called directly, CPU",
            "observer_compute_reference_cpu_us",
            reference,
        ),
        (
            "observer_framework_cpu_us",
            "step − compute: the two Python systems",
            "python_leafsystem_step_cpu_us",
            "trivial Python LeafSystem step",
        ),
        ("drake_dynamics_terms_us", "M, Cq̇, g in pydrake", None, None),
    ]
    return (
        provenance(context, "bench_contact")
        + "7 DoF, medians per step; the peer (the same two systems on "
        "`tests/reference/`'s Drake paths) runs in the same process, "
        "interleaved."
        + "\n\n"
        + comparison_table(context, "bench_contact", rows, "µs")
        + "\n\n"
        + targets(context, "bench_contact")
    )


def nsb(context):
    """The youBot's sensors + buffer + controller step on the kinematics
    kernel, and the same step on Drake's kinematics, interleaved
    (docs/distributed_proximity.md)."""
    results = context.bench("bench_nsb")
    get = _Lookup("bench_nsb", results)
    lines = [
        provenance(context, "bench_nsb"),
        "10 sensors × 25 rays, the buffer and the controller of the 8-DoF "
        "youBot, along a drive; the peer is the same step on Drake's "
        "kinematics (every frame posed by a `QueryObject` call, through the "
        "bindings) in the same process, interleaved (the `_reference` "
        "keys).",
        "",
        "| key | kernel: wall [µs] | kernel: CPU [µs] | Drake: wall [µs] "
        "| Drake: CPU [µs] | CPU ratio |",
        "|---|---|---|---|---|---|",
    ]
    for key in ("nsb_step", "nsb_sensors", "nsb_buffer_controller"):
        wall = get(f"{key}_us")
        if wall is None:
            continue
        cpu = results.get(f"{key}_cpu_us")
        ref_wall = results.get(f"{key}_reference_us")
        ref_cpu = results.get(f"{key}_reference_cpu_us")
        lines.append(
            f"| `{key}_us` | {number(wall)} | {number(cpu)} | "
            f"{number(ref_wall)} | {number(ref_cpu)} | {ratio(cpu, ref_cpu)} |"
        )
    for key, label in (
        ("truth_distance", "baseline: SceneGraph truth distance"),
        ("python_leafsystem_eval", "a trivial Python LeafSystem evaluation"),
    ):
        wall = get(f"{key}_us")
        if wall is not None:
            lines.append(
                f"| `{key}_us` ({label}) | {number(wall)} | "
                f"{number(results.get(f'{key}_cpu_us'))} | | | |"
            )
    get.warn()
    lines += ["", targets(context, "bench_nsb")]
    return "\n".join(lines)


def skin(context):
    """Speed scaler and skin sampling per step (docs/skin.md)."""
    rows = [
        (
            "speed_scaler_step_us",
            "one update through the Simulator",
            "python_leafsystem_step_us",
            "Python LeafSystem step",
        ),
        (
            "speed_scaler_ruckig_us",
            "the ruckig update inside it",
            "python_leafsystem_step_us",
            "Python LeafSystem step",
        ),
        (
            "skin_sample_us",
            "49 taxels, hand 2 cm away",
            "skin_measure_point_queries_us",
            "Drake point queries",
        ),
        (
            "skin_sample_far_us",
            "nothing in range: gating query only",
            "python_leafsystem_step_us",
            "Python LeafSystem step",
        ),
    ]
    return (
        provenance(context, "bench_skin")
        + "\n"
        + comparison_table(context, "bench_skin", rows, "µs")
    )
