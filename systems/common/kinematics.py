"""A MultibodyPlant's joint tree in numba: the one kernel for forward
kinematics, point Jacobians and the generalized-momentum terms.

:func:`tree_model` extracts, once, the joints of a plant (or those on the
paths from the world to some bodies) in topological order, their fixed
frames and axes, and the bodies' inertias, into three structured arrays (a
:class:`TreeModel`). The compiled functions then work from (q, v) alone,
with no plant Context and no per-body Python call:

* :func:`body_poses_and_velocities`: X_WB of every body and its spatial
  velocity,
* :func:`points_and_jacobians`: points fixed in bodies, in W, and their
  translational Jacobians ∂v_WQ/∂v over the plant's full v,
* :func:`momentum_terms`: p = M(q) v, the generalized gravity force τ_g and
  Ṁ v − C(q, v) v (the Cᵀ(q, q̇) q̇ of the momentum observer).

Every generalized velocity is a *column*: a unit rotation about an axis a
through the joint's outboard frame origin Mo (twist ξ = (a, p_WMo × a)) or
a unit translation along a (ξ = (0, a)), with a fixed in the joint's inboard
frame F. Twists and body spatial velocities are taken about the world
origin O and expressed in W, so they add along the tree without shifting:
V_C = V_P + Σ ξ_k v_k. With H the spatial momentum of the subtree outboard
of a joint and G its gravity wrench (both about O, in W):

    p_k = ξ_kᵀ H,   τ_g,k = ξ_kᵀ G,   (Ṁ v − C v)_k = ξ̇_kᵀ H,

where ξ̇_k = V_P ×ₘ ξ_k (F moves with the parent body), plus
(0, v_FMo × a) for a rotation column whose Mo translates in F at v_FMo
(planar and floating joints). The last follows from differentiating
p_k = ξ_kᵀ H: ξ_kᵀ Ḣ is the joint's torque plus the gravity and external
forces on the subtree, so ṗ_k = τ_k + τ_g,k + τ_ext,k + ξ̇_kᵀ H.

Supported joints (:class:`JointKind`): weld, revolute, prismatic, planar
(mobile bases) and quaternion floating (free bodies); :func:`tree_model`
raises :class:`UnsupportedJointError` naming any other joint on the tree.
The tests compare every quantity with Drake's (``CalcPointsPositions``,
``CalcJacobianTranslationalVelocity``, ``CalcMassMatrix``,
``CalcBiasTerm``, finite differences of M) on random trees.

:class:`TreeKinematics` wraps the kernel for points on frames (the IR
sensors, the protective buffer, the NSB task point).
"""

import enum
import math
from typing import NamedTuple

import numpy as np
from numba import njit
from pydrake.multibody.tree import BodyIndex, JacobianWrtVariable


class JointKind(enum.IntEnum):
    """The joint kinds of the kernel (the values its numba code tests).
    A velocity column's kind is REVOLUTE (rotation) or PRISMATIC
    (translation)."""

    WELD = 0
    REVOLUTE = 1
    PRISMATIC = 2
    PLANAR = 3
    QUATERNION_FLOATING = 4


_KIND_OF_TYPE_NAME = {
    "weld": JointKind.WELD,
    "revolute": JointKind.REVOLUTE,
    "prismatic": JointKind.PRISMATIC,
    "planar": JointKind.PLANAR,
    "quaternion_floating": JointKind.QUATERNION_FLOATING,
}

# numba reads the enum's values as plain integers.
_WELD = int(JointKind.WELD)
_REVOLUTE = int(JointKind.REVOLUTE)
_PRISMATIC = int(JointKind.PRISMATIC)
_PLANAR = int(JointKind.PLANAR)
_QUATERNION_FLOATING = int(JointKind.QUATERNION_FLOATING)

