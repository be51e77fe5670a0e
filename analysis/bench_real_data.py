"""Our per-camera sets on real Kinect frames against OctoMap's, and their
timings (``make bench``: ``real_frame_ours_ms``, ``real_frame_octomap_ms``).

The frames: PCL's ``person.pcd`` (organised 640x480) and the three grabber
TIFFs (16-bit mm with OpenNI intrinsics), from ``../shared/data/real``,
imported into bags (``closerange import``) and read back by BagPlayback,
as any recording is replayed.

Comparison, per frame and leaf size (0.05 m, 0.09 m): the sensor frame is
the tree frame (origin at the optical centre), the box is the bounding box
of the origin and every point, grown by one leaf, so every OctoMap leaf the
frame touches is inside it. Both get the same points, rounded to float32
(OctoMap stores float32 points): ours as ClassifiedRays (every valid pixel
an obstacle; no robot in these frames), traced on the exact per-ray path
(``ray_tile_px: 1``), OctoMap's ``insertPointCloud`` into an empty OcTree
from the same origin (``maxrange = -1``: whole beams, ``lazy_eval`` and
``discretize`` off; the octomap-python 1.10 wheel is built without OpenMP,
so it runs on one thread). Reported: IoU of our P_i with OctoMap's
occupied leaves, our free leaves OctoMap calls occupied (must be none),
our occluded leaves (O_i minus P_i: behind a point, or crossed by an
invalid pixel's ray) by OctoMap state.

Timings, per frame (medians over frames): ``real_frame_ours_ms`` is what
the fuser does with one replayed depth image as it runs in the diagram:
depth image -> ClassifiedRays and the fusion update (``compute``: the
per-camera sets with the field of view cached, as for a camera fixed on
the robot, then the fusion pass) with the default (tiled) config;
``real_frame_ours_exact_ms`` the same on the exact per-ray path;
``real_frame_octomap_ms`` depth image -> points and OctoMap's insert into
a new tree. Keys without suffix at 0.09 m, ``*_5cm_*`` at 0.05 m.
``real_frame_monitor_ms``: the running monitor diagram per frame
(``closerange replay`` of person.pcd at 30 Hz through the
``real_kinect_replay`` scenario, 0.09 m leaves): playback, robot
self-filter render, close range, fusion, distance and logging.

  python -m closerange.analysis.bench_real_data [--repeats 5]
  python -m closerange.analysis.evidence real_frames real_frame_timing
"""

import argparse
import dataclasses
import os
import statistics
import tempfile
from pathlib import Path

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator

from closerange.analysis.benchutil import median_time, print_table
from closerange.systems.mapping._voxel_raycast import (
    FLAG_INVALID,
    FLAG_OCCLUDED,
    FLAG_POINT,
    FLAG_ROBOT,
    FLAG_VIEW,
)
from closerange.systems.mapping.obstacle_octree import (
    ObstacleOctreeConfig,
    ObstacleOctreeFuser,
    OctreeSensorConfig,
)
from closerange.systems.perception.classified_rays import (
    OBSTACLE,
    ClassifiedRays,
)
from closerange.systems.recording.bag_playback import (
    BagPlayback,
    BagPlaybackConfig,
    PlaybackSensorConfig,
)
from closerange.systems.recording.real_frames import (
    DEPTH_TOPIC,
    depth_rays,
    import_frames,
    unit_pixel_rays,
)

LEAF_SIZES = (0.05, 0.09)
MIN_RANGE = 1e-3  # [m] rays start (almost) at the optical centre
# OctoMap keys: coordinate c is in voxel floor(c / h) (+ 2^15 inside).


def shared_real_dir():
    """``<shared>/data/real`` (CLOSERANGE_SHARED, ../shared, /work/shared)
    or None."""
    root = Path(__file__).resolve().parents[1]
    candidates = []
    if os.environ.get("CLOSERANGE_SHARED"):
        candidates.append(Path(os.environ["CLOSERANGE_SHARED"]))
    candidates += [root.parent / "shared", Path("/work/shared")]
    for c in candidates:
        if (c / "data" / "real").is_dir():
            return c / "data" / "real"
    return None


