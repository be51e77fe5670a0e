"""Monte Carlo ground truth for the reachability grid (seed §3.2).

Independent of the sweep: random joint displacements within the horizon
(|d_j| <= v_j T, within limits), posed by Drake's own forward kinematics, and
random points drawn uniformly on the links' collision shapes (drawn here,
not by ``closerange.systems.common.surface_sampling``). A point of a link at
configuration q0 + d is reached at time max_j |d_j| / v_j (all joints move
together at full speed on a straight joint-space line).

A ``Mesh`` or ``Convex`` collision shape is what Drake's proximity engine
makes of it, its convex hull (``shape.GetConvexHull()``), so its points are
drawn on the hull's faces.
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
from pydrake.multibody.tree import PrismaticJoint, RevoluteJoint


def _hull_triangles(shape):
    """(T, 3, 3) triangles [m] of the convex hull of a Mesh or Convex, in
    its geometry frame (each polygon fanned from its first vertex)."""
    hull = shape.GetConvexHull()
    vertices = np.array([hull.vertex(i) for i in range(hull.num_vertices())])
    data = hull.face_data()
    triangles = []
    k = 0
    while k < len(data):
        count = data[k]
        face = data[k + 1 : k + 1 + count]
        for j in range(1, count - 1):
            triangles.append(vertices[[face[0], face[j], face[j + 1]]])
        k += 1 + count
    return np.array(triangles)


def random_surface_points(shape, n, rng):
    """n points uniformly distributed on the surface of a collision shape,
    in its geometry frame (a Mesh or Convex: on its convex hull)."""
    if isinstance(shape, (Mesh, Convex)):
        triangles = _hull_triangles(shape)
        e1 = triangles[:, 1] - triangles[:, 0]
        e2 = triangles[:, 2] - triangles[:, 0]
        area = 0.5 * np.linalg.norm(np.cross(e1, e2), axis=1)
        pick = rng.choice(len(triangles), size=n, p=area / area.sum())
        u, v = rng.random(n), rng.random(n)
        flip = u + v > 1
        u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
        return (
            triangles[pick, 0] + u[:, None] * e1[pick] + v[:, None] * e2[pick]
        )
    if isinstance(shape, Box):
        size = np.array([shape.width(), shape.depth(), shape.height()])
        areas = np.array(
            [size[1] * size[2], size[0] * size[2], size[0] * size[1]]
        )
        axis = rng.choice(3, size=n, p=areas / areas.sum())
        p = (rng.random((n, 3)) - 0.5) * size
        sign = rng.choice([-1.0, 1.0], size=n)
        p[np.arange(n), axis] = sign * size[axis] / 2
        return p
    if isinstance(shape, (Sphere, Ellipsoid)):
        radii = (
            np.full(3, shape.radius())
            if isinstance(shape, Sphere)
            else np.array([shape.a(), shape.b(), shape.c()])
        )
        u = rng.normal(size=(n, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        return u * radii  # Not area-uniform for ellipsoids; fine as a test.
    if isinstance(shape, Cylinder):
        r, length = shape.radius(), shape.length()
        side, cap = 2 * np.pi * r * length, np.pi * r * r
        kind = rng.choice(
            3, size=n, p=np.array([side, cap, cap]) / (side + 2 * cap)
        )
        angle = rng.random(n) * 2 * np.pi
        radius = np.where(kind == 0, r, r * np.sqrt(rng.random(n)))
        z = np.where(
            kind == 0,
            (rng.random(n) - 0.5) * length,
            np.where(kind == 1, length / 2, -length / 2),
        )
        return np.column_stack(
            [radius * np.cos(angle), radius * np.sin(angle), z]
        )
    if isinstance(shape, Capsule):
        r, length = shape.radius(), shape.length()
        side, caps = 2 * np.pi * r * length, 4 * np.pi * r * r
        on_side = rng.random(n) < side / (side + caps)
        angle = rng.random(n) * 2 * np.pi
        p = np.column_stack(
            [
                r * np.cos(angle),
                r * np.sin(angle),
                (rng.random(n) - 0.5) * length,
            ]
        )
        u = rng.normal(size=(n, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        cap = u * r
        cap[:, 2] += np.sign(u[:, 2]) * length / 2
        return np.where(on_side[:, None], p, cap)
    raise TypeError(f"unsupported shape {type(shape).__name__}")


def robot_joints(plant, model_instances):
    """The revolute and prismatic joints of the robot's bodies."""
    bodies = set()
    for instance in model_instances:
        bodies.update(plant.GetBodyIndices(instance))
    joints = []
    for joint_index in plant.GetJointIndices():
        joint = plant.get_joint(joint_index)
        if joint.child_body().index() in bodies and isinstance(
            joint, (RevoluteJoint, PrismaticJoint)
        ):
            joints.append(joint)
    return joints


