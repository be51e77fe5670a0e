"""ObstacleOctreeFuser against independent brute-force references
(``tests/reference/octree_sets.py``): every ray against every leaf box and
the seed's fusion formula applied literally, on analytic scenes
(``tests/reference/analytic_rays.py``)."""

import copy

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator

from closerange.systems.common.config import ConfigError, load_config
from closerange.systems.mapping import _voxel_raycast as vr
from closerange.systems.mapping.obstacle_octree import (
    FREE,
    OCCLUDED,
    OCCUPIED,
    OUTSIDE,
    SENSOR_MISSING,
    SENSOR_OK,
    SENSOR_STALE,
    LeafGrid,
    ObstacleOctreeConfig,
    ObstacleOctreeFuser,
    OctreeBtWriter,
    OctreeSensorConfig,
)
from closerange.systems.perception.classified_rays import OBSTACLE
from tests.fixtures.side_by_side import run_side_by_side
from tests.reference.analytic_rays import (
    Shape,
    cast,
    laser_directions,
    look_at,
    pinhole_directions,
)
from tests.reference.octree_sets import (
    flag_sets,
    reference_fusion,
    reference_sets,
)


def make_fuser(sensors=(("cam_a", "camera"), ("cam_b", "camera")), **kw):
    # The analytic scene's floor is at z = 0.03, not at floor_z: these tests
    # are about the sets (the floor checks: tests/test_sensor_health.py).
    kw.setdefault("floor_checks", False)
    config = ObstacleOctreeConfig(
        box_min_B=[-1.0, -1.0, 0.0],
        box_max_B=[1.0, 1.0, 1.2],
        leaf_size=kw.pop("leaf_size", 0.1),
        sensors=[OctreeSensorConfig(name=n, kind=k) for n, k in sensors],
        **kw,
    )
    return ObstacleOctreeFuser(config)


SCENE = [
    Shape("plane_z", (0.03,)),  # floor
    Shape("box", ((0.235, -0.265, 0.03), (0.515, 0.125, 0.665))),  # obstacle
    Shape("sphere", ((-0.2, 0.2, 0.6), 0.18), is_robot=True),
    Shape("box", ((-1.6, 1.3, 0.5), (-1.2, 1.6, 1.5))),  # outside box,
    Shape("box", ((2.5, -3, 0), (2.6, 3, 3))),  # far wall
]
X_WA = look_at(np.array([-0.9, -0.85, 1.15]), [0.2, 0.1, 0.3])
X_WB_cam = look_at(np.array([1.4, 1.45, 1.3]), [-0.1, -0.1, 0.3])


def scene_rays(rng, t=0.0, invalid_fraction=0.05, wh=(40, 30)):
    d = pinhole_directions(*wh, 57, 43)
    a = cast(
        SCENE,
        X_WA,
        d,
        0.3,
        3.0,
        t,
        "cam_a",
        wh[::-1],
        invalid_fraction,
        rng=rng,
    )
    b = cast(
        SCENE,
        X_WB_cam,
        d,
        0.3,
        3.0,
        t,
        "cam_b",
        wh[::-1],
        invalid_fraction,
        rng=rng,
    )
    return a, b


def fixed_context(
    fuser,
    rays_by_name,
    X_WS_by_name,
    X_WB=RigidTransform(),
    close_range=None,
    t=0.0,
):
    context = fuser.CreateDefaultContext()
    context.SetTime(t)
    fuser.GetInputPort("X_WB").FixValue(context, X_WB)
    if close_range is not None:
        fuser.GetInputPort("close_range").FixValue(context, close_range)
    for name, rays in rays_by_name.items():
        fuser.GetInputPort(f"rays_{name}").FixValue(context, rays)
        fuser.GetInputPort(f"X_WS_{name}").FixValue(
            context, X_WS_by_name[name]
        )
    return context


def fused(fuser, *args, **kw):
    """The tree of one fusion step on fixed inputs (no V_i carried over)."""
    return fuser.compute(fixed_context(fuser, *args, **kw))[0]


@pytest.mark.parametrize("leaf_size", [0.1, 0.09])
def test_per_sensor_sets_equal_brute_force(leaf_size):
    rng = np.random.default_rng(0)
    fuser = make_fuser(leaf_size=leaf_size)
    # The base is moved and turned in the world: sets live in frame B.
    X_WB = RigidTransform(RotationMatrix.MakeZRotation(0.3), [0.1, -0.05, 0])
    rays = dict(zip(("cam_a", "cam_b"), scene_rays(rng)))
    poses = {"cam_a": X_WB.multiply(X_WA), "cam_b": X_WB.multiply(X_WB_cam)}
    tree = fused(fuser, rays, poses, X_WB)
    n_graze = 0
    for i, name in enumerate(("cam_a", "cam_b")):
        got = flag_sets(tree.sensor_flags[i])
        ref = reference_sets(
            fuser.grid, rays[name], X_WA if i == 0 else X_WB_cam
        )
        for key in ("V", "P", "O", "R", "I"):
            strict, loose = ref[key]
            if key == "O":  # default policy: invalid rays count as occluded
                strict, loose = strict | ref["I"][0], loose | ref["I"][1]
            assert np.all(got[key] >= strict), (name, key, "missed leaves")
            assert np.all(got[key] <= loose), (name, key, "extra leaves")
            n_graze += np.count_nonzero(got[key] != strict)
        assert (
            np.count_nonzero(got["P"]) > 10 and np.count_nonzero(got["R"]) > 10
        )
        # F_i = V_i \ (O_i ∪ R_i) (invalid rays count as occluded).
        F_got = got["V"] & ~(got["O"] | got["R"] | got["I"])
        assert np.all(
            F_got >= ref["V"][0] & ~(ref["O"][1] | ref["R"][1] | ref["I"][1])
        )
        assert np.all(
            F_got <= ref["V"][1] & ~(ref["O"][0] | ref["R"][0] | ref["I"][0])
        )
    # Grazing leaves are a small minority (bounded, counted).
    assert n_graze <= 0.01 * fuser.grid.n_leaves * 10