@dataclasses.dataclass
class RealFrame:
    name: str
    depth: np.ndarray  # (H, W) float32 [m], NaN invalid (as replayed)
    camera_info: object


def replayed_frames(real_dir, work_dir):
    """The four real frames, imported into bags and played back."""
    kinect = Path(real_dir) / "pcl_kinect"
    sources = {
        "person": [kinect / "person.pcd"],
        "grabber": sorted((kinect / "grabber_sequences").glob("*.tiff")),
    }
    frames = []
    for label, paths in sources.items():
        bag, imported = import_frames(paths, Path(work_dir) / f"{label}.mcap")
        config = BagPlaybackConfig(
            sensors=[
                PlaybackSensorConfig(
                    name="kinect",
                    topic=DEPTH_TOPIC,
                    camera_info_topic=DEPTH_TOPIC + "/camera_info",
                )
            ],
            joint_state_topic="",
        )
        playback = BagPlayback(bag, config)
        simulator = Simulator(playback)
        port = playback.GetOutputPort("depth_image_kinect")
        for frame in imported:
            t = (frame.time_ns - playback.origin_ns) * 1e-9
            simulator.AdvanceTo(t + 0.01)
            z = port.Eval(simulator.get_context()).data[:, :, 0].copy()
            name = frame.source.name.replace("_depth.tiff", "")
            frames.append(RealFrame(name, z, frame.camera_info))
    return frames


def comparison_box(points, h):
    lo = np.minimum(points.min(axis=0), 0.0) - h
    hi = np.maximum(points.max(axis=0), 0.0) + h
    return lo, hi


def fuser_for(lo, hi, h, tile_px):
    config = ObstacleOctreeConfig(
        box_min_B=lo.tolist(),
        box_max_B=hi.tolist(),
        leaf_size=h,
        invalid_rays="occluded",
        ray_tile_px=tile_px,
        sensors=[OctreeSensorConfig("kinect", "camera")],
    )
    return ObstacleOctreeFuser(config)


def exact_rays(frame, points_by_pixel, max_range):
    """ClassifiedRays of the frame whose valid rays end exactly at the
    float32 points (directions p / |p|, ranges |p|)."""
    rays = depth_rays(frame.depth, frame.camera_info, MIN_RANGE, max_range, 0)
    valid = rays.classes == OBSTACLE
    p = points_by_pixel
    r = np.linalg.norm(p, axis=1)
    directions = rays.directions_S.copy()
    directions[valid] = p / r[:, None]
    ranges = rays.ranges.copy()
    ranges[valid] = r
    return ClassifiedRays(
        directions,
        ranges,
        rays.classes,
        rays.min_range,
        rays.max_range,
        0.0,
        "kinect",
        rays.image_shape,
    )


def our_flags(fuser, rays):
    """Per-leaf flags of the one camera (exact path), and the grid."""
    context = fuser.CreateDefaultContext()
    fuser.GetInputPort("rays_kinect").FixValue(
        context, AbstractValue.Make(rays)
    )
    fuser.GetInputPort("X_WS_kinect").FixValue(
        context, AbstractValue.Make(RigidTransform())
    )
    tree, _ = fuser.compute(context)
    return tree.sensor_flags[0], tree


def global_keys(grid, flat):
    """Integer voxel keys (i, j, k) = floor(c / h) of our flat indices."""
    ijk = np.stack(np.unravel_index(flat, grid.shape), axis=1)
    offset = np.rint(grid.lo_B / grid.leaf_size).astype(np.int64)
    return ijk + offset


