"""Points sampled on the surface of a robot's collision geometry.

The reachability grid (seed §3.2, "each manipulator link is represented by a
point cloud"), the arm-as-target calibration (§3.3) and the contact locator
(§6.2, "each link ... modelled as a set of primitive shapes having a certain
number of vertices") all need a body's surface as points. This module samples
a collision shape on a near-uniform grid of a given spacing, with outward
unit normals, in the geometry frame G (``sample_shape_surface``) or in the
body frame B (``sample_body_surfaces``).

Supported shapes: Box, Capsule, Cylinder, Ellipsoid and Sphere, and Mesh and
Convex (OBJ, glTF, VTK: whatever Drake reads). Drake's proximity engine
treats a Mesh as its convex hull, so a Mesh or Convex is sampled on
``shape.GetConvexHull()``, the hull Drake itself collides with
(:class:`ConvexPolytope`). Any other shape (HalfSpace, MeshcatCone) is an
error that names the body and the geometry.
"""

import dataclasses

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
from scipy.spatial import cKDTree

from closerange.systems.common.config import ConfigError

SUPPORTED_SHAPES = (Box, Capsule, Convex, Cylinder, Ellipsoid, Mesh, Sphere)
# A convex hull's surface is first cut into small triangles (edges of at
# most this fraction of the spacing), whose centroids are thinned to one per
# cube of the spacing; the small triangles also bound the covering radius.
_DENSE_FRACTION = 1.0 / 2.0


@dataclasses.dataclass
class BodySurfacePoints:
    """Surface samples of one body's collision geometry, in the body frame B.

    Attributes:
      body_index: the body's BodyIndex in the plant.
      body_name: the body's name (unique within its model instance).
      model_instance: the body's ModelInstanceIndex.
      p_BQ: (N, 3) sample points Q [m], in B.
      n_BQ: (N, 3) outward unit normals at Q, in B.
    """

    body_index: object
    body_name: str
    model_instance: object
    p_BQ: np.ndarray
    n_BQ: np.ndarray


class ConvexPolytope:
    """The convex hull Drake collides a Mesh or Convex shape with
    (``shape.GetConvexHull()``), as triangles, in the geometry frame G.

    Attributes:
      triangles: (T, 3, 3) vertices [m] of the hull's faces, fanned into
        triangles.
      normals: (T, 3) outward unit normal of each triangle's face.
      plane_offsets: (T,) the face planes n . x = offset [m].
    """

    def __init__(self, shape):
        hull = shape.GetConvexHull()
        vertices = np.array(
            [hull.vertex(i) for i in range(hull.num_vertices())]
        )
        data = hull.face_data()
        triangles, normals = [], []
        k, face = 0, 0
        while k < len(data):
            count = data[k]
            corners = data[k + 1 : k + 1 + count]
            normal = np.asarray(hull.face_normal(face), float)
            for j in range(1, count - 1):
                triangles.append(
                    vertices[[corners[0], corners[j], corners[j + 1]]]
                )
                normals.append(normal)
            k += 1 + count
            face += 1
        self.triangles = np.array(triangles).reshape(-1, 3, 3)
        self.normals = np.array(normals).reshape(-1, 3)
        self.plane_offsets = np.einsum(
            "ij,ij->i", self.normals, self.triangles[:, 0]
        )
        self._thinned_cache = {}

    def depth(self, p_GQ):
        """Distance [m] from each point of ``p_GQ`` (N, 3) to the surface,
        negative outside (exact inside: the nearest face plane)."""
        return np.min(
            self.plane_offsets[None, :] - p_GQ @ self.normals.T, axis=1
        )

    def _pieces(self, pitch):
        """The hull's triangles cut into pieces no longer than ``pitch``:
        (pieces (P, 3, 3), their normals (P, 3))."""
        return _bisected(self.triangles, self.normals, pitch)

    def _thinned(self, spacing):
        """(samples, normals, pieces): the hull cut into pieces of edges at
        most spacing x _DENSE_FRACTION, and per cube of edge ``spacing`` the
        piece centroid nearest the cube's centre, with its face's normal
        (cached per spacing: sampling and its covering radius share it)."""
        if spacing in self._thinned_cache:
            return self._thinned_cache[spacing]
        pieces, normals = self._pieces(spacing * _DENSE_FRACTION)
        centroid = pieces.mean(axis=1)
        cube = np.floor(centroid / spacing)
        offset = np.linalg.norm(centroid - (cube + 0.5) * spacing, axis=1)
        cube -= cube.min(axis=0)
        span = cube.max(axis=0) + 1
        key = (cube[:, 0] * span[1] + cube[:, 1]) * span[2] + cube[:, 2]
        order = np.lexsort((offset, key))
        first = np.ones(len(order), bool)
        first[1:] = key[order][1:] != key[order][:-1]
        chosen = order[first]
        result = centroid[chosen], normals[chosen], pieces
        self._thinned_cache[spacing] = result
        return result

    def sample(self, spacing):
        """(p_GQ, n_GQ): about one surface point per ``spacing`` cube, with
        its face's outward unit normal."""
        p, n, _ = self._thinned(spacing)
        return p, n

    def covering_radii(self, spacing):
        """Per sample of ``sample(spacing)``, a radius [m] such that every
        surface point lies within the radius of some sample. The surface is
        cut into triangle pieces, each given to the sample nearest its
        centroid: every point of a piece lies within the centroid's
        distance to that sample plus the centroid's distance to the
        piece's farthest vertex (the triangle inequality). Pieces whose
        bound exceeds the largest centroid distance found for their sample
        (by 1 % and 0.1 mm) are cut finer (branch and bound). A sample
        given no piece gets 0."""
        p, _, pieces = self._thinned(spacing)
        normals = np.zeros((len(pieces), 3))
        tree = cKDTree(p)
        found = np.zeros(len(p))
        radii = np.zeros(len(p))
        while len(pieces):
            centroid = pieces.mean(axis=1)
            reach = np.linalg.norm(pieces - centroid[:, None], axis=2).max(
                axis=1
            )
            distance, nearest = tree.query(centroid)
            np.maximum.at(found, nearest, distance)
            bound = distance + reach
            open_ = bound > 1.01 * found[nearest] + 1e-4
            np.maximum.at(radii, nearest[~open_], bound[~open_])
            if not np.any(open_):
                return radii
            pieces, normals = _bisected(
                pieces[open_], normals[open_], 0.5 * reach[open_].max()
            )
        return radii


