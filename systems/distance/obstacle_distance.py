"""Minimum distance between the robot and the obstacle octree (seed §3.2).

"Based on the resulting obstacle octree containing all nodes occupied or
occluded by obstacles within the reachable area, the minimum distance
between the robot and obstacles is computed." The seed used MoveIt; here each
robot collision geometry is measured exactly against every occupied and
occluded leaf (as a box) with the numba kernels of
:mod:`closerange.systems.distance._convex_distance`
(``min_distance_per_body``): per robot body,
every (geometry, leaf) pair gets a core lower bound (leaf centre to the
shape's point / segment / box core, minus its radius about it and the leaf's
half diagonal); pairs are measured exactly in increasing bound order until
the bound reaches the body's best, so the result equals the exhaustive
minimum. Spheres and capsules are measured in closed form, cylinders, boxes
and ellipsoids by GJK behind a second bound (enclosing capsule, separating
axes). ``compute(..., reference=True)`` runs the previous kernel
(per-geometry bounding spheres, GJK for every candidate).
"""

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    Box,
    Capsule,
    Cylinder,
    Ellipsoid,
    QueryObject,
    Sphere,
)
from pydrake.systems.framework import LeafSystem, ValueProducer

from closerange.systems.distance import _convex_distance as cd
from closerange.systems.mapping.obstacle_octree import ObstacleOctree


def _shape_code(shape):
    """(kind, params (3,), bounding radius about the geometry origin)."""
    if isinstance(shape, Sphere):
        r = shape.radius()
        return cd.SHAPE_SPHERE, (r, 0, 0), r
    if isinstance(shape, Box):
        h = np.array([shape.width(), shape.depth(), shape.height()]) / 2
        return cd.SHAPE_BOX, tuple(h), float(np.linalg.norm(h))
    if isinstance(shape, Cylinder):
        r, L = shape.radius(), shape.length() / 2
        return cd.SHAPE_CYLINDER, (r, L, 0), float(np.hypot(r, L))
    if isinstance(shape, Capsule):
        r, L = shape.radius(), shape.length() / 2
        return cd.SHAPE_CAPSULE, (r, L, 0), r + L
    if isinstance(shape, Ellipsoid):
        abc = (shape.a(), shape.b(), shape.c())
        return cd.SHAPE_ELLIPSOID, abc, max(abc)
    raise TypeError(
        f"ObstacleDistance: unsupported collision shape "
        f"{type(shape).__name__}; use primitives (Box, Sphere, "
        f"Cylinder, Capsule, Ellipsoid)"
    )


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
        ids, kinds, params, radii, owners = [], [], [], [], []
        self.body_indices = []
        self.body_names = []
        for instance in robot_instances:
            for body_index in plant.GetBodyIndices(instance):
                body = plant.get_body(body_index)
                k = len(self.body_indices)
                self.body_indices.append(int(body_index))
                self.body_names.append(body.name())
                for gid in plant.GetCollisionGeometriesForBody(body):
                    kind, par, rad = _shape_code(inspector.GetShape(gid))
                    ids.append(gid)
                    kinds.append(kind)
                    params.append(par)
                    radii.append(rad)
                    owners.append(k)
        if not ids:
            raise ValueError(
                "ObstacleDistance: the robot instances have no "
                "collision geometry"
            )
        self._ids = ids
        self._kinds = np.array(kinds, np.int64)
        self._params = np.array(params, float)
        self._radii = np.array(radii, float)
        self._owner = np.array(owners, np.int64)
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

    def compute(self, tree, X_WG, reference=False, leaves="obstacle"):
        """Distance result for a tree and the robot geometry poses X_WG,
        to the leaves of O(t) (``leaves="obstacle"``) or of U(t)
        (``"unobserved"``).

        ``reference``: the previous kernel (per geometry, bounding-sphere
        pruning about the geometry origin, GJK for every candidate), kept
        for equivalence tests and the same-process benchmark
        (``closerange.analysis.bench_distance``); same results up to
        GJK_TOLERANCE."""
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
            X_BG = X_BW.multiply(X)
            Rs[g] = X_BG.rotation().matrix()
            ps[g] = X_BG.translation()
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
        if reference:
            dist_g, pa_g, pb_g, _ = cd.min_distance_to_leaves(
                self._kinds, self._params, Rs, ps, self._radii, centres_B, half
            )
            per_body = np.full(n_b, np.inf)
            np.minimum.at(per_body, self._owner, dist_g)
            g = int(np.argmin(dist_g))
            dist, pa, pb = dist_g[g], pa_g[g], pb_g[g]
            body = int(self._owner[g])
        else:
            per_body, pa_k, pb_k, _, _ = cd.min_distance_per_body(
                self._kinds,
                self._params,
                Rs,
                ps,
                self._owner,
                n_b,
                centres_B,
                half,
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
        per_body[self._owner[in_u]] = 0.0
        p_W = tree.X_WB.multiply(ps[g])
        return {
            "distance": 0.0,
            "points_W": np.concatenate([p_W, p_W]),
            "body": float(self.body_indices[self._owner[g]]),
            "per_body": per_body,
        }