def octomap_leaves(points, h):
    """(occupied keys, free keys) of OctoMap's insertPointCloud of the
    points from the origin, pruned nodes expanded to leaves of size h."""
    import octomap

    tree = octomap.OcTree(h)
    tree.insertPointCloud(points, np.zeros(3), maxrange=-1.0)
    coords, sizes, occupied = [], [], []
    for leaf in tree.begin_leafs():
        coords.append(leaf.getCoordinate())
        sizes.append(leaf.getSize())
        occupied.append(tree.isNodeOccupied(leaf))
    coords = np.asarray(coords, float).reshape(-1, 3)
    sizes = np.asarray(sizes, float)
    occupied = np.asarray(occupied, bool)
    out = []
    for mask in (occupied, ~occupied):
        parts = [np.zeros((0, 3), np.int64)]
        for size in np.unique(sizes[mask]):
            n = int(round(size / h))
            sel = mask & (sizes == size)
            first = np.rint((coords[sel] - size / 2) / h).astype(np.int64)
            grid = np.stack(
                np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1
            ).reshape(-1, 3)
            parts.append((first[:, None, :] + grid[None]).reshape(-1, 3))
        out.append(np.concatenate(parts))
    return tuple(out)


def _codes(keys):
    """Sorted int64 codes of distinct (i, j, k) keys (21 bits per axis),
    for set algebra (np.intersect1d etc. with assume_unique)."""
    k = np.asarray(keys, np.int64).reshape(-1, 3) + 2**20
    return np.sort((k[:, 0] << 42) | (k[:, 1] << 21) | k[:, 2])


def _keys(codes):
    return (
        np.stack(
            [codes >> 42, (codes >> 21) & (2**21 - 1), codes & (2**21 - 1)], 1
        )
        - 2**20
    )


def compare_frame(frame, h):
    """The comparison of one frame at leaf size h (see module doc)."""
    rays0 = depth_rays(frame.depth, frame.camera_info, MIN_RANGE, np.inf, 0)
    valid = rays0.classes == OBSTACLE
    points = rays0.points_S(OBSTACLE).astype(np.float32).astype(np.float64)
    max_range = float(np.linalg.norm(points, axis=1).max()) * 1.001
    rays = exact_rays(frame, points, max_range)
    lo, hi = comparison_box(points, h)
    fuser = fuser_for(lo, hi, h, tile_px=1)
    flags, tree = our_flags(fuser, rays)
    grid = fuser.grid
    P = (flags & FLAG_POINT) != 0
    O = (flags & FLAG_OCCLUDED) != 0
    view = (flags & FLAG_VIEW) != 0
    blocked = (flags & (FLAG_OCCLUDED | FLAG_ROBOT | FLAG_INVALID)) != 0
    F = view & ~blocked
    occluded = O & ~P
    invalid = (flags & FLAG_INVALID) != 0
    om_occ, om_free = octomap_leaves(points, h)
    ours_P = _codes(global_keys(grid, np.flatnonzero(P)))
    theirs_occ, theirs_free = _codes(om_occ), _codes(om_free)
    ours_F = _codes(global_keys(grid, np.flatnonzero(F)))
    occl = _codes(global_keys(grid, np.flatnonzero(occluded)))
    occl_invalid = _codes(
        global_keys(grid, np.flatnonzero(occluded & invalid))
    )
    known = np.concatenate([theirs_occ, theirs_free])  # disjoint
    inside = all(
        np.all((k >= np.rint(grid.lo_B / h)) & (k < np.rint(grid.hi_B / h)))
        for k in (om_occ, om_free)
        if len(k)
    )

    def both(a, b):
        return np.intersect1d(a, b, assume_unique=True)

    return dict(
        frame=frame.name,
        leaf=h,
        points=int(valid.sum()),
        pixels=int(valid.size),
        ours_occupied=len(ours_P),
        octomap_occupied=len(theirs_occ),
        iou=len(both(ours_P, theirs_occ))
        / max(1, len(np.union1d(ours_P, theirs_occ))),
        only_ours=_keys(np.setdiff1d(ours_P, theirs_occ, True)),
        only_octomap=_keys(np.setdiff1d(theirs_occ, ours_P, True)),
        ours_free=len(ours_F),
        free_octomap_occupied=len(both(ours_F, theirs_occ)),
        free_octomap_free=len(both(ours_F, theirs_free)),
        occluded=len(occl),
        occluded_unknown=len(np.setdiff1d(occl, known, True)),
        occluded_octomap_free=len(both(occl, theirs_free)),
        occluded_octomap_occupied=len(both(occl, theirs_occ)),
        occluded_invalid=len(occl_invalid),
        occluded_free_invalid=len(both(occl_invalid, theirs_free)),
        occluded_free_keys=_keys(both(occl, theirs_free)),
        octomap_inside_box=inside,
        rays=rays,
        grid=grid,
        tree=tree,
        points_array=points,
    )


