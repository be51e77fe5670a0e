"""The inward covering balls of the link surfaces (reachability) against an
independent reference: dense random points on each shape's surface, drawn
by the Monte Carlo module's own sampler."""

import numpy as np
import pytest
from pydrake.geometry import Box, Capsule, Cylinder, Ellipsoid, Sphere

from closerange.systems.common.surface_sampling import (
    sample_shape_surface,
    shape_covering_radius,
)
from closerange.systems.reachability._link_balls import (
    SURFACE_MAX_BALLS,
    SURFACE_STICK_OUT,
    interior_depth,
    inward_covering_balls,
    link_surface_balls,
)
from tests.reference.reachability_montecarlo import random_surface_points

SHAPES = [
    Box(0.58, 0.38, 0.1),
    Box(0.04, 0.1, 0.035),
    Box(0.3, 0.3, 0.3),
    Cylinder(0.075, 0.11),
    Cylinder(0.025, 0.78),
    Capsule(0.065, 0.2),
    Capsule(0.035, 0.08),
    Sphere(0.058),
    Ellipsoid(0.1, 0.06, 0.04),
]


@pytest.mark.parametrize("shape", SHAPES, ids=lambda s: repr(s))
@pytest.mark.parametrize("spacing", [0.03, 0.015])
def test_inward_balls_cover_every_surface_point(shape, spacing):
    p, n = sample_shape_surface(shape, spacing)
    h = shape_covering_radius(shape, spacing)
    centres, radii = inward_covering_balls(shape, p, n, h)
    y = random_surface_points(shape, 20000, np.random.default_rng(3))
    # Distance from every surface point to the surface of the nearest
    # covering ball (<= 0: inside some ball).
    gap = np.min(
        np.linalg.norm(y[:, None, :] - centres[None], axis=2) - radii[None],
        axis=1,
    )
    assert gap.max() <= 1e-12
    # No ball sticks out further than the plain sample balls (h), and the
    # balls stick out less on average.
    stick_out = radii - interior_depth(shape, centres)
    assert stick_out.max() <= h + 1e-12
    assert stick_out.mean() < h
    assert len(centres) <= len(p)


def test_capsule_and_sphere_balls_sit_on_the_core():
    # A capsule's best depth is its radius: every ball is centred on the
    # axis and sticks out by sqrt(h^2 + R^2) - R ~ h^2 / (2 R) only.
    R, L, spacing = 0.065, 0.2, 0.03
    shape = Capsule(R, L)
    p, n = sample_shape_surface(shape, spacing)
    h = shape_covering_radius(shape, spacing)
    centres, radii = inward_covering_balls(shape, p, n, h)
    assert np.abs(centres[:, :2]).max() < 1e-9
    assert np.all(np.abs(centres[:, 2]) <= L / 2 + 1e-9)
    assert np.allclose(radii, np.hypot(h, R))
    assert np.hypot(h, R) - R < 0.3 * h
    centres, radii = inward_covering_balls(
        Sphere(R), *sample_shape_surface(Sphere(R), spacing), h
    )
    assert len(centres) == 1 and np.allclose(centres, 0)
    assert np.isclose(radii[0], np.hypot(h, R))


def test_interior_depth_matches_brute_force_distance():
    # Depth of interior points = distance to the nearest of many surface
    # points (exact shapes; the ellipsoid's is a lower bound).
    rng = np.random.default_rng(5)
    for shape in SHAPES:
        surface = random_surface_points(shape, 40000, rng)
        q = surface[:200] * rng.uniform(0.0, 0.9, (200, 1))
        brute = np.min(
            np.linalg.norm(q[:, None] - surface[None], axis=2), axis=1
        )
        depth = interior_depth(shape, q)
        assert np.all(depth <= brute + 1e-12)
        if not isinstance(shape, Ellipsoid):
            assert np.allclose(depth, brute, atol=0.006)


def test_stick_out_target_bounds_the_mean_stick_out_and_covers():
    # Per shape, the coarsest spacing whose balls stick out by at most
    # SURFACE_STICK_OUT on average (at the coarsest spacing a thin capsule's
    # balls stick out by about 6 mm), unless that takes more than
    # SURFACE_MAX_BALLS balls: a large box (a mobile base's body) keeps the
    # coarse spacing. The balls always cover every surface point.
    rng = np.random.default_rng(9)
    for shape in (
        Capsule(0.035, 0.135),
        Cylinder(0.0475, 0.07),
        Box(1.2, 0.6, 0.58),
    ):
        centres, radii = link_surface_balls(shape)
        stick_out = radii - interior_depth(shape, centres)
        if len(centres) > SURFACE_MAX_BALLS:
            assert not isinstance(shape, (Capsule, Cylinder))
        else:
            assert stick_out.mean() <= SURFACE_STICK_OUT
        y = random_surface_points(shape, 5000, rng)
        gap = np.min(
            np.linalg.norm(y[:, None] - centres[None], axis=2) - radii[None],
            axis=1,
        )
        assert gap.max() <= 1e-12


@pytest.mark.parametrize("link", [0, 3, 7])
def test_mesh_link_balls_cover_the_convex_hull(link):
    # A Mesh is covered as Drake collides with it (its convex hull): 20 000
    # random points on the hull's faces lie in some ball, and the balls
    # stick out of the hull by at most SURFACE_STICK_OUT on average.
    from pydrake.geometry import Mesh

    from closerange.systems.common.surface_sampling import ConvexPolytope
    from tests.fixtures.third_party_robots import drake_models_dir

    path = (
        drake_models_dir()
        / f"iiwa_description/meshes/iiwa14/collision/link_{link}.obj"
    )
    from scipy.spatial import cKDTree

    mesh = Mesh(str(path))
    centres, radii = link_surface_balls(mesh)
    y = random_surface_points(mesh, 20000, np.random.default_rng(link))
    # The 32 nearest centres first; any point they leave uncovered is
    # checked against every ball.
    distance, index = cKDTree(centres).query(y, k=min(32, len(centres)))
    covered = np.any(distance <= radii[index] + 1e-12, axis=1)
    for point in y[~covered]:
        gap = np.linalg.norm(centres - point, axis=1) - radii
        assert gap.min() <= 1e-12
    hull = ConvexPolytope(mesh)
    stick_out = radii - interior_depth(hull, centres)
    assert stick_out.mean() <= SURFACE_STICK_OUT