def test_fusion_equals_formula_and_brute_force_fusion():
    rng = np.random.default_rng(1)
    fuser = make_fuser()
    rays = dict(zip(("cam_a", "cam_b"), scene_rays(rng)))
    poses = {"cam_a": X_WA, "cam_b": X_WB_cam}
    C = rng.random(fuser.grid.n_leaves) < 0.7
    tree = fused(fuser, rays, poses, close_range=C)
    O, occupied, free, observed = reference_fusion(
        tree.sensor_flags, C, [True, True]
    )
    assert np.array_equal(tree.labels >= OCCUPIED, O)
    assert np.array_equal(tree.labels == OCCUPIED, occupied)
    assert np.array_equal(tree.labels == FREE, free)
    assert tree.coverage == pytest.approx(
        np.count_nonzero(C & observed) / np.count_nonzero(C)
    )
    assert tree.n_occupied > 0 and tree.n_occluded > 0
    # Both sensors: the obstacle's shadow from A is partly freed by B.
    only_a = tree.sensor_flags[0] & vr.FLAG_OCCLUDED > 0
    assert np.count_nonzero(only_a & C & ~O) > 0
    # The same fusion of the brute-force sets differs only at grazing leaves.
    ref_flags = []
    for name, X in (("cam_a", X_WA), ("cam_b", X_WB_cam)):
        r = reference_sets(fuser.grid, rays[name], X)
        f = np.zeros(fuser.grid.n_leaves, np.uint8)
        for key, bit in (
            ("V", vr.FLAG_VIEW),
            ("P", vr.FLAG_POINT),
            ("O", vr.FLAG_OCCLUDED),
            ("R", vr.FLAG_ROBOT),
            ("I", vr.FLAG_INVALID),
        ):
            f[r[key][0]] |= bit
        f[r["I"][0]] |= vr.FLAG_OCCLUDED  # default invalid policy
        ref_flags.append(f)
    O_bf = reference_fusion(np.array(ref_flags), C, [True, True])[0]
    n_diff = np.count_nonzero(O_bf != O)
    assert n_diff <= 0.02 * np.count_nonzero(O)


def test_obstacle_outside_box_still_occludes_box_space():
    # A wall just outside the box, between the camera and the box: the box
    # space behind it must be occluded (the seed's "drop points outside the
    # box" would lose this).
    fuser = make_fuser(sensors=(("cam", "camera"),))
    X_WS = look_at(np.array([-1.6, 0.0, 0.6]), [0.0, 0.0, 0.6])
    d = pinhole_directions(16, 12, 30, 20)
    wall = [Shape("box", ((-1.3, -1, 0), (-1.2, 1, 1.2)))]
    rays = cast(wall, X_WS, d, 0.1, 3.0, 0.0, "cam", (12, 16))
    tree = fused(fuser, {"cam": rays}, {"cam": X_WS})
    centre = tree.label_at([[0.0, 0.0, 0.6]])
    assert centre[0] == OCCLUDED
    assert tree.n_occupied == 0


def test_view_cache_reused_for_platform_sensors_and_recomputed_otherwise():
    rng = np.random.default_rng(2)
    fuser = make_fuser()
    rays = dict(zip(("cam_a", "cam_b"), scene_rays(rng)))
    X_WB1 = RigidTransform([0.0, 0.0, 0.0])
    X_WB2 = RigidTransform([0.3, 0.0, 0.0])
    # cam_a on the platform (moves with B), cam_b fixed in the world.
    ctx1 = fixed_context(
        fuser, rays, {"cam_a": X_WB1.multiply(X_WA), "cam_b": X_WB_cam}, X_WB1
    )
    _, memory = fuser.compute(ctx1)
    V_a, V_b = memory.views
    ctx2 = fixed_context(
        fuser, rays, {"cam_a": X_WB2.multiply(X_WA), "cam_b": X_WB_cam}, X_WB2
    )
    tree2, memory2 = fuser.compute(ctx2, memory)
    assert memory2.views[0] is V_a  # reused
    assert memory2.views[1] is not V_b  # recomputed: pose in B changed
    assert memory.views[1] is V_b  # the given views are not changed
    fresh, _ = fuser.compute(ctx2)  # no cache at all
    assert np.array_equal(fresh.labels, tree2.labels)
    assert np.array_equal(fresh.sensor_flags, tree2.sensor_flags)