def _bisected(triangles, normals, pitch):
    """``triangles`` (T, 3, 3) bisected at their longest edge until no edge
    is longer than ``pitch`` (slivers are cut along their length only), and
    each piece's normal (that of its triangle)."""
    done_t, done_n = [], []
    t, n = triangles, normals
    while len(t):
        edge = t[:, [1, 2, 0]] - t  # edge k: vertex k -> k + 1
        length = np.linalg.norm(edge, axis=2)
        longest = np.argmax(length, axis=1)
        split = length[np.arange(len(t)), longest] > pitch
        done_t.append(t[~split])
        done_n.append(n[~split])
        t, n, longest = t[split], n[split], longest[split]
        # Rotate each triangle so its longest edge runs vertex 0 -> 1, then
        # cut it at that edge's midpoint m: (0, m, 2), (m, 1, 2).
        order = (longest[:, None] + np.arange(3)) % 3
        t = np.take_along_axis(t, order[:, :, None], axis=1)
        middle = 0.5 * (t[:, 0] + t[:, 1])
        t = np.concatenate(
            [
                np.stack([t[:, 0], middle, t[:, 2]], axis=1),
                np.stack([middle, t[:, 1], t[:, 2]], axis=1),
            ]
        )
        n = np.concatenate([n, n])
    return np.concatenate(done_t), np.concatenate(done_n)


def sample_shape_surface(shape, spacing):
    """Samples a collision shape's surface with about ``spacing`` [m]
    between neighbours. Returns ``(p_GQ, n_GQ)``, (N, 3) each, in the
    geometry frame G (a Mesh or Convex: on its convex hull; a
    :class:`ConvexPolytope` may be given instead). Raises TypeError naming
    the type for unsupported shapes (half spaces, cones)."""
    if spacing <= 0 or not np.isfinite(spacing):
        raise ValueError(f"spacing = {spacing!r}: must be a finite number > 0")
    if isinstance(shape, (Mesh, Convex)):
        shape = ConvexPolytope(shape)
    if isinstance(shape, ConvexPolytope):
        return shape.sample(spacing)
    if isinstance(shape, Box):
        return _sample_box(
            np.array([shape.width(), shape.depth(), shape.height()]), spacing
        )
    if isinstance(shape, Sphere):
        r = shape.radius()
        return _sample_ellipsoid(np.array([r, r, r]), spacing)
    if isinstance(shape, Ellipsoid):
        return _sample_ellipsoid(
            np.array([shape.a(), shape.b(), shape.c()]), spacing
        )
    if isinstance(shape, Cylinder):
        return _sample_cylinder(shape.radius(), shape.length(), spacing)
    if isinstance(shape, Capsule):
        return _sample_capsule(shape.radius(), shape.length(), spacing)
    raise TypeError(
        f"sample_shape_surface: unsupported shape {type(shape).__name__} "
        f"(supported: {', '.join(t.__name__ for t in SUPPORTED_SHAPES)})"
    )


