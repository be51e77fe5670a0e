"""Every generated block of README.md and docs/*.md, page by page: which
function writes it, with which arguments, how long it takes, which figures
it writes (``analysis/evidence.py`` runs them and checks the pages)."""

import dataclasses


@dataclasses.dataclass(frozen=True)
class Producer:
    """Where block ``name`` lives and which function writes it.

    ``call`` is ``"module:function"`` (module relative to
    closerange.analysis); ``kwargs`` are passed to it. ``from_bench``:
    it only reads ``out/bench.json`` (seconds); otherwise it runs
    something (``minutes``: how long on this 2-core machine). ``images``:
    files under docs/images/ it writes."""

    name: str
    page: str
    call: str
    kwargs: tuple = ()
    from_bench: bool = False
    minutes: float = 0.0
    images: tuple = ()


def _bench(name, page, function):
    return Producer(name, page, f"timing_tables:{function}", from_bench=True)


def _figure(name, page, script, image, alt, args=(), minutes=1.0):
    return Producer(
        name,
        page,
        "evidence:script_figure",
        (("script", script), ("image", image), ("alt", alt), ("args", args)),
        minutes=minutes,
        images=(image,),
    )


def _replay(name, page, scenario, image, alt, minutes=1.0, **options):
    kwargs = (("scenario", scenario), ("image", image), ("alt", alt))
    return Producer(
        name,
        page,
        "screenshot:replay_figure",
        kwargs + tuple(options.items()),
        minutes=minutes,
        images=(image,),
    )


MONITOR = "docs/close_range_monitor.md"
REACH = "docs/reachability.md"
SKIN = "docs/skin.md"
RECORDING = "docs/recording.md"
SKIN_IMAGES = (
    "skin_speed_scaling.png",
    "skin_levels_gray_vs_binary.png",
    "skin_speed_scaling_replay.png",
)
NSB_IMAGES = tuple(
    f"{case}_nsb_{plot}.png"
    for case in ("nsb_case1", "nsb_case2", "nsb_case3", "nsb_case3_switch")
    + ("nsb_case4",)
    for plot in ("sensors_sigma", "qdot")
) + ("nsb_case4_replay.png",)