def time_frame(frame, h, repeats):
    """(ours default, ours exact, octomap) median times [s] of one frame."""
    import octomap

    info = frame.camera_info
    unit_rays = unit_pixel_rays(info)  # once per camera, as a system would
    rays0 = depth_rays(frame.depth, info, MIN_RANGE, np.inf, 0)
    points = rays0.points_S(OBSTACLE)
    max_range = float(np.linalg.norm(points, axis=1).max()) * 1.001
    lo, hi = comparison_box(points, h)
    out = []
    for tile_px in (0, 1):
        fuser = fuser_for(lo, hi, h, tile_px)
        context = fuser.CreateDefaultContext()
        fuser.GetInputPort("X_WS_kinect").FixValue(
            context, AbstractValue.Make(RigidTransform())
        )
        port = fuser.GetInputPort("rays_kinect")
        views = [None]  # V_i, kept from frame to frame as the fuser does

        def cycle():
            rays = depth_rays(
                frame.depth, info, MIN_RANGE, max_range, 0, "", unit_rays
            )
            port.FixValue(context, AbstractValue.Make(rays))
            _, views[0] = fuser.compute(context, views[0])

        out.append(median_time(cycle, repeats=repeats, warmup=2))

    def octomap_insert():
        r = depth_rays(
            frame.depth, info, MIN_RANGE, max_range, 0, "", unit_rays
        )
        tree = octomap.OcTree(h)
        tree.insertPointCloud(r.points_S(OBSTACLE), np.zeros(3), maxrange=-1.0)

    out.append(median_time(octomap_insert, repeats=repeats, warmup=1))
    return out


MONITOR_FRAMES = 15  # person.pcd at 30 Hz: 0.5 s of replay


def time_monitor_replay(real, work, repeats=2):
    """[s] per frame of the running monitor diagram (closerange replay
    through ``real_kinect_replay``: playback, self-filter, close range,
    fusion, distance, logging) on person.pcd repeated at 30 Hz; the
    simulator's wall time over the bag, best of ``repeats`` runs (the first
    also compiles and loads)."""
    from closerange.diagrams.recording import replay_scenario
    from closerange.diagrams.scenario import SCENARIO_DIR
    from closerange.systems.recording.real_frames import (
        frame_from_pcd,
        write_frames_bag,
    )

    frame = frame_from_pcd(real / "pcl_kinect" / "person.pcd")
    frames = [
        dataclasses.replace(frame, time_ns=round(k * 1e9 / 30))
        for k in range(MONITOR_FRAMES)
    ]
    bag = write_frames_bag(frames, Path(work) / "person_30hz.mcap")
    playback = SCENARIO_DIR / "playback" / "pcl_kinect.yaml"
    times = []
    for k in range(repeats):
        result = replay_scenario(
            bag,
            "real_kinect_replay",
            Path(work) / f"monitor_{k}",
            playback=playback,
            progress=False,
            plots=False,
        )
        times.append(result.wall_time / MONITOR_FRAMES)
    return min(times)