def shape_covering_radii(shape, spacing):
    """Per sample of ``sample_shape_surface(shape, spacing)``, a radius [m]
    such that every point of ``shape``'s surface lies within the radius of
    some sample. A convex hull (Mesh, Convex, ConvexPolytope): a proven
    bound (``ConvexPolytope.covering_radii``). A primitive: the points of a
    sampling eight times denser are given to their nearest sample, whose
    radius is the farthest of them plus that denser spacing."""
    if isinstance(shape, (Mesh, Convex)):
        shape = ConvexPolytope(shape)
    if isinstance(shape, ConvexPolytope):
        return shape.covering_radii(spacing)
    coarse, _ = sample_shape_surface(shape, spacing)
    dense, _ = sample_shape_surface(shape, spacing / 8)
    distance, nearest = cKDTree(coarse).query(dense)
    radii = np.zeros(len(coarse))
    np.maximum.at(radii, nearest, distance)
    return radii + spacing / 8


def shape_covering_radius(shape, spacing):
    """Largest distance [m] from any point of ``shape``'s surface to the
    nearest sample of ``sample_shape_surface(shape, spacing)``: the largest
    of ``shape_covering_radii``."""
    return float(np.max(shape_covering_radii(shape, spacing)))


def unsupported_geometry_error(where, body_name, geometry_name, shape):
    """The ValueError for a collision shape no sampler supports, naming the
    body and the geometry."""
    return ValueError(
        f"{where}: body {body_name!r}, collision geometry "
        f"{geometry_name!r}: a {type(shape).__name__} is not supported "
        f"(supported: {', '.join(t.__name__ for t in SUPPORTED_SHAPES)})"
    )


def _grid(length, spacing):
    """Cell-centred samples covering [-length/2, length/2]."""
    n = max(1, int(np.ceil(length / spacing)))
    return (np.arange(n) + 0.5) * (length / n) - length / 2


def _sample_box(size, spacing):
    points, normals = [], []
    for axis in range(3):
        u_axis, v_axis = [a for a in range(3) if a != axis]
        u, v = np.meshgrid(
            _grid(size[u_axis], spacing),
            _grid(size[v_axis], spacing),
            indexing="ij",
        )
        for sign in (-1.0, 1.0):
            p = np.zeros((u.size, 3))
            p[:, u_axis] = u.ravel()
            p[:, v_axis] = v.ravel()
            p[:, axis] = sign * size[axis] / 2
            n = np.zeros_like(p)
            n[:, axis] = sign
            points.append(p)
            normals.append(n)
    # Also keep the 8 corners, so the convex hull of the samples is the box.
    corners = (
        np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1], indexing="ij"))
        .reshape(3, -1)
        .T
    )
    points.append(corners * size / 2)
    normals.append(corners / np.sqrt(3.0))
    return np.vstack(points), np.vstack(normals)