def random_displacements(
    plant, joints, q0, horizon, n, rng, extreme_fraction=0.5
):
    """(n, len(joints)) displacements |d_j| <= v_j T within the limits, and
    their times max_j |d_j| / v_j. A fraction of the draws puts each joint at
    an end of its range with probability 2/3, to reach the set's corners."""
    lo, hi, speed = [], [], []
    for joint in joints:
        v = max(
            abs(joint.velocity_lower_limits()[0]),
            abs(joint.velocity_upper_limits()[0]),
        )
        q = q0[joint.position_start()]
        reach = v * horizon
        lo.append(max(min(joint.position_lower_limits()[0] - q, 0), -reach))
        hi.append(min(max(joint.position_upper_limits()[0] - q, 0), reach))
        speed.append(v)
    lo, hi, speed = map(np.array, (lo, hi, speed))
    d = lo + rng.random((n, len(joints))) * (hi - lo)
    extreme = rng.random(n) < extreme_fraction
    pick = rng.integers(0, 3, size=(n, len(joints)))
    ends = np.where(pick == 0, lo, hi)
    d = np.where(extreme[:, None] & (pick < 2), ends, d)
    # Also scale some draws down so early times are sampled too.
    scale = np.where(rng.random(n) < 0.3, rng.random(n), 1.0)
    d *= scale[:, None]
    times = np.max(np.abs(d) / speed, axis=1)
    return d, times


def monte_carlo_reached_points(
    plant,
    scene_graph,
    model_instances,
    q0,
    horizon,
    n_motions,
    points_per_body,
    rng,
    plant_context=None,
):
    """Reached surface points and their times.

    Returns (p_W (M, 3) [m], t (M,) [s]): for each of ``n_motions`` random
    displacements, ``points_per_body`` fresh random points on every
    collision shape of every robot body, posed by the plant at q0 + d.
    The points are ordered by motion (the first half of the array comes
    from the first half of the motions).
    """
    inspector = scene_graph.model_inspector()
    if plant_context is None:
        plant_context = plant.CreateDefaultContext()
    joints = robot_joints(plant, model_instances)
    bodies = []
    for instance in model_instances:
        for body_index in plant.GetBodyIndices(instance):
            body = plant.get_body(body_index)
            geometries = plant.GetCollisionGeometriesForBody(body)
            if geometries:
                bodies.append((body, geometries))
    d, times = random_displacements(plant, joints, q0, horizon, n_motions, rng)
    starts = [joint.position_start() for joint in joints]
    R_WB = np.empty((len(bodies), n_motions, 3, 3))
    p_WB = np.empty((len(bodies), n_motions, 3))
    for k in range(n_motions):
        q = q0.copy()
        q[starts] += d[k]
        plant.SetPositions(plant_context, q)
        for b, (body, _) in enumerate(bodies):
            X_WB = plant.EvalBodyPoseInWorld(plant_context, body)
            R_WB[b, k] = X_WB.rotation().matrix()
            p_WB[b, k] = X_WB.translation()
    # (motions, points of a motion, 3): motion-major order.
    points = []
    for b, (_, geometries) in enumerate(bodies):
        for geometry_id in geometries:
            p_GQ = random_surface_points(
                inspector.GetShape(geometry_id),
                n_motions * points_per_body,
                rng,
            )
            X_BG = inspector.GetPoseInFrame(geometry_id)
            p_BQ = p_GQ @ X_BG.rotation().matrix().T + X_BG.translation()
            p_BQ = p_BQ.reshape(n_motions, points_per_body, 3)
            points.append(
                np.einsum("kij,kpj->kpi", R_WB[b], p_BQ) + p_WB[b][:, None]
            )
    if not points:
        return np.zeros((0, 3)), np.zeros(0)
    p_W = np.concatenate(points, axis=1)
    per_motion = p_W.shape[1]
    return p_W.reshape(-1, 3), np.repeat(times, per_motion)


def tightness_ratio(grid, p_W):
    """Grid volume over the volume of the grid's cells that the reached
    points p_W fall in (>= 1 when the grid is conservative)."""
    index = np.unique(grid.cell_index(p_W), axis=0)
    return grid.num_reachable_cells() / len(index)