JOINT_DTYPE = np.dtype(
    [
        ("parent", np.int64),  # BodyIndex of the inboard body P
        ("child", np.int64),  # BodyIndex of the outboard body C
        ("kind", np.int64),  # JointKind
        ("q_start", np.int64),  # index of the joint's first q
        ("first_column", np.int64),  # row of its first column
        ("num_columns", np.int64),  # its number of velocities
        ("X_PF", np.float64, (3, 4)),  # welds: X_PF X_FM
        ("X_MC", np.float64, (3, 4)),
        ("axis_F", np.float64, (3,)),  # revolute/prismatic axis
    ],
    align=True,
)
COLUMN_DTYPE = np.dtype(
    [
        ("joint", np.int64),  # row in the joints array
        ("v_index", np.int64),  # index in the plant's v
        ("kind", np.int64),  # REVOLUTE or PRISMATIC
        ("axis_F", np.float64, (3,)),  # unit axis in F
        ("reflected_inertia", np.float64),  # ρ² I_r [kg m²] (M's diagonal)
        ("damping", np.float64),  # viscous [N m s/rad or N s/m]
    ],
    align=True,
)
BODY_DTYPE = np.dtype(
    [
        ("joint", np.int64),  # row of the inboard joint, -1: world/none
        ("mass", np.float64),
        ("com_B", np.float64, (3,)),  # p_BoBcm_B [m]
        ("I_com_B", np.float64, (3, 3)),  # about Bcm, in B [kg m²]
        ("gravity_W", np.float64, (3,)),  # [m/s²] (0 if disabled)
    ],
    align=True,
)


class TreeModel(NamedTuple):
    """The constant data of the kernel (read-only structured arrays).

    Attributes:
      joints: JOINT_DTYPE, parents before children.
      columns: COLUMN_DTYPE, one per generalized velocity of those joints.
      bodies: BODY_DTYPE, one per plant body (BodyIndex order).
      num_velocities: the plant's nv (width of Jacobians).
    """

    joints: np.ndarray
    columns: np.ndarray
    bodies: np.ndarray
    num_velocities: int


class UnsupportedJointError(ValueError):
    """A joint the kernel does not model (named in the message)."""


def _ancestor_joints(plant, body_indices, joint_of_child):
    """The joints on the paths from the world to the given bodies."""
    world = int(plant.world_body().index())
    keep = set()
    for b in body_indices:
        node = int(b)
        while node != world and node not in keep:
            joint = joint_of_child.get(node)
            if joint is None:
                raise UnsupportedJointError(
                    f"body {plant.get_body(BodyIndex(node)).name()!r} has "
                    "no inboard joint"
                )
            keep.add(node)
            node = int(joint.parent_body().index())
    return {int(joint_of_child[b].index()) for b in keep}


