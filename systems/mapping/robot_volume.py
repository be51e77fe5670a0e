"""The leaves of the obstacle tree that the robot's own geometry fills.

No body can hide inside the robot: a leaf that a robot collision primitive
contains entirely is neither unobserved space nor a place a body can come
from (:mod:`closerange.systems.mapping.free_space_expiry`). Cameras cannot
tell the robot's inside from its shadow (both lie behind its surface), so
the fuser takes this set from the robot's geometry instead.

Two stated assumptions widen "contains" (docs/close_range_monitor.md,
*Faults and blind spots*):

* ``padding``: the primitives are grown by the self-filter's padding. The
  self-filter labels every return inside that shell as robot, so no
  sensor can tell a body there from the robot; U(t) then bounds every
  body that reaches beyond the shell (unobserved_distance <= truth +
  padding), not the shell itself.
* ``floor_z``: the part of a leaf below the floor holds nothing (the
  expiry rule's flat floor), so a leaf counts as filled when its part
  above the floor is inside the robot (the slot under a platform's deck).
"""

import numpy as np
from numba import njit
from pydrake.common.value import AbstractValue
from pydrake.geometry import QueryObject
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem

from closerange.systems.common.config import ConfigError
from closerange.systems.common.primitive_raycast import (
    KIND_BOX,
    KIND_CAPSULE,
    KIND_CYLINDER,
    KIND_ELLIPSOID,
    KIND_SPHERE,
    half_extents,
    primitive_parameters,
)
from closerange.systems.perception._robot_only_scene import inflate_shape

_KINDS = (KIND_BOX, KIND_SPHERE, KIND_ELLIPSOID, KIND_CYLINDER, KIND_CAPSULE)


@njit(cache=True, inline="always")
def _inside(kind, prm, x, y, z):
    """The point (x, y, z) in G is inside (or on) the primitive."""
    if kind == KIND_BOX:
        return abs(x) <= prm[0] and abs(y) <= prm[1] and abs(z) <= prm[2]
    if kind == KIND_SPHERE:
        return x * x + y * y + z * z <= prm[0] ** 2
    if kind == KIND_ELLIPSOID:
        return (x / prm[0]) ** 2 + (y / prm[1]) ** 2 + (z / prm[2]) ** 2 <= 1
    if kind == KIND_CYLINDER:
        return x * x + y * y <= prm[0] ** 2 and abs(z) <= prm[1]
    zc = min(max(z, -prm[1]), prm[1])  # KIND_CAPSULE
    return x * x + y * y + (z - zc) ** 2 <= prm[0] ** 2


@njit(cache=True)
def _mark_contained(kind, prm, R, p, lo_B, h, shape, lo, hi, floor_z, out):
    """Sets out[flat index] for every leaf in the index box [lo, hi] whose
    8 corners, lifted onto ``floor_z`` where below it, the primitive at
    (R, p) = X_BG contains (a corner c in B is R^T (c - p) in G); leaves
    wholly below the floor are skipped."""
    for i in range(lo[0], hi[0] + 1):
        for j in range(lo[1], hi[1] + 1):
            for k in range(lo[2], hi[2] + 1):
                if lo_B[2] + (k + 1) * h <= floor_z:
                    continue
                full = True
                for corner in range(8):
                    c0 = lo_B[0] + (i + (corner >> 2)) * h - p[0]
                    c1 = lo_B[1] + (j + ((corner >> 1) & 1)) * h - p[1]
                    # 1e-9: a primitive whose padded bottom is the floor
                    # holds the lifted corners despite rounding.
                    c2 = (
                        max(lo_B[2] + (k + (corner & 1)) * h, floor_z + 1e-9)
                        - p[2]
                    )
                    x = c0 * R[0, 0] + c1 * R[1, 0] + c2 * R[2, 0]
                    y = c0 * R[0, 1] + c1 * R[1, 1] + c2 * R[2, 1]
                    z = c0 * R[0, 2] + c1 * R[1, 2] + c2 * R[2, 2]
                    if not _inside(kind, prm, x, y, z):
                        full = False
                        break
                if full:
                    out[(i * shape[1] + j) * shape[2] + k] = True


