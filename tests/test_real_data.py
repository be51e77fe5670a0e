"""Real data through the recording path: PCL's Kinect frames imported into
bags and replayed, our per-camera sets against OctoMap's insertPointCloud
of the same points, and OctoMap's map of building FR-079 as a static
obstacle map whose distance to a robot equals brute force.

Needs ``../shared/data/real`` (skips with the reason where it is absent).
"""

import glob

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    Box,
    Capsule,
    Cylinder,
    GeometryInstance,
    ProximityProperties,
    Sphere,
)
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import DiagramBuilder

from closerange.analysis import bench_real_data as brd
from closerange.diagrams.cli import main as cli_main
from closerange.systems.distance.obstacle_distance import ObstacleDistance
from closerange.systems.recording.pcd import (
    PcdError,
    lzf_decompress,
    read_pcd,
)
from closerange.systems.recording.real_frames import (
    fit_intrinsics,
    frames_from_depth_images,
)
from closerange.systems.recording.static_map import (
    LeafSet,
    obstacle_map_from_bt,
)
from tests.fixtures.third_party_robots import (
    UR3E_CYLINDERS_URDF,
    drake_models_parser,
    shared_data_dir,
)


def real_dir():
    path = shared_data_dir() / "real"
    if not (path / "pcl_kinect" / "person.pcd").is_file():
        pytest.skip(f"no pcl_kinect/person.pcd in {path}")
    return path


@pytest.fixture(scope="module")
def frames(tmp_path_factory):
    return brd.replayed_frames(real_dir(), tmp_path_factory.mktemp("real"))


# The decoder and the importers ----------------------------------------------
def test_lzf_literals_and_overlapping_back_references():
    # "abc" as a literal run (control 2: 3 bytes), then a back reference,
    # control (4 << 5) | 0 and 2: length 4 + 2 = 6 at distance 2 + 1 = 3,
    # which overlaps the bytes it writes: "abc" + "abcabc".
    data = bytes([2]) + b"abc" + bytes([(4 << 5) | 0, 2])
    assert lzf_decompress(data, 9).tobytes() == b"abcabcabc"
    # Length field 7 continues in the next byte: 7 + 3 + 2 = 12 bytes at
    # distance 1 (a run of the last byte).
    data = bytes([0]) + b"x" + bytes([7 << 5, 3, 0])
    assert lzf_decompress(data, 13).tobytes() == b"x" * 13
    with pytest.raises(ValueError, match="corrupt"):
        lzf_decompress(bytes([(1 << 5) | 0, 9]), 3)  # refers before start


def test_ascii_and_binary_pcd(tmp_path):
    header = (
        "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
        "WIDTH 2\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\n"
    )
    pts = np.array([[1.0, 2.0, 3.0], [-0.5, np.nan, 4.25]], np.float32)
    (tmp_path / "a.pcd").write_text(
        header + "DATA ascii\n1 2 3\n-0.5 nan 4.25\n"
    )
    (tmp_path / "b.pcd").write_bytes(
        (header + "DATA binary\n").encode() + pts.tobytes()
    )
    # binary_compressed: field after field, here as one literal LZF run.
    soa = pts.T.copy().tobytes()
    lzf = bytes([len(soa) - 1]) + soa
    (tmp_path / "c.pcd").write_bytes(
        (header + "DATA binary_compressed\n").encode()
        + np.array([len(lzf), len(soa)], "<u4").tobytes()
        + lzf
    )
    for name in "abc":
        cloud = read_pcd(tmp_path / f"{name}.pcd")
        assert np.array_equal(cloud.xyz(), pts.astype(float), equal_nan=True)
    (tmp_path / "d.pcd").write_bytes(
        (header + "DATA binary\n").encode() + pts.tobytes()[:-4]
    )
    with pytest.raises(PcdError, match=r"d.pcd: 20 data bytes, expected 24"):
        read_pcd(tmp_path / "d.pcd")