def tree_model(plant, context=None, bodies=None):
    """The :class:`TreeModel` of a finalized ``plant``: all its joints, or
    only those on the paths to ``bodies`` (BodyIndex or int). Masses,
    inertias, frame offsets, rotor inertias and damping come from
    ``context`` (default: the plant's defaults). Raises
    UnsupportedJointError naming a joint of another kind on the tree."""
    if context is None:
        context = plant.CreateDefaultContext()
    all_joints = [plant.get_joint(j) for j in plant.GetJointIndices()]
    joint_of_child = {int(j.child_body().index()): j for j in all_joints}
    if bodies is not None:
        wanted = _ancestor_joints(plant, bodies, joint_of_child)
        all_joints = [j for j in all_joints if int(j.index()) in wanted]
    # Topological order: a joint after the joint of its parent body.
    world = int(plant.world_body().index())
    order, placed = [], {world}
    pending = list(all_joints)
    while pending:
        ready = [j for j in pending if int(j.parent_body().index()) in placed]
        if not ready:
            names = ", ".join(repr(j.name()) for j in pending)
            raise UnsupportedJointError(
                f"joints {names} do not form a tree rooted at the world"
            )
        for joint in ready:
            order.append(joint)
            placed.add(int(joint.child_body().index()))
        pending = [j for j in pending if j not in ready]
    nb = plant.num_bodies()
    joints = np.zeros(len(order), JOINT_DTYPE)
    columns = []
    body_rows = np.zeros(nb, BODY_DTYPE)
    body_rows["joint"] = -1
    reflected = _reflected_inertia(plant, context)
    for row, joint in enumerate(order):
        kind = _KIND_OF_TYPE_NAME.get(joint.type_name())
        if kind is None:
            raise UnsupportedJointError(
                f"joint {joint.name()!r} of type {joint.type_name()!r} "
                f"(model instance "
                f"{plant.GetModelInstanceName(joint.model_instance())!r}): "
                "supported are "
                + ", ".join(repr(name) for name in _KIND_OF_TYPE_NAME)
            )
        X_PF = joint.frame_on_parent().CalcPoseInBodyFrame(context)
        X_CM = joint.frame_on_child().CalcPoseInBodyFrame(context)
        if kind == JointKind.WELD:
            X_PF = X_PF.multiply(joint.X_FM())
        entry = joints[row]
        entry["parent"] = int(joint.parent_body().index())
        entry["child"] = int(joint.child_body().index())
        entry["kind"] = int(kind)
        entry["q_start"] = (
            joint.position_start() if kind != JointKind.WELD else 0
        )
        entry["first_column"] = len(columns)
        entry["num_columns"] = joint.num_velocities()
        entry["X_PF"] = X_PF.GetAsMatrix34()
        entry["X_MC"] = X_CM.inverse().GetAsMatrix34()
        if kind == JointKind.REVOLUTE:
            entry["axis_F"] = joint.revolute_axis()
        elif kind == JointKind.PRISMATIC:
            entry["axis_F"] = joint.translation_axis()
        damping = (
            np.asarray(joint.GetDampingVector(context), dtype=float)
            if joint.num_velocities()
            else np.zeros(0)
        )
        for k, (column_kind, axis) in enumerate(_columns_of(kind, entry)):
            v_index = joint.velocity_start() + k
            columns.append(
                (
                    row,
                    v_index,
                    int(column_kind),
                    axis,
                    reflected[v_index],
                    damping[k],
                )
            )
        body_rows[entry["child"]]["joint"] = row
    for b in range(nb):
        inertia = plant.get_body(BodyIndex(b)).CalcSpatialInertiaInBodyFrame(
            context
        )
        mass = inertia.get_mass()
        if not np.isfinite(mass) or mass == 0.0:
            continue  # The world (NaN) and massless bodies.
        com = inertia.get_com()
        I_Bo = inertia.CalcRotationalInertia().CopyToFullMatrix3()
        body_rows[b]["mass"] = mass
        body_rows[b]["com_B"] = com
        body_rows[b]["I_com_B"] = I_Bo - mass * (
            com @ com * np.eye(3) - np.outer(com, com)
        )
    gravity = plant.gravity_field()
    for b in range(nb):
        body = plant.get_body(BodyIndex(b))
        if gravity.is_enabled(body.model_instance()):
            body_rows[b]["gravity_W"] = gravity.gravity_vector()
    column_rows = np.array(columns, dtype=COLUMN_DTYPE).reshape(-1)
    for array in (joints, column_rows, body_rows):
        array.setflags(write=False)
    return TreeModel(joints, column_rows, body_rows, plant.num_velocities())


def _columns_of(kind, joint_row):
    """(column kind, axis in F) of each velocity of a joint, in Drake's
    order of its generalized velocities."""
    x, y, z = np.eye(3)
    if kind in (JointKind.REVOLUTE, JointKind.PRISMATIC):
        return [(kind, np.array(joint_row["axis_F"]))]
    if kind == JointKind.PLANAR:  # v = (vx, vy, wz), in F
        return [
            (JointKind.PRISMATIC, x),
            (JointKind.PRISMATIC, y),
            (JointKind.REVOLUTE, z),
        ]
    if kind == JointKind.QUATERNION_FLOATING:  # v = (w_FM_F, v_FM_F)
        return [(JointKind.REVOLUTE, a) for a in (x, y, z)] + [
            (JointKind.PRISMATIC, a) for a in (x, y, z)
        ]
    return []


def _reflected_inertia(plant, context):
    """(nv,) ρ² I_r that Drake adds to M's diagonal for actuated 1-DoF
    joints."""
    reflected = np.zeros(plant.num_velocities())
    for index in plant.GetJointActuatorIndices():
        actuator = plant.get_joint_actuator(index)
        joint = actuator.joint()
        if joint.num_velocities() == 1:
            reflected[joint.velocity_start()] += (
                actuator.rotor_inertia(context)
                * actuator.gear_ratio(context) ** 2
            )
    return reflected