# The index of every generated block, page by page.
PRODUCERS = (
    _bench("readme_timing", "README.md", "readme_timing"),
    _replay(
        "iiwa_close_range_replay",
        "README.md",
        "iiwa_close_range",
        "iiwa_close_range.png",
        "the close-range monitor on the iiwa 14",
        minutes=5,
        duration=3.4,  # the person's reach
    ),
    _replay(
        "walkby_replay",
        "README.md",
        "walkby_demo",
        "walkby_demo.png",
        "walk-by replay",
        width=900,
        height=600,
    ),
    _figure(
        "monitor_figure",
        MONITOR,
        "close_range_figure",
        "close_range_monitor.png",
        "close-range monitor: grid, occupied and occluded leaves, segment",
    ),
    Producer(
        "monitor_demo_run", MONITOR, "close_range_run:evidence", minutes=2
    ),
    _bench("monitor_timing", MONITOR, "monitor_timing"),
    _bench("monitor_tiles", MONITOR, "monitor_tiles"),
    _bench("distance_timing", MONITOR, "distance"),
    Producer("safety_study", MONITOR, "safety_monitor:evidence", minutes=15),
    Producer("fault_table", MONITOR, "fault_evidence:evidence", minutes=4),
    _figure(
        "self_filter_demo_figure",
        "docs/perception.md",
        "selffilter_demo_figure",
        "self_filter_demo.png",
        "self_filter_demo at t = 4 s",
    ),
    Producer(
        "selffilter_accuracy",
        "docs/perception.md",
        "selffilter_evidence:evidence",
        minutes=5,
        images=(
            "self_filter_errors_vs_latency.png",
            "self_filter_example_classes.png",
        ),
    ),
    _bench("perception_timing", "docs/perception.md", "perception"),
    _figure(
        "reachability_figure",
        REACH,
        "reachability_figure",
        "reachability.png",
        "reachability grid, like the seed's Figure 1",
    ),
    _replay(
        "reachability_replay",
        REACH,
        "reachability_demo",
        "reachability_replay.png",
        "a frame of the reachability_demo replay",
    ),
    Producer(
        "reachability_tightness",
        REACH,
        "reachability_tightness:evidence",
        minutes=25,  # 0.5-1 min per start state until out/ caches them
    ),
    _bench("reachability_timing", REACH, "reachability"),
    Producer(
        "calibration_study",
        "docs/calibration.md",
        "calibration_study:evidence",
        minutes=10,
        images=("calibration_errors.png",),
    ),
    Producer(
        "calibration_study_at_max",
        "docs/calibration.md",
        "calibration_study:evidence",
        (("trials", 10), ("seed", 1), ("at_max", True)),
        minutes=6,
        images=("calibration_errors_at_max.png",),
    ),
    _bench("calibration_timing", "docs/calibration.md", "calibration"),
    Producer(
        "contact_estimation",
        "docs/contact.md",
        "contact_evidence:evidence",
        minutes=5,
        images=(
            "contact_soft.png",
            "contact_stiff.png",
            "contact_soft_noisy.png",
            "contact_iiwa.png",
        ),
    ),
    Producer(
        "contact_observer_timing",
        "docs/contact.md",
        "contact_observer_timing:evidence",
        minutes=3,
    ),
    Producer(
        "contact_false_detection",
        "docs/contact.md",
        "contact_false_detection:evidence",
        minutes=10,
    ),
    _bench("contact_timing", "docs/contact.md", "contact"),
    Producer(
        "nsb_results",
        "docs/distributed_proximity.md",
        "nsb_evidence:evidence",
        minutes=5,
        images=NSB_IMAGES,
    ),
    _bench("nsb_timing", "docs/distributed_proximity.md", "nsb"),
    Producer(
        "skin_levels",
        SKIN,
        "skin_evidence:steady_levels",
        minutes=2,
        images=SKIN_IMAGES,
    ),
    Producer("skin_limits", SKIN, "skin_evidence:limits", minutes=2),
    Producer("skin_stops", SKIN, "skin_evidence:stops", minutes=2),
    Producer("skin_gray_code", SKIN, "skin_evidence:transients", minutes=2),
    _bench("skin_timing", SKIN, "skin"),
    Producer(
        "supervisor_regions",
        "docs/supervisor.md",
        "supervisor_evidence:evidence",
        minutes=0.5,
    ),
    Producer(
        "supervised_cell_study",
        "docs/supervisor.md",
        "supervised_cell_study:evidence",
        minutes=45,
        images=("supervised_cell.png",),
    ),
    Producer(
        "recording_round_trip",
        RECORDING,
        "recording_round_trip:evidence",
        (("duration", 3.0),),
        minutes=5,
    ),
    Producer(
        "real_frames",
        RECORDING,
        "bench_real_data:evidence_comparison",
        minutes=1,
        images=("real_kinect_octree_vs_octomap.png",),
    ),
    Producer(
        "real_frame_timing",
        RECORDING,
        "bench_real_data:evidence_timing",
        from_bench=True,
    ),
    Producer(
        "placement_omnirob",
        "docs/placement.md",
        "placement_study:evidence",
        minutes=8,
        images=("placement_omnirob_coverage_vs_sensor_count.png",),
    ),
    Producer(
        "placement_monitor_check",
        "docs/placement.md",
        "placement_study:monitor_check",
        minutes=4,
    ),
    Producer(
        "placement_random_scenes",
        "docs/placement.md",
        "placement_study:random_scenes",
        minutes=3,
    ),
    Producer(
        "placement_sensor_count_omnirob",
        "docs/placement.md",
        "placement_study:sensor_count",
        (("cell", "omnirob"),),
        minutes=6,
    ),
    Producer(
        "placement_sensor_count_iiwa",
        "docs/placement.md",
        "placement_study:sensor_count",
        (("cell", "iiwa"),),
        minutes=3,
    ),
    # Reads the 1000-sample run's folder (the run itself takes hours).
    Producer(
        "validation-monitor",
        "docs/validation.md",
        "validation_evidence:monitor_block",
        (
            ("workers", 2),
            (
                "priority",
                "nice 0, its process group's scheduler weight raised "
                "(autogroup nice -8) from 14:51 UTC so that the helpers' "
                "tests did not starve it",
            ),
        ),
        minutes=0.1,
        images=("validation_monitor_distance_excess.png",),
    ),
    # Reads a validation of the supervised cell (started by hand).
    Producer(
        "validation-supervised-cell",
        "docs/validation.md",
        "supervised_cell_study:validation_block",
        (
            (
                "priority",
                "nice 10; started at c147be0 with the edit of "
                "supervised_cell_random.yaml that 943ed07 commits, hence "
                "-dirty; its third worker (samples 16-19) loaded the merge "
                "of main at 61639ae, whose monitor adds RobotStateWatch (no "
                "fault while measured and commanded positions are one "
                "signal, as here)",
            ),
        ),
        minutes=0.1,
        images=("validation_supervised_cell.png",),
    ),
    Producer(
        "validation-throughput",
        "docs/validation.md",
        "validation_evidence:throughput_block",
        from_bench=True,
    ),
)
