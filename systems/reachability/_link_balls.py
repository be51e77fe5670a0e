"""Balls that cover a robot link's collision surface: the clouds the
reachability grid starts from (seed §3.2, "each manipulator link is
represented by a point cloud").

Each surface sample Q carries a covering radius; its ball is moved inside
the convex shape along the sample's outward normal, so that it sticks out
of the link as little as possible (``inward_covering_balls``), and each
shape takes the coarsest sampling whose balls stick out little enough
(``link_surface_balls``).
"""

import numpy as np
from pydrake.geometry import (
    Box,
    Capsule,
    Convex,
    Cylinder,
    Ellipsoid,
    Mesh,
    Sphere,
)

from closerange.systems.common.surface_sampling import (
    ConvexPolytope,
    sample_shape_surface,
    shape_covering_radii,
)

# Link surface sample spacing [m]: 0.03 m holds about 1-3 % fewer grid cells
# than 0.04 m for about 0.1 ms (finer spacings are chosen per shape below).
SURFACE_SAMPLE_SPACING = 0.03
# Per shape, the coarsest of SURFACE_SAMPLE_SPACING / SPACING_DIVISORS whose
# inward balls stick out of the shape by at most SURFACE_STICK_OUT [m] on
# average: a finer sampling lets the balls sit deeper (they stick out by
# about h^2 / (2 depth)), 3 mm is where further refinement stopped paying.
SPACING_DIVISORS = (1.0, 1.5, 2.0, 3.0)
SURFACE_STICK_OUT = 0.003
# A finer spacing is only taken while the shape has at most this many balls,
# so a large body (a mobile base's chassis) keeps the coarse spacing: its
# extra balls cost time in every sweep and gained nothing measurable.
SURFACE_MAX_BALLS = 1500
# Depths tried for the inward balls, in multiples of the covering radius h
# (the shape's own radii and half sizes are tried too).
_DEPTH_MULTIPLES = (0.5, 1, 1.5, 2, 3, 4, 6, 8, 12, 16, 24, 32)


def interior_depth(shape, p_GQ):
    """Distance [m] from each point of ``p_GQ`` (N, 3) in the geometry frame
    to the surface of ``shape``, negative outside (exact for boxes, spheres,
    cylinders, capsules and convex hulls (``ConvexPolytope``); a lower bound
    for ellipsoids). It only steers ``inward_covering_balls``' choice of
    depth, not its proof."""
    if isinstance(shape, ConvexPolytope):
        return shape.depth(p_GQ)
    if isinstance(shape, Box):
        half = np.array([shape.width(), shape.depth(), shape.height()]) / 2
        return np.min(half - np.abs(p_GQ), axis=1)
    if isinstance(shape, Sphere):
        return shape.radius() - np.linalg.norm(p_GQ, axis=1)
    if isinstance(shape, Cylinder):
        return np.minimum(
            shape.radius() - np.linalg.norm(p_GQ[:, :2], axis=1),
            shape.length() / 2 - np.abs(p_GQ[:, 2]),
        )
    if isinstance(shape, Capsule):
        z = np.clip(p_GQ[:, 2], -shape.length() / 2, shape.length() / 2)
        offset = p_GQ.copy()
        offset[:, 2] -= z
        return shape.radius() - np.linalg.norm(offset, axis=1)
    if isinstance(shape, Ellipsoid):
        radii = np.array([shape.a(), shape.b(), shape.c()])
        return radii.min() * (1 - np.linalg.norm(p_GQ / radii, axis=1))
    raise TypeError(f"unsupported shape {type(shape).__name__}")


def inward_covering_balls(shape, p_GQ, n_GQ, h):
    """Balls that cover the surface of the convex ``shape`` and stick out
    of it little: (centres (M, 3) [m] in the geometry frame G, radii (M,)).

    ``p_GQ``, ``n_GQ`` are surface samples with outward unit normals (of a
    supporting plane) and ``h`` (a number or one per sample) bounds the
    distance from the surface points each sample stands for to it. Sample
    Q's ball is centred at c = Q - delta n with radius sqrt(h^2 + delta^2),
    for any depth delta >= 0: a surface point y with |y - Q| <= h satisfies
    (y - Q) . n <= 0 (convexity), so |y - c|^2 = |y - Q|^2 + 2 delta (y - Q)
    . n + delta^2 <= h^2 + delta^2. delta = 0 is the plain sample ball. The
    depth is chosen per sample, among multiples of h and the shape's own
    radii and half sizes, to minimise how far the ball sticks out,
    sqrt(h^2 + delta^2) minus the centre's depth below the surface (~ h^2 /
    (2 delta) on a face, instead of h). Samples standing for no surface
    point (h = 0) get no ball. Balls whose centres coincide (a capsule's
    ring samples all go to its axis) are merged, keeping the largest
    radius."""
    h = np.broadcast_to(np.asarray(h, float), (len(p_GQ),))
    stands = h > 0
    p_GQ, n_GQ, h = p_GQ[stands], n_GQ[stands], h[stands]
    candidates = [k * h for k in _DEPTH_MULTIPLES]
    if isinstance(shape, (Sphere, Capsule, Cylinder)):
        candidates.append(shape.radius())
    if isinstance(shape, Cylinder):
        candidates.append(shape.length() / 2)
    if isinstance(shape, Box):
        candidates += [
            shape.width() / 2,
            shape.depth() / 2,
            shape.height() / 2,
        ]
    centres = p_GQ.copy()
    radii = h.copy()
    stick_out = h.copy()
    for delta in candidates:
        delta = np.broadcast_to(delta, h.shape)
        c = p_GQ - delta[:, None] * n_GQ
        radius = np.sqrt(h * h + delta * delta)
        out = radius - interior_depth(shape, c)
        better = out < stick_out
        centres[better], radii[better], stick_out[better] = (
            c[better],
            radius[better],
            out[better],
        )
    key = np.round(centres, 9)
    unique, first, inverse = np.unique(
        key, axis=0, return_index=True, return_inverse=True
    )
    merged = np.zeros(len(unique))
    np.maximum.at(merged, inverse.ravel(), radii)
    return centres[first], merged


def link_surface_balls(shape):
    """Covering balls of one collision shape's surface, in its frame G:
    (centres (N, 3) [m], radii (N,) [m]), at the coarsest spacing of
    ``SURFACE_SAMPLE_SPACING`` / ``SPACING_DIVISORS`` whose balls stick out
    of the shape by at most ``SURFACE_STICK_OUT`` on average, unless that
    takes more than ``SURFACE_MAX_BALLS`` balls. A Mesh or Convex is
    covered as Drake collides with it: its convex hull."""
    if isinstance(shape, (Mesh, Convex)):
        shape = ConvexPolytope(shape)
    best = None
    for divisor in SPACING_DIVISORS:
        spacing = SURFACE_SAMPLE_SPACING / divisor
        p_GQ, n_GQ = sample_shape_surface(shape, spacing)
        h = shape_covering_radii(shape, spacing)
        centres, radii = inward_covering_balls(shape, p_GQ, n_GQ, h)
        if best is not None and len(centres) > SURFACE_MAX_BALLS:
            break  # Too many balls for this shape: keep the coarser ones.
        best = centres, radii
        stick_out = radii - interior_depth(shape, centres)
        if np.mean(stick_out) <= SURFACE_STICK_OUT:
            break
    return best