def random_positions(model, q0, rng, scale=1.0):
    """q0 + uniform(−scale, scale) noise with every floating joint's
    quaternion normalized (a valid configuration for tests and checks)."""
    q = np.asarray(q0, dtype=float) + rng.uniform(
        -scale, scale, len(np.asarray(q0))
    )
    for joint in model.joints:
        if joint["kind"] == _QUATERNION_FLOATING:
            s = joint["q_start"]
            q[s : s + 4] /= np.linalg.norm(q[s : s + 4])
    return q


@njit(cache=True)
def _forward(joints, columns, bodies, q, v, want_velocity):
    """Body poses R_WB (nb, 3, 3), p_WBo (nb, 3), column twists ξ (nc, 6)
    and body spatial velocities V (nb, 6) about O in W (only with
    ``want_velocity``). Rows of bodies off the tree are not set."""
    nb = bodies.shape[0]
    nc = columns.shape[0]
    # Rows of bodies off the tree are left unset (never read).
    R = np.empty((nb, 3, 3))
    p = np.empty((nb, 3))
    xi = np.empty((nc, 6))
    V = np.empty((nb, 6) if want_velocity else (1, 6))
    for r in range(3):
        p[0, r] = 0.0
        for c in range(3):
            R[0, r, c] = 1.0 if r == c else 0.0
    for r in range(V.shape[1]):
        V[0, r] = 0.0
    R_WF = np.empty((3, 3))
    R_FM = np.empty((3, 3))
    R_WM = np.empty((3, 3))
    p_WF = np.empty(3)
    p_FM = np.empty(3)
    p_WM = np.empty(3)
    for j in range(joints.shape[0]):
        joint = joints[j]
        P = joint.parent
        C = joint.child
        X_PF = joint.X_PF
        for r in range(3):
            p_WF[r] = p[P, r]
            for c in range(3):
                R_WF[r, c] = (
                    R[P, r, 0] * X_PF[0, c]
                    + R[P, r, 1] * X_PF[1, c]
                    + R[P, r, 2] * X_PF[2, c]
                )
                p_WF[r] += R[P, r, c] * X_PF[c, 3]
        _joint_transform(joint, q, R_FM, p_FM)
        for r in range(3):
            p_WM[r] = p_WF[r]
            for c in range(3):
                R_WM[r, c] = (
                    R_WF[r, 0] * R_FM[0, c]
                    + R_WF[r, 1] * R_FM[1, c]
                    + R_WF[r, 2] * R_FM[2, c]
                )
                p_WM[r] += R_WF[r, c] * p_FM[c]
        X_MC = joint.X_MC
        for r in range(3):
            p[C, r] = p_WM[r]
            for c in range(3):
                R[C, r, c] = (
                    R_WM[r, 0] * X_MC[0, c]
                    + R_WM[r, 1] * X_MC[1, c]
                    + R_WM[r, 2] * X_MC[2, c]
                )
                p[C, r] += R_WM[r, c] * X_MC[c, 3]
        if want_velocity:
            V[C] = V[P]
        for k in range(
            joint.first_column, joint.first_column + joint.num_columns
        ):
            axis = columns[k].axis_F
            a0 = (
                R_WF[0, 0] * axis[0]
                + R_WF[0, 1] * axis[1]
                + R_WF[0, 2] * axis[2]
            )
            a1 = (
                R_WF[1, 0] * axis[0]
                + R_WF[1, 1] * axis[1]
                + R_WF[1, 2] * axis[2]
            )
            a2 = (
                R_WF[2, 0] * axis[0]
                + R_WF[2, 1] * axis[1]
                + R_WF[2, 2] * axis[2]
            )
            if columns[k].kind == _REVOLUTE:
                xi[k, 0], xi[k, 1], xi[k, 2] = a0, a1, a2
                b0, b1, b2 = _cross(p_WM[0], p_WM[1], p_WM[2], a0, a1, a2)
                xi[k, 3], xi[k, 4], xi[k, 5] = b0, b1, b2
            else:
                xi[k, 0], xi[k, 1], xi[k, 2] = 0.0, 0.0, 0.0
                xi[k, 3], xi[k, 4], xi[k, 5] = a0, a1, a2
            if want_velocity:
                vk = v[columns[k].v_index]
                for r in range(6):
                    V[C, r] += xi[k, r] * vk
    return R, p, xi, V


