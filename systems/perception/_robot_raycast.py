"""A robot's mesh geometry for the depth self-filter's ray casts.

The self-filter (:mod:`closerange.systems.perception.self_filter`) casts
two things per frame instead of rendering them: the padded robot's moving
bodies into the cached render of the bodies rigid with the camera, and the
true robot on the pixels seen through the padded shell. Primitives go
through :mod:`closerange.systems.common.primitive_raycast`; this module
holds the mesh side:

* a padded Mesh or Convex is a convex polytope (the Convex that
  ``RobotOnlyScene`` registers, :func:`closerange.systems.perception
  ._robot_only_scene.inflate_shape`), drawn face by face
  (:func:`primitive_raycast.cast_polytopes_depth_image`);
* a true Mesh is its triangles in a BVH
  (:func:`closerange.systems.common.mesh_raycast.meshes_on_surface_image`),
  a Convex its hull's triangles.

Each set is built once from (FrameId in the padded private scene, X_FG,
shape) entries and posed per frame from that scene's QueryObject.
"""

from typing import NamedTuple

import numpy as np

from closerange.systems.common.mesh_geometry import (
    convex_polytope,
    mesh_triangles,
)
from closerange.systems.common.mesh_raycast import (
    TriangleMeshes,
    build_meshes,
    mesh_extents,
)
from closerange.systems.common.primitive_raycast import (
    Polytopes,
    polytope_extents,
    ray_slope_bounds,
    stack_polytopes,
)


class MeshSet(NamedTuple):
    """Ray-cast mesh geometry on the padded private scene's frames:
    geometry g hangs at X_FG[g] from frame ``frame_ids[g]``; ``centres``
    and ``half`` are its bounding box in G (for the ray-slope culling)."""

    frame_ids: list
    X_FG: np.ndarray  # (n, 4, 4)
    centres: np.ndarray  # (n, 3) [m]
    half: np.ndarray  # (n, 3) [m]
    polytopes: Polytopes = None  # padded meshes
    triangles: TriangleMeshes = None  # true meshes

    def __len__(self):
        return len(self.frame_ids)


def padded_mesh_set(entries):
    """A MeshSet of padded meshes (Convex shapes: their polytopes) from
    (frame id, X_FG as (4, 4), Convex) entries."""
    polytopes = stack_polytopes([convex_polytope(s) for _, _, s in entries])
    centres, half = polytope_extents(polytopes)
    return MeshSet(
        [f for f, _, _ in entries],
        np.array([X for _, X, _ in entries]).reshape(-1, 4, 4),
        centres,
        half,
        polytopes=polytopes,
    )


def true_mesh_set(entries):
    """A MeshSet of true meshes (their triangles: a Mesh's file, a
    Convex's hull) from (frame id, X_FG as (4, 4), shape) entries."""
    triangles = build_meshes([mesh_triangles(s) for _, _, s in entries])
    centres, half = mesh_extents(triangles)
    return MeshSet(
        [f for f, _, _ in entries],
        np.array([X for _, X, _ in entries]).reshape(-1, 4, 4),
        centres,
        half,
        triangles=triangles,
    )


class PosedMeshes(NamedTuple):
    """A MeshSet posed for one frame: the sensor S in each geometry's frame
    G (R_GS, p_GS), the (x/z, y/z) rectangle of rays that can meet each
    (primitive_raycast.ray_slope_bounds) and a ball in S containing each
    (its box's centre and half diagonal)."""

    R_GS: np.ndarray  # (n, 3, 3)
    p_GS: np.ndarray  # (n, 3) [m]
    slopes: np.ndarray  # (n, 4)
    balls_S: np.ndarray  # (n, 4) [m] centre, radius


def pose_meshes(mesh_set, query, X_WS, near):
    """PosedMeshes of ``mesh_set`` from the private scene's QueryObject
    and the sensor pose X_WS (4, 4) for the depth render's ``near``."""
    X_WF = np.array(
        [query.GetPoseInWorld(f).GetAsMatrix4() for f in mesh_set.frame_ids]
    ).reshape(-1, 4, 4)
    X_WG = X_WF @ mesh_set.X_FG
    R_GW = X_WG[:, :3, :3].transpose(0, 2, 1)
    R_GS = np.ascontiguousarray(R_GW @ X_WS[:3, :3])
    p_GS = np.ascontiguousarray(
        np.einsum("gij,gj->gi", R_GW, X_WS[:3, 3] - X_WG[:, :3, 3])
    )
    R_SG = R_GS.transpose(0, 2, 1)
    # The box centre in S: R_SG (c_G − p_GS).
    c_S = np.einsum("gij,gj->gi", R_SG, mesh_set.centres - p_GS)
    slopes = ray_slope_bounds(R_SG, c_S, mesh_set.half, near)
    balls_S = np.column_stack([c_S, np.linalg.norm(mesh_set.half, axis=1)])
    return PosedMeshes(R_GS, p_GS, slopes, balls_S)
