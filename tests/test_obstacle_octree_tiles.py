"""The tiled camera path of the octree fuser against the exact per-ray path.

``ray_tile_px`` > 1 (or the auto default on a dense camera) traces each s×s
pixel tile as one conservative tube per class around the tile's centre ray;
P_i and V_i stay per ray. The claims tested here:

* P_i and V_i equal the per-ray path's (``ray_tile_px: 1``, itself tested
  against the brute-force ray marcher of ``tests/reference/octree_sets.py``
  in ``test_obstacle_octree.py``).
* O_i, R_i and the invalid leaves contain the exact path's (the tiles never
  free a leaf the exact path keeps occluded / robot-hidden / invalid), so
  F_i(tiles) ⊆ F_i(exact) and O(t)(tiles) ⊇ O(t)(exact): zero leaves in the
  unsafe direction.
* Every extra leaf (the cautious direction) touches an exact-set leaf
  (26-neighbourhood): the over-approximation is one boundary layer.
* The same against the brute-force reference itself, and the tube kernel
  against sampled points of its cone.
"""

import numpy as np
import pytest
from scipy.ndimage import binary_dilation

from closerange.systems.common.config import ConfigError, load_config
from closerange.systems.mapping import _voxel_raycast as vr
from closerange.systems.mapping.obstacle_octree import (
    OCCUPIED,
    LeafGrid,
    ObstacleOctreeConfig,
    auto_tile_px,
)
from tests.reference.analytic_rays import (
    cast,
    laser_directions,
    pinhole_directions,
)
from tests.reference.octree_sets import flag_sets, reference_sets
from tests.test_obstacle_octree import (
    SCENE,
    X_WA,
    X_WB_cam,
    fixed_context,
    make_fuser,
)

CUBE = np.ones((3, 3, 3), bool)


def dense_rays(rng, wh, invalid_fraction=0.02):
    d = pinhole_directions(*wh, 57, 43)
    a = cast(
        SCENE,
        X_WA,
        d,
        0.3,
        3.0,
        0.0,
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
        0.0,
        "cam_b",
        wh[::-1],
        invalid_fraction,
        rng=rng,
    )
    return {"cam_a": a, "cam_b": b}


POSES = {"cam_a": X_WA, "cam_b": X_WB_cam}


def both_paths(rays, leaf_size, tile_px, common=None, **kw):
    """(exact tree, tiled tree, tiled fuser, views) of the same inputs;
    ``common``: config fields of both, ``kw``: tile options."""
    common = common or {}
    exact = make_fuser(leaf_size=leaf_size, ray_tile_px=1, **common)
    tiled = make_fuser(
        leaf_size=leaf_size, ray_tile_px=tile_px, **common, **kw
    )
    C = np.ones(exact.grid.n_leaves, bool)
    t_e, _ = exact.compute(fixed_context(exact, rays, POSES, close_range=C))
    t_t, memory = tiled.compute(
        fixed_context(tiled, rays, POSES, close_range=C)
    )
    return t_e, t_t, tiled, memory.views


@pytest.mark.parametrize(
    "leaf_size,tile_px,levels,tight,common",
    [
        (0.1, 0, 0, False, {}),
        (0.05, 0, 0, False, {}),
        (0.1, 0, 3, False, {}),
        (0.05, 4, 3, True, {}),
        (0.1, 16, 1, False, {}),
        (0.1, 0, 0, True, {}),
        # floor points (the scene's floor at z = 0.03) dropped; invalid rays
        # only unobserved
        (
            0.1,
            0,
            0,
            False,
            {"floor_clearance": 0.05, "invalid_rays": "unobserved"},
        ),
    ],
)
def test_tiles_contain_exact_sets_and_add_only_boundary_leaves(
    leaf_size, tile_px, levels, tight, common
):
    rng = np.random.default_rng(20)
    rays = dense_rays(rng, (320, 240))
    t_e, t_t, fuser, views = both_paths(
        rays,
        leaf_size,
        tile_px,
        common,
        ray_tile_levels=levels,
        ray_tile_tight=tight,
    )
    assert all(v.tile_px > 1 for v in views)  # the tiled path ran
    shape = fuser.grid.shape
    for i in range(2):
        ex = flag_sets(t_e.sensor_flags[i])
        ti = flag_sets(t_t.sensor_flags[i])
        assert np.array_equal(ti["V"], ex["V"])
        assert np.array_equal(ti["P"], ex["P"])
        for key in ("O", "R", "I"):
            assert np.count_nonzero(ex[key]) > 20
            assert np.all(ti[key] >= ex[key]), (i, key, "unsafe leaves")
            extra = ti[key] & ~ex[key]
            near = binary_dilation(ex[key].reshape(shape), CUBE).ravel()
            assert not np.any(extra & ~near), (i, key, "extra not adjacent")
            # The boundary layer is at most the shell around the exact set.
            assert np.count_nonzero(extra) <= np.count_nonzero(near & ~ex[key])
        F_e = ex["V"] & ~(ex["O"] | ex["R"] | ex["I"])
        F_t = ti["V"] & ~(ti["O"] | ti["R"] | ti["I"])
        assert np.all(F_t <= F_e)
    # Fused: O(t) grows only at its boundary, the occupied leaves are equal.
    O_e = t_e.labels >= OCCUPIED
    O_t = t_t.labels >= OCCUPIED
    assert np.all(O_t >= O_e)
    assert np.array_equal(t_t.labels == OCCUPIED, t_e.labels == OCCUPIED)
    near = binary_dilation(O_e.reshape(shape), CUBE).ravel()
    assert not np.any(O_t & ~O_e & ~near)