@njit(cache=True)
def _joint_transform(joint, q, R_FM, p_FM):
    """X_FM(q) of one joint into R_FM, p_FM."""
    for r in range(3):
        p_FM[r] = 0.0
        for c in range(3):
            R_FM[r, c] = 1.0 if r == c else 0.0
    kind = joint.kind
    s = joint.q_start
    if kind == _REVOLUTE:
        # Rodrigues: I + sin θ K + (1 − cos θ) K², K = [axis]×.
        x, y, z = joint.axis_F[0], joint.axis_F[1], joint.axis_F[2]
        sin_t = math.sin(q[s])
        c1 = 1.0 - math.cos(q[s])
        R_FM[0, 0] = 1.0 - c1 * (y * y + z * z)
        R_FM[1, 1] = 1.0 - c1 * (x * x + z * z)
        R_FM[2, 2] = 1.0 - c1 * (x * x + y * y)
        R_FM[0, 1] = -sin_t * z + c1 * x * y
        R_FM[1, 0] = sin_t * z + c1 * x * y
        R_FM[0, 2] = sin_t * y + c1 * x * z
        R_FM[2, 0] = -sin_t * y + c1 * x * z
        R_FM[1, 2] = -sin_t * x + c1 * y * z
        R_FM[2, 1] = sin_t * x + c1 * y * z
    elif kind == _PRISMATIC:
        for r in range(3):
            p_FM[r] = joint.axis_F[r] * q[s]
    elif kind == _PLANAR:  # q = (x, y, θ about F's z)
        c = math.cos(q[s + 2])
        sn = math.sin(q[s + 2])
        R_FM[0, 0] = c
        R_FM[0, 1] = -sn
        R_FM[1, 0] = sn
        R_FM[1, 1] = c
        p_FM[0] = q[s]
        p_FM[1] = q[s + 1]
    elif kind == _QUATERNION_FLOATING:  # q = (w, x, y, z, p_FM)
        w, x, y, z = q[s], q[s + 1], q[s + 2], q[s + 3]
        # Drake normalizes too (R from q/|q|).
        n2 = w * w + x * x + y * y + z * z
        t = 2.0 / n2
        R_FM[0, 0] = 1.0 - t * (y * y + z * z)
        R_FM[1, 1] = 1.0 - t * (x * x + z * z)
        R_FM[2, 2] = 1.0 - t * (x * x + y * y)
        R_FM[0, 1] = t * (x * y - w * z)
        R_FM[1, 0] = t * (x * y + w * z)
        R_FM[0, 2] = t * (x * z + w * y)
        R_FM[2, 0] = t * (x * z - w * y)
        R_FM[1, 2] = t * (y * z - w * x)
        R_FM[2, 1] = t * (y * z + w * x)
        for r in range(3):
            p_FM[r] = q[s + 4 + r]


@njit(cache=True)
def _cross(ax, ay, az, bx, by, bz):
    """a × b on scalars (a tuple: no heap allocation)."""
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@njit(cache=True)
def body_poses(joints, columns, bodies, q):
    """(R_WB (nb, 3, 3), p_WBo (nb, 3)) of every body on the tree."""
    R, p, _, _ = _forward(joints, columns, bodies, q, q, False)
    return R, p


@njit(cache=True)
def body_poses_and_velocities(joints, columns, bodies, q, v):
    """(R_WB (nb, 3, 3), p_WBo (nb, 3), w_WB (nb, 3), v_WBo (nb, 3)) of
    every body on the tree, in W (Drake's EvalBodyPoseInWorld and
    EvalBodySpatialVelocityInWorld)."""
    R, p, _, V = _forward(joints, columns, bodies, q, v, True)
    nb = bodies.shape[0]
    w = np.empty((nb, 3))
    v_Bo = np.empty((nb, 3))
    for b in range(nb):
        u0, u1, u2 = _cross(
            V[b, 0], V[b, 1], V[b, 2], p[b, 0], p[b, 1], p[b, 2]
        )
        w[b, 0], w[b, 1], w[b, 2] = V[b, 0], V[b, 1], V[b, 2]
        v_Bo[b, 0] = V[b, 3] + u0
        v_Bo[b, 1] = V[b, 4] + u1
        v_Bo[b, 2] = V[b, 5] + u2
    return R, p, w, v_Bo


