"""Minimum distance between the robot and the obstacle octree (seed §3.2).

"Based on the resulting obstacle octree containing all nodes occupied or
occluded by obstacles within the reachable area, the minimum distance
between the robot and obstacles is computed." The seed used MoveIt; here each
robot collision geometry is measured exactly against every occupied and
occluded leaf (as a box) with the numba kernel
:func:`closerange.systems.distance._convex_distance.min_distance_per_body`:
per robot body, every (geometry, leaf) pair gets a core lower bound (leaf
centre to the shape's point / segment / box core, minus its radius about it
and the leaf's half diagonal); pairs are measured exactly in increasing
bound order until the bound reaches the body's best, so the result equals
the exhaustive minimum. Spheres and capsules are measured in closed form,
cylinders, boxes, ellipsoids and convex polytopes by GJK behind a second
bound (enclosing capsule, separating axes).

Supported collision shapes: Box, Sphere, Cylinder, Capsule, Ellipsoid, and
Mesh and Convex (OBJ, glTF) as their convex hull (Drake's
``GetConvexHull()``): what Drake's own proximity queries measure for a
Mesh, and never farther than the true mesh surface (the safe side). Any
other shape (HalfSpace, ...) is a ConfigError naming the body and the
geometry.
"""

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    Box,
    Capsule,
    Convex,
    Cylinder,
    Ellipsoid,
    Mesh,
    QueryObject,
    Sphere,
)
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem, ValueProducer

from closerange.systems.common.config import ConfigError
from closerange.systems.common.mesh_geometry import convex_hull
from closerange.systems.distance import _convex_distance as cd
from closerange.systems.mapping.obstacle_octree import ObstacleOctree

_NO_VERTICES = np.zeros((0, 3))


def _shape_code(shape):
    """(kind, params (3,), vertices (V, 3), X_GK): the kernel's form of a
    shape in its frame K, posed X_GK in the geometry frame G (identity
    for primitives; a mesh's hull is centred on its vertices' box), or
    None for an unsupported shape."""
    identity = RigidTransform()
    if isinstance(shape, Sphere):
        return cd.SHAPE_SPHERE, (shape.radius(), 0, 0), _NO_VERTICES, identity
    if isinstance(shape, Box):
        h = np.array([shape.width(), shape.depth(), shape.height()]) / 2
        return cd.SHAPE_BOX, tuple(h), _NO_VERTICES, identity
    if isinstance(shape, Cylinder):
        r, L = shape.radius(), shape.length() / 2
        return cd.SHAPE_CYLINDER, (r, L, 0), _NO_VERTICES, identity
    if isinstance(shape, Capsule):
        r, L = shape.radius(), shape.length() / 2
        return cd.SHAPE_CAPSULE, (r, L, 0), _NO_VERTICES, identity
    if isinstance(shape, Ellipsoid):
        abc = (shape.a(), shape.b(), shape.c())
        return cd.SHAPE_ELLIPSOID, abc, _NO_VERTICES, identity
    if isinstance(shape, (Mesh, Convex)):
        vertices, _, _ = convex_hull(shape)
        lo, hi = vertices.min(axis=0), vertices.max(axis=0)
        centre = 0.5 * (lo + hi)
        return (
            cd.SHAPE_POLYTOPE,
            tuple(0.5 * (hi - lo)),
            vertices - centre,
            RigidTransform(centre),
        )
    return None