def run(repeats=5):
    real = shared_real_dir()
    if real is None:
        print("bench_real_data: no ../shared/data/real; skipped")
        return {}
    with tempfile.TemporaryDirectory() as work:
        frames = replayed_frames(real, work)
        monitor = time_monitor_replay(real, work)
    result = {"real_frame_monitor_ms": 1e3 * monitor}
    rows = [
        (
            "real_frame_monitor_ms (0.09 m, whole diagram)",
            1e3 * monitor,
            "",
            "",
        )
    ]
    for h in LEAF_SIZES:
        suffix = "" if h == 0.09 else "_5cm"
        times = [time_frame(f, h, repeats) for f in frames]
        ours, exact, om = (
            statistics.median(t[i] for t in times) for i in range(3)
        )
        result[f"real_frame_ours{suffix}_ms"] = 1e3 * ours
        result[f"real_frame_ours_exact{suffix}_ms"] = 1e3 * exact
        result[f"real_frame_octomap{suffix}_ms"] = 1e3 * om
        ious = [compare_frame(f, h)["iou"] for f in frames]
        result[f"real_frame_iou_min{suffix}"] = min(ious)
        for key in ("ours", "ours_exact", "octomap"):
            k = f"real_frame_{key}{suffix}_ms"
            rows.append((f"{k} ({h} m)", result[k], "", ""))
    print_table(
        "Real Kinect frames (4): our per-camera sets vs OctoMap "
        "insertPointCloud (one thread), medians",
        rows,
    )
    return result


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    run(args.repeats)


# Evidence for docs/recording.md ----------------------------------------------
FIGURE = "real_kinect_octree_vs_octomap.png"