@njit(cache=True)
def points_and_jacobians(
    joints, columns, bodies, nv, q, point_body, p_BQ, want_J
):
    """Points Q fixed in bodies and their translational Jacobians.

    Args:
      point_body: (m,) BodyIndex of each point's body; p_BQ: (m, 3) [m].
      want_J: (m,) bool, rows whose Jacobian is wanted (others stay 0).
      nv: the plant's number of velocities.
    Returns:
      p_WQ (m, 3) [m], Jv_WQ (m, 3, nv) = ∂v_WQ/∂v in W.
    """
    R, p, xi, _ = _forward(joints, columns, bodies, q, q, False)
    m = point_body.shape[0]
    p_WQ = np.empty((m, 3))
    J = np.zeros((m, 3, nv))
    for k in range(m):
        b = point_body[k]
        for r in range(3):
            p_WQ[k, r] = (
                p[b, r]
                + R[b, r, 0] * p_BQ[k, 0]
                + R[b, r, 1] * p_BQ[k, 1]
                + R[b, r, 2] * p_BQ[k, 2]
            )
        if not want_J[k]:
            continue
        j = bodies[b].joint
        while j >= 0:
            joint = joints[j]
            for c in range(
                joint.first_column, joint.first_column + joint.num_columns
            ):
                # v_Q = b + a × p_Q for the column's twist ξ = (a, b).
                u0, u1, u2 = _cross(
                    xi[c, 0],
                    xi[c, 1],
                    xi[c, 2],
                    p_WQ[k, 0],
                    p_WQ[k, 1],
                    p_WQ[k, 2],
                )
                i = columns[c].v_index
                J[k, 0, i] += xi[c, 3] + u0
                J[k, 1, i] += xi[c, 4] + u1
                J[k, 2, i] += xi[c, 5] + u2
            j = bodies[joint.parent].joint
    return p_WQ, J