def test_laser_column_rule():
    fuser = make_fuser(
        sensors=(("cam", "camera"), ("laser", "laser")),
        laser_column_height=1.0,
        floor_z=0.0,
    )
    # A person-like column beside the platform, seen only by the laser, and
    # a table top seen by the camera above the laser plane.
    leg = Shape("cylinder_z", (0.55, -0.45, 0.08, 0.0, 1.7))
    table = Shape("box", ((-0.6, 0.2, 0.70), (0.2, 0.8, 0.75)))
    X_WL = RigidTransform([-0.05, 0.05, 0.25])  # laser at 0.25 m height
    room = [
        Shape("box", ((-3, -3, 0), (3, -2.9, 2))),
        Shape("box", ((-3, 2.9, 0), (3, 3, 2))),
        Shape("box", ((-3, -3, 0), (-2.9, 3, 2))),
        Shape("box", ((2.9, -3, 0), (3, 3, 2))),
    ]
    laser = cast(
        [leg, table] + room,
        X_WL,
        laser_directions(361, 270),
        0.05,
        5.0,
        0.0,
        "laser",
    )
    X_WC = look_at(np.array([-0.5, 0.5, 1.15]), [-0.2, 0.5, 0.0])
    cam = cast(
        [leg, table, Shape("plane_z", (0.01,))],
        X_WC,
        pinhole_directions(40, 30, 57, 43),
        0.3,
        4.0,
        0.0,
        "cam",
        (30, 40),
    )
    tree, _ = fuser.compute(
        fixed_context(
            fuser, {"cam": cam, "laser": laser}, {"cam": X_WC, "laser": X_WL}
        )
    )
    g = fuser.grid
    # The whole column through the leg, floor to 1.0 m, is occupied.
    zs = np.arange(0.05, 1.0, 0.1)
    column = np.column_stack(
        [np.full_like(zs, 0.47), np.full_like(zs, -0.45), zs]
    )
    assert np.all(tree.label_at(column) == OCCUPIED)
    assert tree.label_at([[0.47, -0.45, 1.15]])[0] != OCCUPIED
    # The table top shadow under it (z 0.45 m, out of the laser plane) stays
    # occluded although laser beams pass under the table at 0.25 m.
    assert tree.label_at([[-0.2, 0.5, 0.45]])[0] == OCCLUDED
    laser_free = (tree.sensor_flags[1] & vr.FLAG_VIEW > 0) & ~(
        tree.sensor_flags[1] & (vr.FLAG_OCCLUDED | vr.FLAG_ROBOT) > 0
    )
    k_free = np.unravel_index(np.flatnonzero(laser_free), g.shape)[2]
    assert set(k_free) == {2}  # the beams free only their own plane
    assert tree.label_at([[-0.2, 0.5, 0.25]])[0] == FREE


def test_stale_and_missing_sensors_free_nothing_and_raise_fault():
    rng = np.random.default_rng(3)
    # The rays carry no period: the fuser takes its own (1/30 s), and a
    # frame older than that + stale_margin is stale.
    fuser = make_fuser(stale_margin=0.07)
    a, b = scene_rays(rng, t=0.0)
    poses = {"cam_a": X_WA, "cam_b": X_WB_cam}
    fresh, _ = fuser.compute(
        fixed_context(fuser, {"cam_a": a, "cam_b": b}, poses, t=0.05)
    )
    assert list(fresh.sensor_fault) == [SENSOR_OK, SENSOR_OK]
    # cam_b stale: it frees nothing, so A's shadow is back in full, and its
    # own obstacles are kept (obstacles never vanish because data is old).
    b_old = scene_rays(rng, t=0.0)[1]
    a_new = scene_rays(rng, t=0.3)[0]
    stale, _ = fuser.compute(
        fixed_context(fuser, {"cam_a": a_new, "cam_b": b_old}, poses, t=0.3)
    )
    assert list(stale.sensor_fault) == [SENSOR_OK, SENSOR_STALE]
    # Everything cam_b sees (its V_i) counts as occluded for it now.
    view_b = stale.sensor_flags[1] & vr.FLAG_VIEW > 0
    assert np.all(stale.sensor_flags[1][view_b] & vr.FLAG_OCCLUDED)
    O_ref = reference_fusion(
        stale.sensor_flags, np.ones(fuser.grid.n_leaves, bool), [True, False]
    )[0]
    assert np.array_equal(stale.labels >= OCCUPIED, O_ref)
    assert np.count_nonzero(stale.labels >= OCCUPIED) > np.count_nonzero(
        fresh.labels >= OCCUPIED
    )
    # cam_b missing entirely.
    ctx = fixed_context(fuser, {"cam_a": a}, poses, t=0.05)
    missing, _ = fuser.compute(ctx)
    assert list(missing.sensor_fault) == [SENSOR_OK, SENSOR_MISSING]
    assert not np.any(missing.sensor_flags[1])
    assert missing.close_range_missing