def test_person_pcd_is_an_organised_kinect_frame():
    cloud = read_pcd(real_dir() / "pcl_kinect" / "person.pcd")
    assert (cloud.width, cloud.height) == (640, 480)
    xyz = cloud.xyz().reshape(480, 640, 3)
    # Every decoded point projects back to its own pixel through one
    # pinhole: a single wrong byte of the LZF stream would break this.
    # The fit gives the OpenNI values the README quotes.
    (fx, fy, cx, cy), residual = fit_intrinsics(xyz)
    assert residual < 1e-3  # [px] float32 x / z
    assert np.allclose([fx, fy, cx, cy], [525, 525, 319.5, 239.5], atol=1e-4)
    z = xyz[..., 2]
    valid = np.isfinite(z)
    assert 0.7 < valid.mean() < 0.85
    assert 0.6 < z[valid].min() and z[valid].max() < 3.8


def test_grabber_tiffs_import_with_their_xml(tmp_path):
    paths = glob.glob(
        str(real_dir() / "pcl_kinect" / "grabber_sequences" / "*.tiff")
    )
    frames = frames_from_depth_images(paths)
    assert len(frames) == 3
    info = frames[0].camera_info
    assert (info.focal_x(), info.center_x(), info.center_y()) == (
        525,
        320,
        240,
    )
    # About 0.25 s apart, as the file names say.
    dt = np.diff([f.time_ns for f in frames]) * 1e-9
    assert np.allclose(dt, [0.254471, 0.263712], atol=1e-9)
    for f in frames:
        assert np.array_equal(
            np.isnan(f.depth), f.raw_mm == 0
        ) and np.allclose(f.depth[f.raw_mm > 0], f.raw_mm[f.raw_mm > 0] * 1e-3)


def test_replayed_frames_equal_the_files(frames):
    """import -> bag -> BagPlayback gives the files' depth bit for bit."""
    kinect = real_dir() / "pcl_kinect"
    pcd = read_pcd(kinect / "person.pcd").xyz()[:, 2].reshape(480, 640)
    assert frames[0].name == "person.pcd"
    assert np.array_equal(
        frames[0].depth, pcd.astype(np.float32), equal_nan=True
    )
    tiffs = frames_from_depth_images(
        glob.glob(str(kinect / "grabber_sequences" / "*.tiff"))
    )
    for replayed, original in zip(frames[1:], tiffs):
        assert np.array_equal(replayed.depth, original.depth, equal_nan=True)