def test_tiles_against_brute_force_ray_marcher():
    rng = np.random.default_rng(21)
    rays = dense_rays(rng, (160, 120), invalid_fraction=0.01)
    tiled = make_fuser(sensors=(("cam_a", "camera"),), ray_tile_px=4)
    tree, memory = tiled.compute(
        fixed_context(tiled, {"cam_a": rays["cam_a"]}, {"cam_a": X_WA})
    )
    assert memory.views[0].tile_px == 4
    got = flag_sets(tree.sensor_flags[0])
    ref = reference_sets(tiled.grid, rays["cam_a"], X_WA)
    shape = tiled.grid.shape
    for key in ("V", "P", "O", "R", "I"):
        strict, loose = ref[key]
        if key == "O":  # default policy: invalid rays count as occluded
            strict, loose = strict | ref["I"][0], loose | ref["I"][1]
        assert np.all(got[key] >= strict), (key, "missed leaves")
        if key in ("V", "P"):
            assert np.all(got[key] <= loose), (key, "extra leaves")
        else:
            extra = got[key] & ~loose
            near = binary_dilation(strict.reshape(shape), CUBE).ravel()
            assert not np.any(extra & ~near), key
            assert np.count_nonzero(extra) <= np.count_nonzero(near & ~strict)


def test_tube_kernel_covers_its_cone():
    """Every leaf holding a point within beta * t + margin of the segment
    point at t is marked, and nothing farther than that plus a leaf's
    diagonal is (sampled reference)."""
    rng = np.random.default_rng(22)
    grid = LeafGrid([-1, -1, 0], [1, 1, 1.2], 0.1)
    h = grid.leaf_size
    for _ in range(30):
        o = rng.uniform([-1.5, -1.5, -0.3], [1.5, 1.5, 1.5])
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        if rng.random() < 0.2:
            d[rng.integers(3)] = 0.0  # axis-parallel cases
            d /= np.linalg.norm(d)
        t0, t1 = sorted(rng.uniform(0.0, 3.0, 2))
        beta = rng.uniform(0.0, 0.06)  # eps(t1) up to 1.8 leaves
        margin = 1e-9
        flags = np.zeros(grid.n_leaves, np.uint8)
        tight = np.zeros(grid.n_leaves, np.uint8)
        ws = np.empty((3, 3, 2))
        vr._walk_tube(
            o,
            d,
            t0,
            t1,
            beta,
            margin,
            grid.lattice,
            flags,
            np.uint8(4),
            False,
            ws,
        )
        vr._walk_tube(
            o,
            d,
            t0,
            t1,
            beta,
            margin,
            grid.lattice,
            tight,
            np.uint8(4),
            True,
            ws,
        )
        assert np.all(tight <= flags)  # tight marks a subset
        t = rng.uniform(t0, t1, 20000)
        u = rng.normal(size=(len(t), 3))
        u *= (
            rng.random(len(t)) ** (1 / 3)
            / np.linalg.norm(u, axis=1)
            * beta
            * t
        )[:, None]
        p = o + d * t[:, None] + u
        idx = grid.flat_index_B(p)
        assert np.all(flags[idx[idx >= 0]] == 4)
        assert np.all(tight[idx[idx >= 0]] == 4)
        marked = grid.centres_B(np.flatnonzero(flags))
        if len(marked):
            # distance of each marked centre to the segment
            w = marked - o
            s = np.clip(w @ d, t0, t1)
            dist = np.linalg.norm(w - s[:, None] * d, axis=1)
            assert np.all(dist <= beta * t1 + np.sqrt(3) * h + 1e-9)