def test_invalid_rays_policy():
    rng = np.random.default_rng(4)
    a, b = scene_rays(rng, invalid_fraction=0.3)
    poses = {"cam_a": X_WA, "cam_b": X_WB_cam}
    rays = {"cam_a": a, "cam_b": b}
    cautious = make_fuser()
    loose = make_fuser(invalid_rays="unobserved")
    t1 = fused(cautious, rays, poses)
    t2 = fused(loose, rays, poses)
    inv = np.any(t1.sensor_flags & vr.FLAG_INVALID > 0, axis=0)
    # Neither policy lets an invalid ray free a leaf of its own sensor.
    for t in (t1, t2):
        for f in t.sensor_flags:
            freed = (f & vr.FLAG_VIEW > 0) & ~(
                f & (vr.FLAG_OCCLUDED | vr.FLAG_ROBOT | vr.FLAG_INVALID) > 0
            )
            assert not np.any(freed & (f & vr.FLAG_INVALID > 0))
    # The cautious default makes more leaves obstacles; all extra ones lie
    # on invalid rays.
    extra = (t1.labels >= OCCUPIED) & ~(t2.labels >= OCCUPIED)
    assert np.count_nonzero(extra) > 0
    assert np.all(inv[extra])
    assert np.all((t2.labels >= OCCUPIED) <= (t1.labels >= OCCUPIED))


def test_check_rays_flags_every_malformed_ray():
    """check_rays (one numba pass) against the rule written with numpy
    masks: a ROBOT/OBSTACLE ray needs a finite range > 0 (an INVALID ray
    may hold anything), and a class above OBSTACLE is unknown."""
    from closerange.systems.mapping.obstacle_octree import check_rays

    rng = np.random.default_rng(11)
    rays = scene_rays(rng)[0]
    check_rays(rays, "cam")  # well formed
    invalid = np.flatnonzero(rays.classes == 0)
    for bad in (np.nan, np.inf, -np.inf, 0.0, -1.0):
        a = scene_rays(np.random.default_rng(11))[0]
        if len(invalid):  # an INVALID ray's range is never read
            a.ranges[invalid[0]] = bad
            check_rays(a, "cam")
        k = np.flatnonzero(a.classes != 0)[-1]  # the last valid ray
        a.ranges[k] = bad
        with pytest.raises(ValueError, match=r"rays_cam: a ROBOT/OBST"):
            check_rays(a, "cam")
    a = scene_rays(np.random.default_rng(11))[0]
    a.classes[-1] = 3
    with pytest.raises(ValueError, match="rays_cam: unknown ray class 3"):
        check_rays(a, "cam")


def test_bad_input_and_config_errors():
    with pytest.raises(ConfigError, match="leaf_size"):
        load_config(ObstacleOctreeConfig, data="leaf_size: 0\n")
    with pytest.raises(ConfigError, match="invalid_rays"):
        load_config(ObstacleOctreeConfig, data="invalid_rays: free\n")
    with pytest.raises(ConfigError, match="unknown_key|unknown"):
        load_config(ObstacleOctreeConfig, data="unknown_key: 1\n")
    with pytest.raises(ConfigError, match="kind"):
        load_config(
            ObstacleOctreeConfig, data="sensors: [{name: a, kind: sonar}]\n"
        )
    fuser = make_fuser(sensors=(("cam", "camera"),))
    rng = np.random.default_rng(5)
    a = scene_rays(rng)[0]
    a.ranges[np.flatnonzero(a.classes == OBSTACLE)[0]] = np.nan
    with pytest.raises(ValueError, match="rays_cam.*range"):
        fused(fuser, {"cam": a}, {"cam": X_WA})
    with pytest.raises(ValueError, match="close_range mask"):
        fuser.compute(
            fixed_context(
                fuser,
                {"cam": scene_rays(rng)[0]},
                {"cam": X_WA},
                close_range=np.ones(7, bool),
            )
        )


def test_label_at_and_reachable_at_close_range():
    rng = np.random.default_rng(6)
    fuser = make_fuser()
    rays = dict(zip(("cam_a", "cam_b"), scene_rays(rng)))

    class HalfSpace:  # reachable where x_W < 0.35
        def reachable_at(self, p_W):
            return p_W[:, 0] < 0.35

    X_WB = RigidTransform([0.05, 0.0, 0.0])
    tree, _ = fuser.compute(
        fixed_context(
            fuser,
            rays,
            {"cam_a": X_WB.multiply(X_WA), "cam_b": X_WB.multiply(X_WB_cam)},
            X_WB,
            close_range=HalfSpace(),
        )
    )
    centres_W = X_WB.multiply(fuser.grid.centres_B().T).T
    assert np.array_equal(tree.in_close_range, centres_W[:, 0] < 0.35)
    labels = tree.label_at(centres_W)
    assert np.array_equal(labels, tree.labels)
    assert np.all(tree.label_at([[5.0, 0, 0]]) == OUTSIDE)
    assert np.all(tree.occupied_centres_W()[:, 0] < 0.35)
    assert not np.any((tree.labels >= OCCUPIED) & ~tree.in_close_range)


