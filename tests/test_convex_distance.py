"""The per-body distance kernel (core lower bounds, closed-form capsules,
GJK on primitives and convex polytopes) against brute force: every
(geometry, leaf) pair measured by GJK (``shape_aabb_distance``, itself
tested against Drake's signed distance in test_obstacle_distance.py),
without any pruning. Both are exact up to GJK's duality gap
(GJK_TOLERANCE = 1e-8 m per value), so per-body minima must agree to
1e-7 m; the witness points must realise the reported distance.
"""

import numpy as np
import pytest
from pydrake.math import RollPitchYaw, RotationMatrix
from scipy.spatial import ConvexHull

from closerange.systems.distance import _convex_distance as cd

TOL = 1e-7


def _random_rotation(rng):
    return RotationMatrix(RollPitchYaw(rng.uniform(-3, 3, 3))).matrix()


def _random_geometry(rng):
    """(kind, params, vertices): a primitive or a random convex polytope
    (the hull of random points, centred on its box as ObstacleDistance
    centres a mesh's hull)."""
    kind = int(rng.integers(0, 6))
    vertices = np.zeros((0, 3))
    if kind == cd.SHAPE_POLYTOPE:
        points = rng.normal(size=(40, 3)) * rng.uniform(0.02, 0.3, 3)
        vertices = points[ConvexHull(points).vertices]
        lo, hi = vertices.min(axis=0), vertices.max(axis=0)
        vertices = vertices - 0.5 * (lo + hi)
        return kind, tuple(0.5 * (hi - lo)), vertices
    if kind == cd.SHAPE_SPHERE:
        params = (rng.uniform(0.02, 0.2), 0.0, 0.0)
    elif kind in (cd.SHAPE_CAPSULE, cd.SHAPE_CYLINDER):
        params = (rng.uniform(0.02, 0.15), rng.uniform(0.0, 0.5), 0.0)
    else:
        params = tuple(rng.uniform(0.02, 0.6, 3))
    return kind, params, vertices


def test_segment_aabb_distance_against_gjk_and_sampling():
    rng = np.random.default_rng(11)
    for trial in range(400):
        a, b = rng.uniform(-1, 1, (2, 3))
        if trial % 10 == 0:
            b = a.copy()  # degenerate: a point
        if trial % 10 == 1:
            b = a + [0.0, 0.0, 0.5]  # axis-parallel
        c = rng.uniform(-0.5, 0.5, 3)
        e = rng.uniform(0.01, 0.4, 3)
        d, pS, pB = cd.segment_aabb_distance(a, b, c, e)
        # GJK on the segment (a capsule's core) as the independent value.
        p = (a + b) / 2
        axis = b - a
        L = np.linalg.norm(axis) / 2
        R = np.eye(3)
        if L > 0:
            z = axis / (2 * L)
            x = np.cross(z, [1.0, 0, 0] if abs(z[0]) < 0.9 else [0, 1.0, 0])
            x /= np.linalg.norm(x)
            R = np.column_stack([x, np.cross(z, x), z])
        d_gjk = cd.gjk_shape_aabb(
            cd.SHAPE_CAPSULE,
            np.array([0.0, L, 0.0]),
            R,
            p,
            c,
            e,
            np.zeros((0, 3)),
        )[0]
        assert d == pytest.approx(d_gjk, abs=TOL)
        # Dense samples of the segment: an upper bound within the step.
        t = np.linspace(0, 1, 4001)[:, None]
        q = a + t * (b - a)
        sampled = np.linalg.norm(q - np.clip(q, c - e, c + e), axis=1).min()
        assert d <= sampled + 1e-12
        assert d >= sampled - np.linalg.norm(b - a) / 4000 - 1e-12
        # Witnesses: on the segment, in the box, as far apart as d.
        assert np.linalg.norm(pS - pB) == pytest.approx(d, abs=1e-12)
        assert np.all(np.abs(pB - c) <= e + 1e-12)
        s = np.clip((pS - a) @ (b - a) / max((b - a) @ (b - a), 1e-300), 0, 1)
        assert np.linalg.norm(a + s * (b - a) - pS) <= 1e-9


def _random_problem(rng, n_bodies, M, half, spread):
    kinds, params, Rs, ps, owner, vertices = [], [], [], [], [], []
    for k in range(n_bodies):
        n_g = int(rng.integers(0, 4))  # bodies without geometry too
        for _ in range(n_g):
            kind, prm, verts = _random_geometry(rng)
            kinds.append(kind)
            params.append(prm)
            vertices.append(verts)
            Rs.append(_random_rotation(rng))
            ps.append(rng.uniform(-spread, spread, 3))
            owner.append(k)
    centres = rng.uniform(-spread - 0.3, spread + 0.3, (M, 3))
    geometry = cd.RobotGeometry(
        kinds=np.array(kinds, np.int64),
        params=np.array(params, float).reshape(-1, 3),
        owner=np.array(owner, np.int64),
        vertices=np.vstack(vertices) if vertices else np.zeros((0, 3)),
        vertex_start=np.concatenate(
            [[0], np.cumsum([len(v) for v in vertices])]
        ).astype(np.int64),
    )
    return (
        geometry,
        np.array(Rs).reshape(-1, 3, 3),
        np.array(ps).reshape(-1, 3),
        centres,
    )


def _vertices(geometry, g):
    s = geometry.vertex_start
    return geometry.vertices[s[g] : s[g + 1]]


@pytest.mark.parametrize("seed", range(40))
def test_per_body_kernel_equals_brute_force(seed):
    rng = np.random.default_rng(100 + seed)
    n_bodies = int(rng.integers(1, 6))
    half = [0.045, 0.025, 0.1][seed % 3]
    # Dense small scenes (overlaps: distance 0) and sparse wide ones.
    spread = [0.3, 1.0, 2.0][seed % 3 if seed % 7 else 0]
    M = int(rng.integers(0, 200)) if seed % 5 else int(rng.integers(0, 3))
    geometry, Rs, ps, centres = _random_problem(rng, n_bodies, M, half, spread)
    kinds, params, owner = geometry.kinds, geometry.params, geometry.owner
    e = np.full(3, half)
    d_ref = np.full(n_bodies, np.inf)
    for g in range(len(kinds)):
        for j in range(M):
            d, _, _ = cd.shape_aabb_distance(
                kinds[g],
                params[g],
                Rs[g],
                ps[g],
                centres[j],
                e,
                _vertices(geometry, g),
            )
            d_ref[owner[g]] = min(d_ref[owner[g]], d)
    dist, pa, pb, geom, leaf = cd.min_distance_per_body(
        geometry, Rs, ps, n_bodies, centres, half
    )
    assert np.array_equal(np.isinf(dist), np.isinf(d_ref))
    finite = np.isfinite(d_ref)
    np.testing.assert_allclose(dist[finite], d_ref[finite], atol=TOL)
    for k in np.flatnonzero(finite):
        g, j = geom[k], leaf[k]
        verts = _vertices(geometry, g)
        assert owner[g] == k
        # The leaf witness lies in the reported leaf, the geometry witness
        # in the reported geometry, as far apart as the distance.
        assert np.all(np.abs(pb[k] - centres[j]) <= half + 1e-9)
        assert (
            cd.shape_aabb_distance(
                kinds[g],
                params[g],
                Rs[g],
                ps[g],
                pa[k],
                np.full(3, 1e-12),
                verts,
            )[0]
            <= 1e-7
        )
        assert np.linalg.norm(pa[k] - pb[k]) == pytest.approx(
            dist[k], abs=1e-7
        )