def mark_contained_leaves(grid, kind, prm, X_BG, out, floor_z=-np.inf):
    """Sets ``out`` (n_leaves,) bool on the leaves of ``grid`` (frame B)
    that the primitive (kind, parameters) at X_BG contains entirely (all 8
    corners inside: a convex shape then holds the whole cube), or whose
    part above ``floor_z`` [m, in B] it contains (the corners lifted onto
    the floor: that part is a box too)."""
    if kind not in _KINDS:
        raise ValueError(f"contained leaves: unknown primitive kind {kind}")
    X = X_BG.GetAsMatrix4()
    R, p = np.ascontiguousarray(X[:3, :3]), np.ascontiguousarray(X[:3, 3])
    half = half_extents(kind, prm)
    reach = np.abs(R) @ half  # the primitive's AABB half extents in B
    h = grid.leaf_size
    lo = np.floor((p - reach - grid.lo_B) / h).astype(np.int64)
    hi = np.floor((p + reach - grid.lo_B) / h).astype(np.int64)
    shape = np.array(grid.shape, np.int64)
    lo = np.maximum(lo, 0)
    hi = np.minimum(hi, shape - 1)
    if np.any(hi < lo):
        return
    _mark_contained(
        int(kind),
        np.asarray(prm, float),
        R,
        p,
        np.asarray(grid.lo_B, float),
        float(h),
        shape,
        lo,
        hi,
        float(floor_z),
        out,
    )


def contained_leaves(grid, kind, prm, X_BG, floor_z=-np.inf):
    """Flat indices of the leaves of ``grid`` (frame B) that the primitive
    (kind, parameters) at X_BG contains (see mark_contained_leaves)."""
    out = np.zeros(grid.n_leaves, bool)
    mark_contained_leaves(grid, kind, prm, X_BG, out, floor_z)
    return np.flatnonzero(out)


class RobotVolume(LeafSystem):
    """The leaves of a LeafGrid (in the robot base frame B) that a robot's
    collision primitives, grown by ``padding``, contain entirely (above
    ``floor_z``; see the module doc).

    .. pydrake_system::

        name: RobotVolume
        input_ports:
        - query_object
        - X_WB
        output_ports:
        - robot_volume

    Inputs:
      query_object: SceneGraph's QueryObject (the robot's geometry poses).
      X_WB: abstract RigidTransform, the tree frame B in the world
        (unconnected: identity).

    Output ``robot_volume``: abstract (n_leaves,) bool array (read-only),
    for ObstacleOctreeFuser's ``robot_volume`` input. Meshes and other
    non-primitive shapes contain no leaf (the cautious side: their inside
    stays unobserved).

    Args:
      plant: the finalized MultibodyPlant (registered with the SceneGraph).
      inspector: that SceneGraph's ``model_inspector()``.
      robot_instances: the ModelInstanceIndex list that is the robot.
      grid: the fuser's LeafGrid (``ObstacleOctreeFuser.grid``).
      padding: [m] >= 0, the self-filter's padding (0: the bare robot).
      floor_z: [m] the floor height in B (-inf: no floor).
    """

    def __init__(
        self,
        plant,
        inspector,
        robot_instances,
        grid,
        padding=0.0,
        floor_z=-np.inf,
    ):
        super().__init__()
        if not (np.isfinite(padding) and padding >= 0):
            raise ConfigError(f"RobotVolume: padding {padding} must be >= 0")
        if np.isnan(floor_z):
            raise ConfigError("RobotVolume: floor_z must not be NaN")
        self._grid = grid
        self._floor_z = float(floor_z)
        self._geometry = []
        for instance in robot_instances:
            for body_index in plant.GetBodyIndices(instance):
                body = plant.get_body(body_index)
                for gid in plant.GetCollisionGeometriesForBody(body):
                    shape = inspector.GetShape(gid)
                    try:
                        primitive_parameters(shape)
                    except ConfigError:
                        continue  # not a primitive: no leaf is inside
                    kind, prm = primitive_parameters(
                        inflate_shape(shape, padding)
                    )
                    self._geometry.append((gid, kind, np.asarray(prm)))
        self._query = self.DeclareAbstractInputPort(
            "query_object", AbstractValue.Make(QueryObject())
        )
        self._X_WB = self.DeclareAbstractInputPort(
            "X_WB", AbstractValue.Make(RigidTransform())
        )
        self.DeclareAbstractOutputPort(
            "robot_volume",
            lambda: AbstractValue.Make(np.zeros(grid.n_leaves, bool)),
            self.CalcRobotVolume,
            prerequisites_of_calc={self.all_input_ports_ticket()},
        )

    def compute(self, query, X_WB):
        """(n_leaves,) bool of the leaves inside the robot now."""
        out = np.zeros(self._grid.n_leaves, bool)
        X_BW = X_WB.inverse()
        for gid, kind, prm in self._geometry:
            X_BG = X_BW @ query.GetPoseInWorld(gid)
            if np.all(np.isfinite(X_BG.GetAsMatrix4())):  # else: none
                mark_contained_leaves(
                    self._grid, kind, prm, X_BG, out, self._floor_z
                )
        out.setflags(write=False)
        return out

    def CalcRobotVolume(self, context, output):
        X_WB = (
            self._X_WB.Eval(context)
            if self._X_WB.HasValue(context)
            else RigidTransform()
        )
        output.set_value(self.compute(self._query.Eval(context), X_WB))