def read_bt(path, grid):
    """(obstacle, free) flat leaf indices of a .bt file (OctoMap's reader),
    pruned inner nodes expanded to their leaves."""
    octomap = pytest.importorskip("octomap")
    h = grid.leaf_size
    back = octomap.OcTree(0.1)
    assert back.readBinary(str(path).encode())
    assert back.getResolution() == pytest.approx(h)
    occ, free = [np.zeros((0, 3))], [np.zeros((0, 3))]
    for leaf in back.begin_leafs():
        n = int(round(leaf.getSize() / h))
        offs = (np.arange(n) - (n - 1) / 2) * h
        cells = leaf.getCoordinate() + np.stack(
            np.meshgrid(offs, offs, offs), -1
        ).reshape(-1, 3)
        (occ if back.isNodeOccupied(leaf) else free).append(cells)
    occ, free = np.concatenate(occ), np.concatenate(free)
    return (
        np.sort(grid.flat_index_B(occ)),
        np.sort(grid.flat_index_B(free)),
    )


def test_bt_export_reads_back_with_octomap(tmp_path):
    pytest.importorskip("octomap")
    rng = np.random.default_rng(7)
    fuser = make_fuser(leaf_size=0.05)
    rays = dict(zip(("cam_a", "cam_b"), scene_rays(rng)))
    tree = fused(fuser, rays, {"cam_a": X_WA, "cam_b": X_WB_cam})
    path = tmp_path / "tree.bt"
    tree.write_bt(path)
    occ, free = read_bt(path, fuser.grid)
    assert np.array_equal(occ, np.sort(tree.obstacle_indices()))
    assert np.array_equal(free, tree.indices(FREE))
    assert len(occ) > 0 and len(free) > 0


def test_periodic_update_in_a_diagram():
    from pydrake.systems.analysis import Simulator

    rng = np.random.default_rng(8)
    fuser = make_fuser(update_period=0.1)
    rays = dict(zip(("cam_a", "cam_b"), scene_rays(rng)))
    ctx = fixed_context(fuser, rays, {"cam_a": X_WA, "cam_b": X_WB_cam})
    sim = Simulator(fuser, ctx)
    sim.AdvanceTo(0.05)
    tree = fuser.GetOutputPort("octree").Eval(ctx)
    ref, _ = fuser.compute(ctx)
    assert np.array_equal(tree.labels, ref.labels)
    assert fuser.GetOutputPort("n_occupied").Eval(ctx)[0] == tree.n_occupied
    assert fuser.GetOutputPort("coverage").Eval(ctx)[0] == pytest.approx(
        tree.coverage
    )
    assert np.array_equal(
        fuser.GetOutputPort("sensor_fault").Eval(ctx), [0, 0]
    )


def test_close_range_from_reachability_grid_cells():
    from closerange.systems.mapping.obstacle_octree import close_range_mask
    from closerange.systems.reachability.reachability_grid import (
        ReachabilityGrid,
    )

    rng = np.random.default_rng(9)
    h = 0.09
    grid = LeafGrid([-1, -1, 0], [1, 1, 1.2], h)
    times = np.where(rng.random((30, 30, 20)) < 0.3, 0.2, np.inf)
    reach = ReachabilityGrid(
        resolution=h,
        time_horizon=0.5,
        lower_index=np.array([-14, -14, -2]),
        min_time=times,
    )
    # Same lattice (both anchored at multiples of h): exactly the cells.
    mask, missing = close_range_mask(reach, grid, RigidTransform())
    assert not missing
    assert np.array_equal(mask, reach.reachable_at(grid.centres_B()))
    # Rotated, shifted base, finer leaves: a superset of the centre test
    # (cautious), and no leaf farther than a cell diagonal from a reachable
    # cell centre.
    grid5 = LeafGrid([-1, -1, 0], [1, 1, 1.2], 0.05)
    X_WB = RigidTransform(RotationMatrix.MakeZRotation(0.4), [0.13, -0.2, 0])
    mask5, _ = close_range_mask(reach, grid5, X_WB)
    centres_W = X_WB.multiply(grid5.centres_B().T).T
    assert np.all(mask5 >= reach.reachable_at(centres_W))
    cells, _ = reach.reachable_cells()
    from scipy.spatial import cKDTree

    dist, _ = cKDTree(cells).query(centres_W[mask5])
    assert np.all(dist <= np.sqrt(3) * (h + 0.05) * 1.0 + 1e-9)