class ObstacleDistance(LeafSystem):
    """Minimum distance between a robot's collision geometry and the
    occupied + occluded leaves of an :class:`ObstacleOctree`, and to its
    unobserved close-range leaves U(t).

    .. pydrake_system::

        name: ObstacleDistance
        input_ports:
        - query_object
        - octree
        output_ports:
        - min_distance
        - closest_points_W
        - closest_body
        - per_body_distance
        - unobserved_distance
        - unobserved_closest_points_W
        - blind_spot

    Inputs:
      query_object: SceneGraph's QueryObject (poses of the robot geometry).
      octree: abstract ObstacleOctree (its leaves are boxes in its frame B).

    Outputs:
      min_distance: [1] m; 0 when a leaf touches or overlaps the robot;
        +inf when the tree holds no occupied or occluded leaf.
      closest_points_W: [6] m, p_W of the closest point on the robot, then
        on the obstacle leaf (NaN when there is none).
      closest_body: [1] BodyIndex (as float) of the robot body with the
        minimum distance, -1 when there is none.
      per_body_distance: [n_bodies] m, min distance per robot body, in the
        order of ``body_names`` (+inf for bodies without geometry or when
        there is no obstacle).
      unobserved_distance: [1] m, the same distance to the leaves of U(t)
        (``ObstacleOctree.unobserved``): close-range space no healthy
        sensor observes (+inf: none).
      unobserved_closest_points_W: [6] m, its closest points (robot, then
        leaf; NaN when there is none).
      blind_spot: [1] 1 when unobserved_distance < min_distance (the
        nearest space the monitor cannot rule out is unobserved), else 0.
      Each distance is computed only when its outputs are evaluated.

    Args:
      plant: a finalized MultibodyPlant registered with a SceneGraph.
      inspector: that SceneGraph's ``model_inspector()``.
      robot_instances: the ModelInstanceIndex list that is "the robot".
    """

    def __init__(self, plant, inspector, robot_instances):
        super().__init__()
        ids, kinds, params, owners, vertices, X_GK = [], [], [], [], [], []
        self.body_indices = []
        self.body_names = []
        for instance in robot_instances:
            for body_index in plant.GetBodyIndices(instance):
                body = plant.get_body(body_index)
                k = len(self.body_indices)
                self.body_indices.append(int(body_index))
                self.body_names.append(body.name())
                for gid in plant.GetCollisionGeometriesForBody(body):
                    shape = inspector.GetShape(gid)
                    code = _shape_code(shape)
                    if code is None:
                        raise ConfigError(
                            f"ObstacleDistance: body {body.name()!r} "
                            f"geometry {inspector.GetName(gid)!r} is a "
                            f"{type(shape).__name__}; supported are Box, "
                            f"Sphere, Cylinder, Capsule, Ellipsoid, Mesh "
                            f"and Convex"
                        )
                    ids.append(gid)
                    kinds.append(code[0])
                    params.append(code[1])
                    vertices.append(code[2])
                    X_GK.append(code[3])
                    owners.append(k)
        if not ids:
            raise ConfigError(
                "ObstacleDistance: the robot instances have no "
                "collision geometry"
            )
        self._ids = ids
        self._X_GK = X_GK
        self._geometry = cd.RobotGeometry(
            kinds=np.array(kinds, np.int64),
            params=np.array(params, float),
            owner=np.array(owners, np.int64),
            vertices=np.ascontiguousarray(np.vstack(vertices)),
            vertex_start=np.concatenate(
                [[0], np.cumsum([len(v) for v in vertices])]
            ).astype(np.int64),
        )
        n_b = len(self.body_indices)
        self._query_port = self.DeclareAbstractInputPort(
            "query_object", AbstractValue.Make(QueryObject())
        )
        self._octree_port = self.DeclareAbstractInputPort(
            "octree", AbstractValue.Make(object())
        )

        def result_cache(name, leaves):
            return self.DeclareCacheEntry(
                name,
                ValueProducer(
                    allocate=AbstractValue.Make(dict()).Clone,
                    calc=lambda c, v: self._CalcResult(c, v, leaves),
                ),
                prerequisites_of_calc={
                    self._query_port.ticket(),
                    self._octree_port.ticket(),
                },
            )

        self._result = result_cache("distance_result", "obstacle")
        self._unobserved = result_cache("unobserved_result", "unobserved")
        prereq = {self._result.ticket()}
        self.DeclareVectorOutputPort(
            "min_distance",
            1,
            lambda c, o: o.SetAtIndex(0, self._result.Eval(c)["distance"]),
            prerequisites_of_calc=prereq,
        )
        self.DeclareVectorOutputPort(
            "closest_points_W",
            6,
            lambda c, o: o.SetFromVector(self._result.Eval(c)["points_W"]),
            prerequisites_of_calc=prereq,
        )
        self.DeclareVectorOutputPort(
            "closest_body",
            1,
            lambda c, o: o.SetAtIndex(0, self._result.Eval(c)["body"]),
            prerequisites_of_calc=prereq,
        )
        self.DeclareVectorOutputPort(
            "per_body_distance",
            n_b,
            lambda c, o: o.SetFromVector(self._result.Eval(c)["per_body"]),
            prerequisites_of_calc=prereq,
        )
        unobserved = {self._unobserved.ticket()}
        self.DeclareVectorOutputPort(
            "unobserved_distance",
            1,
            lambda c, o: o.SetAtIndex(0, self._unobserved.Eval(c)["distance"]),
            prerequisites_of_calc=unobserved,
        )
        self.DeclareVectorOutputPort(
            "unobserved_closest_points_W",
            6,
            lambda c, o: o.SetFromVector(self._unobserved.Eval(c)["points_W"]),
            prerequisites_of_calc=unobserved,
        )
        self.DeclareVectorOutputPort(
            "blind_spot",
            1,
            lambda c, o: o.SetAtIndex(
                0,
                float(
                    self._unobserved.Eval(c)["distance"]
                    < self._result.Eval(c)["distance"]
                ),
            ),
            prerequisites_of_calc=prereq | unobserved,
        )

    def _CalcResult(self, context, cache_value, leaves):
        query = self._query_port.Eval(context)
        tree = self._octree_port.Eval(context)
        X_WG = [query.GetPoseInWorld(gid) for gid in self._ids]
        cache_value.set_value(self.compute(tree, X_WG, leaves=leaves))

    def compute(self, tree, X_WG, leaves="obstacle"):
        """The distance result (the dict the outputs read) for a tree and
        the robot geometry poses X_WG (in ``query_object``'s geometry
        order), to the leaves of O(t) (``leaves="obstacle"``) or of U(t)
        (``"unobserved"``)."""
        if not isinstance(tree, ObstacleOctree):
            raise ValueError(
                f"ObstacleDistance.octree: expected "
                f"ObstacleOctree, got {type(tree).__name__}"
            )
        X_BW = tree.X_WB.inverse()
        G = len(self._ids)
        Rs = np.empty((G, 3, 3))
        ps = np.empty((G, 3))
        for g, X in enumerate(X_WG):
            X_BK = X_BW.multiply(X).multiply(self._X_GK[g])
            Rs[g] = X_BK.rotation().matrix()
            ps[g] = X_BK.translation()
        if leaves == "unobserved":
            # A geometry whose centre lies in U(t) touches it; otherwise
            # the nearest leaf of U(t) is on its surface (fewer leaves).
            inside = tree.grid.flat_index_B(ps)
            inside = inside[inside >= 0]
            if np.any(tree.unobserved[inside]):
                return self._touching(tree, Rs, ps, inside)
            indices = tree.unobserved_indices(surface=True)
        else:
            indices = tree.obstacle_indices()
        centres_B = np.ascontiguousarray(tree.grid.centres_B(indices))
        half = tree.grid.leaf_size / 2
        n_b = len(self.body_indices)
        per_body, pa_k, pb_k, _, _ = cd.min_distance_per_body(
            self._geometry, Rs, ps, n_b, centres_B, half
        )
        body = int(np.argmin(per_body))
        dist, pa, pb = per_body[body], pa_k[body], pb_k[body]
        if not np.isfinite(dist):
            return {
                "distance": np.inf,
                "points_W": np.full(6, np.nan),
                "body": -1.0,
                "per_body": per_body,
            }
        X_WB = tree.X_WB
        points_W = np.concatenate([X_WB.multiply(pa), X_WB.multiply(pb)])
        return {
            "distance": float(dist),
            "points_W": points_W,
            "body": float(self.body_indices[body]),
            "per_body": per_body,
        }

    def _touching(self, tree, Rs, ps, leaves):
        """The result when geometry centres lie in U(t) leaves: distance 0
        at the first such geometry's centre (per body: 0 for the bodies
        with one, the others not computed: +inf)."""
        in_u = np.zeros(len(ps), bool)
        flat = tree.grid.flat_index_B(ps)
        in_u[flat >= 0] = tree.unobserved[flat[flat >= 0]]
        g = int(np.flatnonzero(in_u)[0])
        per_body = np.full(len(self.body_indices), np.inf)
        per_body[self._geometry.owner[in_u]] = 0.0
        p_W = tree.X_WB.multiply(ps[g])
        return {
            "distance": 0.0,
            "points_W": np.concatenate([p_W, p_W]),
            "body": float(self.body_indices[self._geometry.owner[g]]),
            "per_body": per_body,
        }