def _fibonacci_sphere(n):
    """n near-uniform unit vectors."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    phi = np.pi * (1.0 + 5.0**0.5) * i
    r = np.sqrt(1.0 - z * z)
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def _sample_ellipsoid(radii, spacing):
    # Area of the bounding sphere is a safe over-estimate of the point count.
    area = 4 * np.pi * np.max(radii) ** 2
    n = max(12, int(np.ceil(area / spacing**2)))
    u = _fibonacci_sphere(n)
    p = u * radii
    normal = u / radii  # Gradient of sum((x/r)^2).
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    return p, normal


def _ring(radius, spacing):
    n = max(8, int(np.ceil(2 * np.pi * radius / spacing)))
    angle = np.arange(n) * 2 * np.pi / n
    return np.column_stack([np.cos(angle), np.sin(angle)])


def _sample_disc(radius, spacing, z, normal_z):
    points = [np.array([[0.0, 0.0]])]
    n_rings = max(1, int(np.ceil(radius / spacing)))
    for k in range(1, n_rings + 1):
        r = radius * k / n_rings
        points.append(r * _ring(r, spacing))
    xy = np.vstack(points)
    p = np.column_stack([xy, np.full(len(xy), z)])
    n = np.zeros_like(p)
    n[:, 2] = normal_z
    return p, n


def _sample_cylinder(radius, length, spacing):
    ring = _ring(radius, spacing)
    z = np.linspace(
        -length / 2, length / 2, max(2, int(np.ceil(length / spacing)) + 1)
    )
    side_xy = np.tile(ring, (len(z), 1))
    side = np.column_stack([radius * side_xy, np.repeat(z, len(ring))])
    side_n = np.column_stack([side_xy, np.zeros(len(side_xy))])
    top, top_n = _sample_disc(radius, spacing, length / 2, 1.0)
    bottom, bottom_n = _sample_disc(radius, spacing, -length / 2, -1.0)
    return (
        np.vstack([side, top, bottom]),
        np.vstack([side_n, top_n, bottom_n]),
    )


def _sample_capsule(radius, length, spacing):
    ring = _ring(radius, spacing)
    z = np.linspace(
        -length / 2, length / 2, max(2, int(np.ceil(length / spacing)) + 1)
    )
    side_xy = np.tile(ring, (len(z), 1))
    side = np.column_stack([radius * side_xy, np.repeat(z, len(ring))])
    side_n = np.column_stack([side_xy, np.zeros(len(side_xy))])
    cap_p, cap_n = _sample_ellipsoid(np.array([radius] * 3), spacing)
    upper = cap_n[:, 2] >= 0
    caps = cap_p + np.where(upper, length / 2, -length / 2)[
        :, None
    ] * np.array([0.0, 0.0, 1.0])
    return np.vstack([side, caps]), np.vstack([side_n, cap_n])


def sample_body_surfaces(
    plant, inspector, model_instances, spacing, sample_shape=None
):
    """Samples the collision (proximity) geometry of every body of
    ``model_instances`` in a finalized ``plant`` registered with a SceneGraph
    whose ``inspector`` (``scene_graph.model_inspector()``) is given.

    ``sample_shape(shape, spacing) -> (p_GQ, n_GQ)`` samples one shape in
    its geometry frame G; the default, :func:`sample_shape_surface`, covers
    a Mesh or Convex by its convex hull (conservative: reachability);
    :func:`closerange.systems.common.mesh_geometry.sample_robot_surfaces`
    passes the true mesh surface instead.

    Returns a list of BodySurfacePoints, one per body that has collision
    geometry, in plant body order. Raises ValueError (a ConfigError where
    the sampler fails on a supported shape, e.g. a mesh file it cannot
    read) naming the body and the geometry.
    """
    sample_shape = sample_shape or sample_shape_surface
    result = []
    for model_instance in model_instances:
        for body_index in plant.GetBodyIndices(model_instance):
            body = plant.get_body(body_index)
            points, normals = [], []
            for geometry_id in plant.GetCollisionGeometriesForBody(body):
                shape = inspector.GetShape(geometry_id)
                if not isinstance(shape, SUPPORTED_SHAPES):
                    raise unsupported_geometry_error(
                        "sample_body_surfaces",
                        body.name(),
                        inspector.GetName(geometry_id),
                        shape,
                    )
                try:
                    p_GQ, n_GQ = sample_shape(shape, spacing)
                except (TypeError, ValueError, RuntimeError) as e:
                    raise ConfigError(
                        f"body {body.name()!r} geometry "
                        f"{inspector.GetName(geometry_id)!r}: cannot sample "
                        f"its {type(shape).__name__} surface ({e}); "
                        f"supported are Box, Sphere, Cylinder, Capsule, "
                        f"Ellipsoid, and Mesh and Convex from OBJ or glTF"
                    ) from e
                X_BG = inspector.GetPoseInFrame(geometry_id)
                R_BG = X_BG.rotation().matrix()
                points.append(p_GQ @ R_BG.T + X_BG.translation())
                normals.append(n_GQ @ R_BG.T)
            if points:
                result.append(
                    BodySurfacePoints(
                        body_index=body_index,
                        body_name=body.name(),
                        model_instance=model_instance,
                        p_BQ=np.vstack(points),
                        n_BQ=np.vstack(normals),
                    )
                )
    return result