def test_held_close_range_is_reused_only_while_grid_and_base_stay():
    """C(t) of a held reachability grid (the same object) read with the
    same X_WB is the previous fusion's mask; a moved base or a new grid
    gives the mask computed afresh (close_range_mask, the reference)."""
    import dataclasses

    from closerange.systems.mapping.obstacle_octree import close_range_mask
    from closerange.systems.reachability.reachability_grid import (
        ReachabilityGrid,
    )

    rng = np.random.default_rng(13)
    reach = ReachabilityGrid(
        resolution=0.09,
        time_horizon=0.5,
        lower_index=np.array([-14, -14, -2]),
        min_time=np.where(rng.random((30, 30, 20)) < 0.3, 0.2, np.inf),
    )
    fuser = make_fuser()
    rays = dict(zip(("cam_a", "cam_b"), scene_rays(rng)))
    poses = {"cam_a": X_WA, "cam_b": X_WB_cam}
    X_WB = RigidTransform(RotationMatrix.MakeZRotation(0.2), [0.1, 0, 0])
    context = fixed_context(fuser, rays, poses, X_WB, close_range=reach)
    t1, memory = fuser.compute(context)
    t2, memory = fuser.compute(context, memory)
    assert t2.in_close_range is t1.in_close_range  # reused
    assert np.array_equal(
        t2.in_close_range, close_range_mask(reach, fuser.grid, X_WB)[0]
    )
    X_WB_moved = RigidTransform(X_WB.rotation(), [0.14, 0, 0])
    fuser.GetInputPort("X_WB").FixValue(context, X_WB_moved)
    t3, memory = fuser.compute(context, memory)
    expected = close_range_mask(reach, fuser.grid, X_WB_moved)[0]
    assert np.array_equal(t3.in_close_range, expected)
    assert not np.array_equal(t3.in_close_range, t2.in_close_range)
    newer = dataclasses.replace(
        reach, min_time=np.where(rng.random((30, 30, 20)) < 0.3, 0.2, np.inf)
    )
    fuser.GetInputPort("close_range").FixValue(context, newer)
    t4, _ = fuser.compute(context, memory)
    expected = close_range_mask(newer, fuser.grid, X_WB_moved)[0]
    assert np.array_equal(t4.in_close_range, expected)
    assert not np.array_equal(t4.in_close_range, t3.in_close_range)


def test_a_frame_read_again_keeps_its_sets(monkeypatch):
    """A frame the previous fusion traced (same time, sequence, rays and
    pose: a laser scan read by the next fusion) is not traced again and
    keeps its flags; a new frame is traced, and every tree equals that of
    a fuser with no memory."""
    import dataclasses

    from closerange.systems.mapping import obstacle_octree

    traced = []
    frame_flags = obstacle_octree._frame_flags

    def counted(sets, rays, *args):
        traced.append(rays.sensor_name)
        return frame_flags(sets, rays, *args)

    monkeypatch.setattr(obstacle_octree, "_frame_flags", counted)
    rng = np.random.default_rng(14)
    a, b = scene_rays(rng)
    fuser = make_fuser()
    poses = {"cam_a": X_WA, "cam_b": X_WB_cam}
    context = fixed_context(fuser, {"cam_a": a, "cam_b": b}, poses, t=0.1)
    t1, memory = fuser.compute(context)
    assert sorted(traced) == ["cam_a", "cam_b"]
    # cam_b delivers a new frame, cam_a's is read again.
    b2 = dataclasses.replace(
        scene_rays(rng, t=0.05)[1], time=0.05, sequence=b.sequence + 1
    )
    fuser.GetInputPort("rays_cam_b").FixValue(context, b2)
    context.SetTime(0.12)
    traced.clear()
    t2, memory = fuser.compute(context, memory)
    assert traced == ["cam_b"]
    fresh = fuser.compute(context)[0]  # no memory: everything traced
    assert np.array_equal(t2.sensor_flags, fresh.sensor_flags)
    assert np.array_equal(t2.sensor_flags[0], t1.sensor_flags[0])


def test_floor_clearance_drops_floor_points_only():
    d = pinhole_directions(30, 20, 50, 40)
    X_WS = look_at(np.array([-0.8, 0.0, 1.0]), [0.3, 0.0, 0.0])
    scene = [
        Shape("plane_z", (0.01,)),
        Shape("box", ((0.1, -0.2, 0.0), (0.3, 0.2, 0.3))),
    ]
    rays = cast(scene, X_WS, d, 0.1, 4.0, 0.0, "cam", (20, 30))
    with_floor = make_fuser(sensors=(("cam", "camera"),))
    no_floor = make_fuser(sensors=(("cam", "camera"),), floor_clearance=0.04)
    t1, _ = with_floor.compute(
        fixed_context(with_floor, {"cam": rays}, {"cam": X_WS})
    )
    t2, _ = no_floor.compute(
        fixed_context(no_floor, {"cam": rays}, {"cam": X_WS})
    )
    z1 = with_floor.grid.centres_B(t1.indices(OCCUPIED))[:, 2]
    z2 = no_floor.grid.centres_B(t2.indices(OCCUPIED))[:, 2]
    assert np.any(z1 < 0.1)  # the floor shows up at k = 0...
    occ2 = no_floor.grid.centres_B(t2.indices(OCCUPIED))
    # ...and is gone with the clearance, except under the box's own points.
    assert np.all(
        (occ2[:, 2] > 0.1) | ((occ2[:, 0] > 0.05) & (occ2[:, 0] < 0.35))
    )
    assert np.count_nonzero(z2 > 0.1) == np.count_nonzero(z1 > 0.1)