@njit(cache=True)
def momentum_terms(joints, columns, bodies, q, v):
    """(p, τ_g, Ṁv − Cv), each (nc,) in column order (= the plant's v for
    a whole-plant model): the generalized momentum M(q) v, Drake's
    generalized gravity force (−g(q) in M q̈ + C q̇ + g = τ) and
    Ṁ v − C(q, v) v (= Cᵀ(q, q̇) q̇ for 1-DoF joints). See the module
    docstring for the subtree-momentum formulas."""
    R, p, xi, V = _forward(joints, columns, bodies, q, v, True)
    nb = bodies.shape[0]
    # Per body: spatial momentum (angular, linear) and gravity wrench
    # (moment, force), about O in W.
    H = np.zeros((nb, 6))
    G = np.zeros((nb, 6))
    for b in range(nb):
        body = bodies[b]
        m = body.mass
        if m == 0.0 or body.joint < 0:
            continue
        Rb = R[b]
        I = body.I_com_B
        c = body.com_B
        # CoM in W, angular velocity in B.
        cw0 = p[b, 0] + Rb[0, 0] * c[0] + Rb[0, 1] * c[1] + Rb[0, 2] * c[2]
        cw1 = p[b, 1] + Rb[1, 0] * c[0] + Rb[1, 1] * c[1] + Rb[1, 2] * c[2]
        cw2 = p[b, 2] + Rb[2, 0] * c[0] + Rb[2, 1] * c[1] + Rb[2, 2] * c[2]
        w0, w1, w2 = V[b, 0], V[b, 1], V[b, 2]
        wB0 = Rb[0, 0] * w0 + Rb[1, 0] * w1 + Rb[2, 0] * w2
        wB1 = Rb[0, 1] * w0 + Rb[1, 1] * w1 + Rb[2, 1] * w2
        wB2 = Rb[0, 2] * w0 + Rb[1, 2] * w1 + Rb[2, 2] * w2
        h0 = I[0, 0] * wB0 + I[0, 1] * wB1 + I[0, 2] * wB2
        h1 = I[1, 0] * wB0 + I[1, 1] * wB1 + I[1, 2] * wB2
        h2 = I[2, 0] * wB0 + I[2, 1] * wB1 + I[2, 2] * wB2
        # Velocity of the CoM: v_O + ω × p_cm.
        x0, x1, x2 = _cross(w0, w1, w2, cw0, cw1, cw2)
        l0 = m * (V[b, 3] + x0)
        l1 = m * (V[b, 4] + x1)
        l2 = m * (V[b, 5] + x2)
        y0, y1, y2 = _cross(cw0, cw1, cw2, l0, l1, l2)
        H[b, 0] = Rb[0, 0] * h0 + Rb[0, 1] * h1 + Rb[0, 2] * h2 + y0
        H[b, 1] = Rb[1, 0] * h0 + Rb[1, 1] * h1 + Rb[1, 2] * h2 + y1
        H[b, 2] = Rb[2, 0] * h0 + Rb[2, 1] * h1 + Rb[2, 2] * h2 + y2
        H[b, 3], H[b, 4], H[b, 5] = l0, l1, l2
        f0 = m * body.gravity_W[0]
        f1 = m * body.gravity_W[1]
        f2 = m * body.gravity_W[2]
        g0, g1, g2 = _cross(cw0, cw1, cw2, f0, f1, f2)
        G[b, 0], G[b, 1], G[b, 2] = g0, g1, g2
        G[b, 3], G[b, 4], G[b, 5] = f0, f1, f2
    # Subtree sums, children before parents.
    for j in range(joints.shape[0] - 1, -1, -1):
        C = joints[j].child
        P = joints[j].parent
        for r in range(6):
            H[P, r] += H[C, r]
            G[P, r] += G[C, r]
    nc = columns.shape[0]
    momentum = np.empty(nc)
    tau_g = np.empty(nc)
    mdot_minus_c = np.empty(nc)
    for j in range(joints.shape[0]):
        joint = joints[j]
        C = joint.child
        P = joint.parent
        first = joint.first_column
        last = first + joint.num_columns
        # Velocity of Mo relative to F, in W (planar and floating joints).
        s0 = s1 = s2 = 0.0
        if joint.kind == _PLANAR or joint.kind == _QUATERNION_FLOATING:
            for k in range(first, last):
                if columns[k].kind == _PRISMATIC:
                    vk = v[columns[k].v_index]
                    s0 += xi[k, 3] * vk
                    s1 += xi[k, 4] * vk
                    s2 += xi[k, 5] * vk
        o0, o1, o2 = V[P, 0], V[P, 1], V[P, 2]
        for k in range(first, last):
            i = columns[k].v_index
            a0, a1, a2 = xi[k, 0], xi[k, 1], xi[k, 2]
            b0, b1, b2 = xi[k, 3], xi[k, 4], xi[k, 5]
            momentum[i] = columns[k].reflected_inertia * v[i]
            tau_g[i] = 0.0
            for r in range(6):
                momentum[i] += xi[k, r] * H[C, r]
                tau_g[i] += xi[k, r] * G[C, r]
            # ξ̇ = V_P ×ₘ ξ = (ω × a, ω × b + v_O × a) (+ (0, ṗ × a)).
            d0, d1, d2 = _cross(o0, o1, o2, a0, a1, a2)
            e0, e1, e2 = _cross(o0, o1, o2, b0, b1, b2)
            f0, f1, f2 = _cross(V[P, 3], V[P, 4], V[P, 5], a0, a1, a2)
            g0, g1, g2 = _cross(s0, s1, s2, a0, a1, a2)
            mdot_minus_c[i] = (
                d0 * H[C, 0]
                + d1 * H[C, 1]
                + d2 * H[C, 2]
                + (e0 + f0 + g0) * H[C, 3]
                + (e1 + f1 + g1) * H[C, 4]
                + (e2 + f2 + g2) * H[C, 5]
            )
    return momentum, tau_g, mdot_minus_c


@njit(cache=True)
def _poses_into_slots(
    joints, columns, bodies, q, point_body, slots, R_base, p_base
):
    """Copies of (R_base, p_base) with rows ``slots[j]`` set to the pose of
    body ``point_body[j]``."""
    R, p, _, _ = _forward(joints, columns, bodies, q, q, False)
    R_out = R_base.copy()
    p_out = p_base.copy()
    for j in range(slots.shape[0]):
        R_out[slots[j]] = R[point_body[j]]
        p_out[slots[j]] = p[point_body[j]]
    return R_out, p_out