def test_closerange_import_writes_a_bag(tmp_path, capsys):
    pcd = real_dir() / "pcl_kinect" / "person.pcd"
    assert cli_main(["import", str(pcd), "--out", str(tmp_path / "p")]) == 0
    assert "640x480 (fx 525, fy 525, cx 319.5, cy 239.5 px)" in (
        capsys.readouterr().out
    )
    assert (tmp_path / "p" / "metadata.yaml").is_file()
    bad = tmp_path / "bad.pcd"
    bad.write_text("VERSION 0.7\nFIELDS x\n")
    assert cli_main(["import", str(bad), "--out", str(tmp_path / "q")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("closerange import:") and "DATA" in err
    assert len(err.splitlines()) == 1


def test_a_real_frame_replays_through_the_monitor(tmp_path, capsys):
    """closerange import person.pcd, then closerange replay through the
    shipped real_kinect_replay scenario: the one frame (no joint states:
    the robot held at its first keyframe) feeds the monitor's octree for
    the scenario's 0.2 s, healthy and held (younger than one period +
    the scenario's stale_margin)."""
    from closerange.diagrams.scenario import SCENARIO_DIR, load_scenario

    pcd = real_dir() / "pcl_kinect" / "person.pcd"
    bag = tmp_path / "person.mcap"
    assert cli_main(["import", str(pcd), "--out", str(bag)]) == 0
    playback = str(SCENARIO_DIR / "playback" / "pcl_kinect.yaml")
    out = tmp_path / "replay"
    args = ["replay", str(tmp_path / "person"), "--scenario"]
    args += ["real_kinect_replay", "--playback", playback]
    assert cli_main([*args, "--out", str(out), "--quiet"]) == 0
    log = dict(np.load(out / "log.npz"))
    assert (out / "replay.html").is_file()
    _, scenario = load_scenario("real_kinect_replay")
    assert log["t"][-1] == pytest.approx(scenario.duration)
    # Sample 0 precedes the first fusion (missing); then the frame is in.
    assert np.all(log["sensor_fault"][1:] == 0)
    occupied = log["n_occupied"][1:, 0]
    assert occupied[0] > 100 and np.all(occupied == occupied[0])
    assert np.all(log["q_robot"] == log["q_robot"][0])
    # The person, not in the bag, stands at its first keyframe (its planar
    # joints x, y, yaw come first in the human model), not at the origin.
    first = scenario.human_motion.keyframes[0].positions
    xy_yaw = [first["human_x"], first["human_y"], first["human_yaw"]]
    assert np.all(log["q_human"][:, :3] == xy_yaw)
    assert np.all(np.isfinite(log["min_distance"][1:]))
    # The grabber frames' OpenNI .xml puts the principal point at (320,
    # 240), half a pixel from the scenario camera's centre: refused, with
    # the topic, the time and both intrinsics on one line.
    tiffs = sorted(glob.glob(str(pcd.parent / "grabber_sequences/*.tiff")))
    assert cli_main(["import", *tiffs, "--out", str(tmp_path / "g")]) == 0
    capsys.readouterr()
    args[1] = str(tmp_path / "g")
    assert cli_main([*args, "--out", str(tmp_path / "x"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "/camera/depth/image/camera_info at t = " in err
    assert "320.0" in err and "319.5" in err
    # With their principal point in the camera's config they replay: each
    # of the three frames reaches the octree, healthy.
    args[3] = "real_kinect_grabber_replay"
    out = tmp_path / "grabber"
    assert cli_main([*args, "--out", str(out), "--quiet"]) == 0
    log = dict(np.load(out / "log.npz"))
    assert np.all(log["sensor_fault"][1:] == 0)
    occupied = log["n_occupied"][1:, 0]
    assert np.all(occupied > 100) and len(np.unique(occupied)) >= 2


# Our sets against OctoMap's -------------------------------------------------
@pytest.mark.parametrize("leaf", brd.LEAF_SIZES)
def test_our_sets_against_octomap_on_real_frames(frames, leaf):
    pytest.importorskip("octomap")
    for frame in frames:
        c = brd.compare_frame(frame, leaf)
        assert c["octomap_inside_box"]
        # P_i is exactly OctoMap's occupied set: both get the same float32
        # points and put each in the leaf floor(p / h) (OctoMap's keys).
        assert len(c["only_ours"]) == 0 and len(c["only_octomap"]) == 0
        assert c["iou"] == 1.0 and c["ours_occupied"] > 300
        # Our free leaves are free to OctoMap too (never occupied).
        assert c["free_octomap_occupied"] == 0
        assert c["free_octomap_free"] == c["ours_free"] > 100
        # Occluded leaves (behind a point, or on an invalid pixel's ray)
        # are never occupied for OctoMap; most are unknown to it.
        assert c["occluded_octomap_occupied"] == 0
        assert c["occluded_unknown"] > 0.7 * c["occluded"]
        _check_occluded_but_octomap_free(c, leaf)


def _check_occluded_but_octomap_free(c, leaf, samples=12, eps=1e-6):
    """The occluded leaves OctoMap calls free: by brute force over every
    ray (slab test against the leaf box), each is crossed by some ray in
    front of its point (why OctoMap frees it) and lies behind some point
    or on an invalid pixel's ray (why we keep it occluded): partly hidden
    leaves at depth edges, kept as obstacles (cautious). The box is grown
    by ``eps`` = 1 um: OctoMap walks its rays in float32 (1e-7 relative,
    0.4 um at 4 m) and frees the odd leaf (0-6 per frame) whose edge a ray
    only grazes."""
    keys = np.array(c["occluded_free_keys"]).reshape(-1, 3)
    assert len(keys) > 0
    rays = c["rays"]
    pick = np.random.default_rng(0).choice(
        len(keys), min(samples, len(keys)), replace=False
    )
    d = rays.directions_S
    valid = rays.classes != 0
    r = np.where(valid, rays.ranges, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
    for key in keys[pick]:
        lo, hi = key * leaf - eps, (key + 1) * leaf + eps
        t0 = np.where(np.isfinite(inv), lo * inv, -np.inf)
        t1 = np.where(np.isfinite(inv), hi * inv, np.inf)
        t_in = np.minimum(t0, t1).max(axis=1)
        t_out = np.maximum(t0, t1).min(axis=1)
        hits = t_in < t_out
        in_front = hits & valid & (t_in < r)
        behind = hits & valid & (t_out > r) & (t_in < rays.max_range)
        invalid_ray = hits & ~valid & (t_in < rays.max_range)
        assert np.any(in_front), key
        assert np.any(behind | invalid_ray), key


# The building map as a static obstacle map ----------------------------------
def _bounding_radius(shape):
    if isinstance(shape, Sphere):
        return shape.radius()
    if isinstance(shape, Cylinder):
        return float(np.hypot(shape.radius(), shape.length() / 2))
    if isinstance(shape, Capsule):
        return shape.radius() + shape.length() / 2
    if isinstance(shape, Box):
        return float(
            np.linalg.norm([shape.width(), shape.depth(), shape.height()]) / 2
        )
    raise TypeError(shape)


def _ur3e_with_boxes(X_WBase, q, centres, h):
    """A UR3e welded at X_WBase with positions q, and a box of edge h
    (anchored, proximity role) at each centre."""
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    (ur,) = drake_models_parser(plant).AddModels(url=UR3E_CYLINDERS_URDF)
    plant.WeldFrames(
        plant.world_frame(), plant.GetFrameByName("ur_base_link", ur), X_WBase
    )
    plant.Finalize()
    robot = [
        g
        for b in plant.GetBodyIndices(ur)
        for g in plant.GetCollisionGeometriesForBody(plant.get_body(b))
    ]
    # Registered on SceneGraph directly: the plant would declare collision
    # filters among its world geometries (quadratic in the box count).
    source = plant.get_source_id()
    boxes = []
    for k, c in enumerate(centres):
        gid = scene_graph.RegisterAnchoredGeometry(
            source, GeometryInstance(RigidTransform(c), Box(h, h, h), f"{k}")
        )
        scene_graph.AssignRole(source, gid, ProximityProperties())
        boxes.append(gid)
    distance = builder.AddSystem(
        ObstacleDistance(plant, scene_graph.model_inspector(), [ur])
    )
    builder.Connect(
        scene_graph.get_query_output_port(),
        distance.GetInputPort("query_object"),
    )
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant.SetPositions(plant.GetMyContextFromRoot(context), ur, q)
    query = scene_graph.get_query_output_port().Eval(
        scene_graph.GetMyContextFromRoot(context)
    )
    return (
        distance,
        distance.GetMyContextFromRoot(context),
        query,
        robot,
        boxes,
    )


def test_building_map_distance_equals_brute_force():
    from scipy.spatial import cKDTree

    pytest.importorskip("octomap")
    bt = real_dir() / "octomap" / "geb079.bt"
    tree = obstacle_map_from_bt(bt)
    h = tree.grid.leaf_size
    assert h == pytest.approx(0.08)
    # 137 745 leaves + 5 983 nodes of 8 + 1 of 64, read by octomap-python.
    assert tree.grid.n_leaves == 137745 + 8 * 5983 + 64
    centres = tree.grid.centres_B()
    nearest = cKDTree(centres)
    rng = np.random.default_rng(7)
    # [m] Brute force covers every leaf within D of the robot (SceneGraph
    # registration grows quadratically with the boxes: keep them few).
    D = 0.5
    checked = 0
    while checked < 3:
        # A UR3e on a 0.5 m pedestal, 0.3-0.5 m from the nearest leaf.
        p = np.array([*rng.uniform([-7.5, -7.0], [30.5, 7.0]), 0.5])
        if not 0.3 < nearest.query(p)[0] < 0.5:
            continue
        X_WBase = RigidTransform(RollPitchYaw(0, 0, rng.uniform(-3, 3)), p)
        q = rng.uniform(-2.0, 2.0, 6)
        # The robot alone first: its geometry poses select the leaves
        # within D + (geometry bounding radius) + (leaf half diagonal).
        _, _, query, robot, _ = _ur3e_with_boxes(X_WBase, q, [], h)
        inspector = query.inspector()
        near = set()
        for gid in robot:
            reach = _bounding_radius(inspector.GetShape(gid))
            near |= set(
                nearest.query_ball_point(
                    query.GetPoseInWorld(gid).translation(),
                    reach + D + h * np.sqrt(3) / 2,
                )
            )
        near = sorted(near)
        distance, context, query, robot, boxes = _ur3e_with_boxes(
            X_WBase, q, centres[near], h
        )
        distance.GetInputPort("octree").FixValue(
            context, AbstractValue.Make(tree)
        )
        ours = distance.GetOutputPort("min_distance").Eval(context)[0]
        robot_set, box_set = set(robot), set(boxes)
        brute = min(
            (
                pair.distance
                for pair in query.ComputeSignedDistancePairwiseClosestPoints(D)
                if {pair.id_A, pair.id_B} & robot_set
                and {pair.id_A, pair.id_B} & box_set
            ),
            default=np.inf,
        )
        if not brute < D:
            continue  # the arm points away: inconclusive, place again
        # brute < D: no leaf outside the candidates can be nearer.
        assert abs(ours - brute) < 1e-3  # the bound (GJK: ~1e-7)
        checked += 1


def test_leaf_set_lookup():
    keys = np.array([[0, 0, 0], [-3, 2, 1], [5, -1, 7]])
    leaves = LeafSet(keys, 0.1)
    p = (np.array([[-3, 2, 1], [5, -1, 7], [1, 1, 1]]) + 0.5) * 0.1
    found = leaves.flat_index_B(p)
    assert found[2] == -1
    assert np.allclose(leaves.centres_B(found[:2]), p[:2])


@pytest.mark.parametrize("h", [0.05, 0.13])
def test_any_bt_at_any_resolution_loads_its_occupied_voxels(tmp_path, h):
    """A map written by OctoMap itself at resolution h: scattered occupied
    and free voxels plus a 4x4x4 occupied block, which OctoMap prunes into
    one node of 4 leaves a side. The loaded map's leaves are exactly the
    occupied voxels (the block expanded), none of the free ones."""
    octomap = pytest.importorskip("octomap")
    rng = np.random.default_rng(1)
    block = np.stack(
        np.meshgrid(*[np.arange(4)] * 3, indexing="ij"), axis=-1
    ).reshape(-1, 3) + [8, -12, 4]  # aligned on 4: one pruned node
    occupied = np.unique(
        np.vstack([rng.integers(-40, 40, (60, 3)), block]), axis=0
    )
    free = rng.integers(-40, 40, (60, 3))
    free = free[~(free[:, None, :] == occupied[None]).all(-1).any(-1)]
    tree = octomap.OcTree(h)
    for keys, hit in ((occupied, True), (free, False)):
        for key in keys:
            for _ in range(12):  # to the clamping bound: equal children
                tree.updateNode(((key + 0.5) * h).astype(float), hit)
    tree.updateInnerOccupancy()
    sizes = {round(leaf.getSize() / h) for leaf in tree.begin_leafs()}
    assert sizes == {1, 4}  # the block is one pruned node
    path = tmp_path / "map.bt"
    assert tree.writeBinary(str(path).encode())
    static = obstacle_map_from_bt(path)
    assert static.grid.leaf_size == pytest.approx(h)
    loaded = static.grid.centres_B()
    expected = (occupied + 0.5) * h
    assert len(loaded) == len(occupied)
    assert np.all(static.grid.flat_index_B(expected) >= 0)
    assert np.all(static.grid.flat_index_B((free + 0.5) * h) == -1)