def test_parallel_ray_tracing_gives_identical_flags():
    rng = np.random.default_rng(10)
    a = scene_rays(rng, wh=(200, 150))[0]  # > 20000 rays: threaded path
    serial = make_fuser(sensors=(("cam_a", "camera"),))
    threaded = make_fuser(sensors=(("cam_a", "camera"),), ray_threads=2)
    t1 = fused(serial, {"cam_a": a}, {"cam_a": X_WA})
    t2 = fused(threaded, {"cam_a": a}, {"cam_a": X_WA})
    assert np.array_equal(t1.sensor_flags, t2.sensor_flags)
    assert np.array_equal(t1.labels, t2.labels)


def test_sensors_on_threads_give_identical_trees():
    """sensor_threads: 2 runs each sensor's sets on its own thread; the
    trees (flags, labels, faults) equal the serial fuser's, one sensor
    faulted (its pose not finite) among them."""
    rng = np.random.default_rng(12)
    a, b = scene_rays(rng, wh=(120, 90))
    rays = {"cam_a": a, "cam_b": b}
    poses = {"cam_a": X_WA, "cam_b": X_WB_cam}
    serial = make_fuser()
    threaded = make_fuser(sensor_threads=2)
    for pose_b in (X_WB_cam, RigidTransform([np.nan, 0.0, 0.0])):
        poses["cam_b"] = pose_b
        t1 = fused(serial, rays, poses)
        t2 = fused(threaded, rays, poses)
        assert np.array_equal(t1.sensor_flags, t2.sensor_flags)
        assert np.array_equal(t1.labels, t2.labels)
        assert np.array_equal(t1.sensor_fault, t2.sensor_fault)
    assert t1.sensor_fault[1] != 0 and t1.sensor_fault[0] == 0


def test_bad_config_is_refused_by_the_constructor():
    # The unsafe gap: an unknown invalid_rays policy would silently take
    # the less cautious one; a negative margin would flag every frame
    # stale, a zero human speed trust free space forever.
    for field, value in (
        ("invalid_rays", "bogus"),
        ("stale_margin", -1.0),
        ("human_speed", 0.0),
        ("blind_min_share", 1.5),
        ("fault_clear_frames", 0),
        ("leaf_size", 0.0),
        ("ray_tile_px", -2),
        ("sensor_threads", 0),
    ):
        config = ObstacleOctreeConfig(**{field: value})
        with pytest.raises(ConfigError, match=f"{field} = {value!r}"):
            ObstacleOctreeFuser(config)
    config = ObstacleOctreeConfig(
        sensors=[OctreeSensorConfig(name="cam", kind="sonar")]
    )
    with pytest.raises(ConfigError, match="kind = 'sonar'"):
        ObstacleOctreeFuser(config)


@pytest.mark.parametrize("n_sensors", [1, 2, 4])
def test_fusion_kernel_equals_the_formula_on_every_flag_combination(
    n_sensors,
):
    """vr.fuse against the seed's formula applied literally (per sensor,
    j != i) on random flag bytes: every combination of the five bits,
    random close range, stale sensors."""
    rng = np.random.default_rng(30 + n_sensors)
    n = 20000
    flags = rng.integers(0, 32, (n_sensors, n), dtype=np.uint8)
    C = rng.random(n) < 0.6
    for usable in (np.ones(n_sensors, bool), rng.random(n_sensors) < 0.5):
        labels, observed = np.empty(n, np.uint8), np.empty(n, bool)
        free_now = np.empty(n, bool)
        counts = vr.fuse(flags, usable, C, labels, observed, free_now)
        O, occupied, free, observed_ref = reference_fusion(flags, C, usable)
        # free_now: freed by a usable sensor and holding no obstacle point
        # of any sensor, inside and outside C(t).
        S = [f for f in flags]
        freed = np.any(
            [
                (f & vr.FLAG_VIEW > 0)
                & (
                    f & (vr.FLAG_OCCLUDED | vr.FLAG_ROBOT | vr.FLAG_INVALID)
                    == 0
                )
                & u
                for f, u in zip(S, usable)
            ],
            axis=0,
        )
        point = np.any([f & vr.FLAG_POINT > 0 for f in S], axis=0)
        assert np.array_equal(free_now, freed & ~point)
        assert np.array_equal(labels >= OCCUPIED, O)
        assert np.array_equal(labels == OCCUPIED, occupied)
        assert np.array_equal(labels == FREE, free)
        assert np.array_equal(observed, observed_ref)
        assert counts == (
            np.count_nonzero(labels == OCCUPIED),
            np.count_nonzero(labels == OCCLUDED),
            np.count_nonzero(free),
            np.count_nonzero(C),
            np.count_nonzero(C & observed_ref),
        )
        assert np.count_nonzero(labels == OCCLUDED) > 0


def test_tree_is_read_only_so_contexts_can_share_it():
    rng = np.random.default_rng(11)
    fuser = make_fuser()
    rays = dict(zip(("cam_a", "cam_b"), scene_rays(rng)))
    tree = fused(fuser, rays, {"cam_a": X_WA, "cam_b": X_WB_cam})
    assert copy.deepcopy(tree) is tree
    for array in (
        tree.labels,
        tree.in_close_range,
        tree.observed,
        tree.sensor_flags,
        tree.sensor_fault,
        tree.grid.lo_B,
    ):
        with pytest.raises(ValueError, match="read-only"):
            array[0] = 1