def test_tile_setup_bounds_every_pixel_direction():
    d = pinhole_directions(50, 37, 60, 45)
    for s in (2, 5, 8):
        nt = ((37 + s - 1) // s) * ((50 + s - 1) // s)
        dirs, beta = np.empty((nt, 3)), np.empty(nt)
        vr.tile_setup(d, 37, 50, s, dirs, beta)
        rows, cols = np.divmod(np.arange(len(d)), 50)
        tile = (rows // s) * ((50 + s - 1) // s) + cols // s
        err = np.linalg.norm(d - dirs[tile], axis=1)
        assert np.all(err <= beta[tile] + 1e-15)
        assert np.allclose(np.linalg.norm(dirs, axis=1), 1.0)
        # beta is attained (the max, not a loose bound)
        assert np.allclose([err[tile == m].max() for m in range(nt)], beta)


def test_auto_tile_rule():
    grid = LeafGrid([-1, -1, 0], [1, 1, 1.2], 0.05)
    p = np.array([-0.9, -0.85, 1.15])
    d = pinhole_directions(640, 480, 57, 43).reshape(480, 640, 3)
    alpha = max(
        np.linalg.norm(np.diff(d, axis=0), axis=2).max(),
        np.linalg.norm(np.diff(d, axis=1), axis=2).max(),
    )
    # the largest pixel angle of a pinhole: at the centre, 2 tan(fov/2) / W
    assert alpha == pytest.approx(2 * np.tan(np.radians(28.5)) / 640, rel=1e-3)
    corners = (
        np.array(np.meshgrid(*zip(grid.lo_B, grid.hi_B))).reshape(3, -1).T
    )
    for max_range, spacing in ((3.0, 1.0), (10.0, 1.0), (3.0, 0.5)):
        s = auto_tile_px(d, p, grid, max_range, spacing)
        R = min(max_range, np.linalg.norm(corners - p, axis=1).max())
        assert s * alpha * R <= spacing * 0.05 < (s + 1) * alpha * R
    # Sparse cameras and lasers stay on the exact path.
    sparse = pinhole_directions(40, 30, 57, 43).reshape(30, 40, 3)
    assert auto_tile_px(sparse, p, grid, 3.0, 1.0) == 1
    fuser = make_fuser(sensors=(("laser", "laser"), ("cam", "camera")))
    laser = cast(SCENE, X_WA, laser_directions(541, 270), 0.05, 3.0)
    assert fuser._sensors[0].tile_px(laser, X_WA) == 1
    rng = np.random.default_rng(3)
    cam = dense_rays(rng, (640, 480))["cam_a"]
    assert fuser._sensors[1].tile_px(cam, X_WA) > 1
    with pytest.raises(ConfigError, match="ray_tile_px"):
        load_config(ObstacleOctreeConfig, data="ray_tile_px: -1\n")
    with pytest.raises(ConfigError, match="ray_tile_spacing"):
        load_config(ObstacleOctreeConfig, data="ray_tile_spacing: 0\n")
    with pytest.raises(ConfigError, match="ray_tile_levels"):
        load_config(ObstacleOctreeConfig, data="ray_tile_levels: -1\n")


def test_threaded_tiles_give_identical_flags():
    rng = np.random.default_rng(23)
    a = dense_rays(rng, (320, 240))["cam_a"]
    serial = make_fuser(sensors=(("cam_a", "camera"),), ray_tile_px=2)
    threaded = make_fuser(
        sensors=(("cam_a", "camera"),), ray_tile_px=2, ray_threads=2
    )
    t1, v1 = serial.compute(
        fixed_context(serial, {"cam_a": a}, {"cam_a": X_WA})
    )
    t2, v2 = threaded.compute(
        fixed_context(threaded, {"cam_a": a}, {"cam_a": X_WA})
    )
    assert v1.views[0].tile_px == v2.views[0].tile_px == 2
    assert len(v2.views[0].tiles.beta) >= 4000  # the threaded kernel ran
    assert np.array_equal(t1.sensor_flags, t2.sensor_flags)