class TreeKinematics:
    """Positions and translational Jacobians (w.r.t. v, in W) of points
    fixed on frames of a plant, from q, without a plant Context.

    Use :meth:`create` (returns None for plants the kernel does not model,
    so that the caller keeps Drake's own kinematics)."""

    def __init__(self, plant, frames, p_FQ):
        self._plant = plant
        self._frames = list(frames)
        self._p_FQ = [np.asarray(p, dtype=float).reshape(3) for p in p_FQ]
        self._bodies = [frame.body() for frame in self._frames]
        self._model = tree_model(
            plant, bodies=[body.index() for body in self._bodies]
        )
        self._point_body = np.array(
            [int(body.index()) for body in self._bodies], dtype=np.int64
        )
        self._p_BQ = np.array(
            [
                frame.GetFixedPoseInBodyFrame().multiply(p)
                for frame, p in zip(self._frames, self._p_FQ)
            ],
            dtype=float,
        ).reshape(-1, 3)
        self._all = np.ones(len(self._frames), dtype=np.bool_)

    @classmethod
    def create(cls, plant, frames, p_FQ, check_tolerance=1e-9, seed=0):
        """A TreeKinematics for the points p_FQ[k] on frames[k], or None if
        a joint on their paths is not one the kernel models or the kernel
        disagrees with Drake by more than ``check_tolerance`` at the
        default and 3 random configurations."""
        try:
            kinematics = cls(plant, frames, p_FQ)
        except UnsupportedJointError:
            return None
        if kinematics.max_error_against_drake(seed) > check_tolerance:
            return None
        return kinematics

    def num_points(self):
        return self._point_body.shape[0]

    def points_and_jacobians(self, q, which=None):
        """p_WQ (m, 3) [m] and Jv_WQ (m, 3, nv) for the plant's full q;
        Jacobian rows of points not in ``which`` (boolean mask) are 0."""
        model = self._model
        return points_and_jacobians(
            model.joints,
            model.columns,
            model.bodies,
            model.num_velocities,
            q,
            self._point_body,
            self._p_BQ,
            self._all if which is None else which,
        )

    def body_poses(self, q):
        """(R_WB (m, 3, 3), p_WB (m, 3)): the pose in W of the body of each
        point's frame, for the plant's full q."""
        model = self._model
        R, p = body_poses(model.joints, model.columns, model.bodies, q)
        return R[self._point_body], p[self._point_body]

    def frame_poses(self, q, slots, R_base, p_base):
        """Copies of (R_base (n, 3, 3), p_base (n, 3)) whose rows
        ``slots[k]`` hold the pose of point k's body, for the plant's full
        q."""
        model = self._model
        return _poses_into_slots(
            model.joints,
            model.columns,
            model.bodies,
            q,
            self._point_body,
            slots,
            R_base,
            p_base,
        )

    def max_error_against_drake(self, seed=0):
        """Largest difference of points, Jacobians and body poses from
        Drake's (CalcPointsPositions, CalcJacobianTranslationalVelocity,
        EvalBodyPoseInWorld) at the default and 3 random configurations."""
        plant = self._plant
        world = plant.world_frame()
        context = plant.CreateDefaultContext()
        q0 = plant.GetPositions(context).copy()
        rng = np.random.default_rng(seed)
        worst = 0.0
        for trial in range(4):
            q = q0 if trial == 0 else random_positions(self._model, q0, rng)
            plant.SetPositions(context, q)
            p, J = self.points_and_jacobians(q)
            R, p_B = self.body_poses(q)
            for k, (frame, p_FQ) in enumerate(zip(self._frames, self._p_FQ)):
                X_WB = plant.EvalBodyPoseInWorld(context, self._bodies[k])
                p_ref = plant.CalcPointsPositions(
                    context, frame, p_FQ, world
                ).ravel()
                J_ref = plant.CalcJacobianTranslationalVelocity(
                    context, JacobianWrtVariable.kV, frame, p_FQ, world, world
                )
                worst = max(
                    worst,
                    np.abs(p[k] - p_ref).max(),
                    np.abs(J[k] - J_ref).max(),
                    np.abs(R[k] - X_WB.rotation().matrix()).max(),
                    np.abs(p_B[k] - X_WB.translation()).max(),
                )
        return worst