def moving_base_diagram(fuser, rng):
    """The fuser fed by a source whose inputs change with every fusion: the
    base B drives along x at a speed that is a numeric parameter of the
    source's context (so two contexts of one diagram differ); cam_a rides on
    the platform (its V_i stays valid in B), cam_b is fixed in the world
    (its V_i is traced anew every step); the frames alternate.
    Exports ``octree``; ``dx(context, value)`` sets the speed."""
    from pydrake.common.value import AbstractValue
    from pydrake.systems.framework import (
        BasicVector,
        DiagramBuilder,
        LeafSystem,
    )

    frames = [
        dict(zip(("cam_a", "cam_b"), scene_rays(rng, t=k * 0.1)))
        for k in range(2)
    ]

    class Source(LeafSystem):
        def __init__(self):
            super().__init__()
            self._dx = self.DeclareNumericParameter(BasicVector([0.05]))
            for name in ("cam_a", "cam_b"):
                self.DeclareAbstractOutputPort(
                    f"rays_{name}",
                    lambda n=name: AbstractValue.Make(frames[0][n]),
                    lambda c, o, n=name: o.set_value(
                        frames[self._k(c) % 2][n]
                    ),
                )
                self.DeclareAbstractOutputPort(
                    f"X_WS_{name}",
                    lambda: AbstractValue.Make(RigidTransform()),
                    lambda c, o, n=name: o.set_value(
                        self._X_WB(c) @ X_WA if n == "cam_a" else X_WB_cam
                    ),
                )
            self.DeclareAbstractOutputPort(
                "X_WB",
                lambda: AbstractValue.Make(RigidTransform()),
                lambda c, o: o.set_value(self._X_WB(c)),
            )

        def _k(self, context):
            return int(np.floor(context.get_time() * 10 + 1e-9))

        def _X_WB(self, context):
            dx = context.get_numeric_parameter(self._dx).GetAtIndex(0)
            return RigidTransform([dx * self._k(context), 0.0, 0.0])

        def set_dx(self, context, dx):
            context.get_mutable_numeric_parameter(self._dx).SetAtIndex(0, dx)

    builder = DiagramBuilder()
    source = builder.AddSystem(Source())
    builder.AddSystem(fuser)
    for name in ("rays_cam_a", "rays_cam_b", "X_WS_cam_a", "X_WS_cam_b"):
        builder.Connect(source.GetOutputPort(name), fuser.GetInputPort(name))
    builder.Connect(source.GetOutputPort("X_WB"), fuser.GetInputPort("X_WB"))
    builder.ExportOutput(fuser.GetOutputPort("octree"), "octree")
    diagram = builder.Build()

    def dx(root_context, value):
        source.set_dx(source.GetMyMutableContextFromRoot(root_context), value)

    return diagram, dx


def test_two_simulators_side_by_side_equal_each_alone():
    """Two contexts of one fuser (different base motions: different V_i
    and trees) advanced in turn give exactly what each gives alone, and so
    does a context cloned mid-run: everything that changes lives in the
    context."""
    rng = np.random.default_rng(12)
    diagram, set_dx = moving_base_diagram(make_fuser(update_period=0.1), rng)

    def read(context):
        tree = diagram.GetOutputPort("octree").Eval(context)
        return tree.time, tree.labels.copy()

    alone = run_side_by_side(
        diagram,
        [lambda c, dx=dx: set_dx(c, dx) for dx in (0.05, -0.08)],
        [0.05, 0.15, 0.25, 0.35, 0.45],
        read,
        clone_after=2,
    )
    # The two motions and the frames really change the trees.
    assert not np.array_equal(alone[0][-1][1], alone[1][-1][1])
    assert not np.array_equal(alone[0][0][1], alone[0][-1][1])


def test_bt_writer_writes_one_file_per_fusion(tmp_path):
    pytest.importorskip("octomap")
    from pydrake.systems.framework import DiagramBuilder

    rng = np.random.default_rng(13)
    fuser = make_fuser(update_period=0.1)
    diagram, _ = moving_base_diagram(fuser, rng)
    builder = DiagramBuilder()
    inner = builder.AddSystem(diagram)
    writer = builder.AddSystem(OctreeBtWriter(tmp_path / "bt", 0.1))
    builder.Connect(
        inner.GetOutputPort("octree"), writer.GetInputPort("octree")
    )
    outer = builder.Build()
    sim = Simulator(outer)
    sim.AdvanceTo(0.28)
    names = sorted(p.name for p in (tmp_path / "bt").iterdir())
    assert names == [
        "octree_0000_0.000.bt",
        "octree_0001_0.100.bt",
        "octree_0002_0.200.bt",
    ]
    tree = inner.GetOutputPort("octree").Eval(
        inner.GetMyContextFromRoot(sim.get_context())
    )
    occ, free = read_bt(tmp_path / "bt" / names[-1], fuser.grid)
    assert np.array_equal(occ, np.sort(tree.obstacle_indices()))
    assert np.array_equal(free, tree.indices(FREE))