def comparison_table(frames):
    """Markdown table of compare_frame over the frames and leaf sizes."""
    lines = [
        "| frame | leaf [m] | valid pixels | P_i (ours) | OctoMap occupied "
        "| IoU | F_i (ours) | F_i occupied to OctoMap | occluded (ours) "
        "| unknown to OctoMap | free to OctoMap (on invalid rays) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for h in LEAF_SIZES:
        for frame in frames:
            c = compare_frame(frame, h)
            share = c["occluded_unknown"] / max(1, c["occluded"])
            lines.append(
                f"| {c['frame']} | {h} | {c['points']} "
                f"| {c['ours_occupied']} | {c['octomap_occupied']} "
                f"| {c['iou']:.4f} | {c['ours_free']} "
                f"| {c['free_octomap_occupied']} | {c['occluded']} "
                f"| {c['occluded_unknown']} ({100 * share:.0f} %) "
                f"| {c['occluded_octomap_free']} "
                f"({c['occluded_free_invalid']}) |"
            )
    return "\n".join(lines)


def timing_table(results):
    rows = [
        "| key | 0.09 m | 0.05 m |",
        "|---|---|---|",
    ]
    for key, what in (
        ("ours", "ours (default tiled sets + fusion)"),
        ("ours_exact", "ours, exact per-ray sets + fusion"),
        ("octomap", "OctoMap insertPointCloud (one thread)"),
    ):
        a = results.get(f"real_frame_{key}_ms")
        b = results.get(f"real_frame_{key}_5cm_ms")
        if a is None or b is None:
            continue
        rows.append(
            f"| `real_frame_{key}_ms`: {what} | {a:.0f} ms | {b:.0f} ms |"
        )
    monitor = results.get("real_frame_monitor_ms")
    if monitor is not None:
        rows.append(
            "| `real_frame_monitor_ms`: the whole monitor diagram per frame "
            f"(`closerange replay`, `real_kinect_replay`) | {monitor:.0f} ms "
            "| – |"
        )
    return "\n".join(rows)


def write_figure(frames, path, name="person.pcd", h=0.05):
    """The horizontal layer of leaves through the optical axis (y = 0 in
    the camera frame) of a frame: ours (occupied, occluded behind a point
    or on an invalid pixel's ray, free) next to OctoMap's (occupied,
    free)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    frame = next(f for f in frames if f.name == name)
    c = compare_frame(frame, h)
    grid = c["grid"]
    flags = c["tree"].sensor_flags[0].reshape(grid.shape)
    P = (flags & FLAG_POINT) != 0
    O = (flags & FLAG_OCCLUDED) != 0
    invalid = (flags & FLAG_INVALID) != 0
    view = (flags & FLAG_VIEW) != 0
    # Occluded leaves crossed by an invalid pixel's ray are drawn as such
    # (some may also lie behind a point): OctoMap never sees those rays.
    ours = np.zeros(grid.shape, np.uint8)
    ours[view & ~O] = 1
    ours[O & invalid] = 2
    ours[O & ~invalid] = 3
    ours[P] = 4
    om_occ, om_free = octomap_leaves(c["points_array"], h)
    offset = np.rint(grid.lo_B / h).astype(np.int64)
    theirs = np.zeros(grid.shape, np.uint8)
    for keys, label in ((om_free, 1), (om_occ, 4)):
        ijk = keys - offset
        theirs[ijk[:, 0], ijk[:, 1], ijk[:, 2]] = label
    j = int(np.floor((0.0 - grid.lo_B[1]) / h))  # through the optical axis
    y = grid.lo_B[1] + (j + 0.5) * h
    colours = ["white", "#9bd19b", "#c8c8c8", "#f5a623", "#d0021b"]
    cmap = ListedColormap(colours)
    extent = [grid.lo_B[0], grid.hi_B[0], grid.lo_B[2], grid.hi_B[2]]
    fig, axes = plt.subplots(1, 2, figsize=(10, 5.6), sharey=True)
    for ax, labels, title in (
        (axes[0], ours, "closerange: P_i, O_i, F_i"),
        (axes[1], theirs, "OctoMap insertPointCloud"),
    ):
        ax.imshow(
            labels[:, j, :].T,
            origin="lower",
            extent=extent,
            cmap=cmap,
            vmin=0,
            vmax=4,
            interpolation="nearest",
        )
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("x [m] (camera right)")
        ax.plot(0, 0, "k^", ms=8)
    axes[0].set_ylabel("z [m] (camera forward)")
    names = [
        "unknown",
        "free",
        "occluded: on an invalid pixel's ray",
        "occluded: behind a point",
        "occupied",
    ]
    fig.legend(
        handles=[
            Patch(facecolor=col, edgecolor="k", label=n)
            for col, n in zip(colours, names)
        ],
        loc="lower center",
        ncol=5,
        fontsize=8,
    )
    fig.suptitle(
        f"Real Kinect frame {name}: the layer of {h} m leaves at "
        f"y = {y:.2f} m (camera frame, y down)",
        fontsize=11,
    )
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _frames(context):
    """The four real frames, replayed once per evidence run."""

    def replay():
        real = shared_real_dir()
        if real is None:
            from closerange.analysis.evidence import EvidenceError

            raise EvidenceError("needs ../shared/data/real")
        with tempfile.TemporaryDirectory() as work:
            return replayed_frames(real, work)

    return context.cached("real_frames", replay)


def evidence_comparison(context):
    """Evidence producer of block ``real_frames`` (docs/recording.md) and
    its figure."""
    frames = _frames(context)
    context.images.mkdir(parents=True, exist_ok=True)
    write_figure(frames, context.images / FIGURE)
    return comparison_table(frames)


def evidence_timing(context):
    """Evidence producer of block ``real_frame_timing``
    (docs/recording.md), from ``out/bench.json``."""
    from closerange.analysis.timing_tables import provenance

    results = context.bench("bench_real_data")
    return (
        provenance(context, "bench_real_data") + "\n" + timing_table(results)
    )


if __name__ == "__main__":
    main()
