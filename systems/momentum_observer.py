"""Generalized-momentum residual observer (seed §6.1, De Luca's residual).

The residual

    r(t) = K_I ( p(t) − ∫₀ᵗ (τ + Cᵀ(q, q̇) q̇ − g(q) + r) ds ),   p = M(q) q̇,

obeys ṙ = K_I (τ_ext − r): each component is a first-order, unit-gain
low-pass of the external joint torque τ_ext, so ‖r‖ > r_th detects a contact
and r ≈ J_cᵀ F_c lets the contact force be estimated
(:mod:`systems.contact_force_estimator`).

Drake gives M(q), the bias C(q, q̇) q̇ and the gravity term, but not Cᵀ q̇.
Two exact ways are implemented (``coriolis_method``):

* "autodiff": Cᵀ q̇ = Ṁ q̇ − C q̇ (since Ṁ = C + Cᵀ), with Ṁ the directional
  derivative of M along q̇ from one AutoDiff derivative of CalcMassMatrix.
  Works for any plant; ~200 µs for 7 joints (AutoDiff kinematics).
* "spatial" (default when every joint is a 1-DoF revolute or prismatic
  joint): Cᵀ q̇ = ∂T/∂q with T = ½ q̇ᵀ M q̇ the kinetic energy. Moving q_i
  moves the subtree outboard of joint i rigidly by the joint's twist ξ_i,
  which changes the velocity of the rest of the robot relative to it by
  −ξ_i × V_i (V_i the spatial velocity of joint i's child body), so
  ∂T/∂q_i = −H_iᵀ (ξ_i × V_i) with H_i the spatial momentum of the subtree
  (all about the world origin, in W). Only double-precision poses and
  velocities: a few tens of µs.

The tests check both against finite differences of ∂T/∂q and of M.

Discrete implementation at the control period h (default 5 ms): the torque τ
sampled at t_k is the zero-order-hold command applied over [t_k, t_k + h)
(the convention of a digital joint controller whose plant steps at h). With
e_k = p_0 + ∫₀^{t_k}(…):

    e_{k+1} = e_k + h (τ_k + ½(γ_k + γ_{k+1}) + r_k)     (trapezoidal in γ)
    r_{k+1} = K_I (p_{k+1} − e_{k+1}),                   γ = Cᵀq̇ − g − D q̇

(D: the model's viscous joint damping; zero for a damping-free model). The
discrete residual is the first-order filter r_{k+1} = (1 − hK) r_k + hK τ_ext
up to the integration error, so h K_I < 1 is required.
"""

import dataclasses

import numpy as np
from numba import njit
from pydrake.autodiffutils import ExtractGradient, InitializeAutoDiff
from pydrake.common.value import AbstractValue
from pydrake.multibody.tree import BodyIndex
from pydrake.systems.framework import LeafSystem, ValueProducer

from systems.config import require, require_non_negative, require_positive


@dataclasses.dataclass
class MomentumObserverConfig:
    """Momentum observer parameters.

    Attributes:
      period: update period h [s] (the control cycle; seed: 5 ms).
      gain: K_I [1/s], the same for every joint, unless ``gains`` is given.
        Time constant of the residual's response is 1/K_I.
      gains: optional per-joint K_I [1/s] (length = the plant's nv).
      residual_threshold: r_th [N m]; ``contact_detected`` is ‖r‖₂ > r_th.
        Default 5 N m: for the LWR IV in 60 s of free motion near its speed
        limits with every link mass off by ±5 % in the model, max ‖r‖ was
        3.8 N m (analysis/contact_false_detection.py).
      integration: "trapezoidal" (default) or "euler" quadrature of the
        model terms γ = Cᵀq̇ − g − Dq̇ between samples.
      coriolis_method: "spatial" (1-DoF revolute/prismatic joints only;
        falls back to "autodiff" otherwise) or "autodiff" (any plant); see
        the module docstring.
      offset: time [s] of the first update (updates at offset + k·period).
        The torque read at an update must be the one applied from then
        over the next period. With a plant stepping at the period and a
        feedthrough controller, that holds with offset 0. With a plant
        stepping at δ < period under a zero-order-held controller updated at
        k·period, use offset = δ: Drake's plant step at k·period still reads
        the hold's previous value, so the new torque acts from k·period + δ.
    """
    period: float = 0.005
    gain: float = 50.0
    gains: list[float] = dataclasses.field(default_factory=list)
    residual_threshold: float = 5.0
    integration: str = "trapezoidal"
    offset: float = 0.0
    coriolis_method: str = "spatial"

    def validate(self):
        require_positive(self, "period", "gain")
        require_non_negative(self, "residual_threshold", "offset")
        require(self.offset < self.period, self, "offset",
                f"must be < period = {self.period} s")
        require(all(np.isfinite(g) and g > 0 for g in self.gains), self,
                "gains", "every gain must be a finite number > 0 [1/s]")
        largest = max(self.gains) if self.gains else self.gain
        require(largest * self.period < 1.0, self,
                "gain" if not self.gains else "gains",
                f"period * gain must be < 1 for a monotone discrete filter "
                f"(period = {self.period} s)")
        require(self.integration in ("trapezoidal", "euler"), self,
                "integration", "must be 'trapezoidal' or 'euler'")
        require(self.coriolis_method in ("spatial", "autodiff"), self,
                "coriolis_method", "must be 'spatial' or 'autodiff'")

    def gain_vector(self, nv):
        if self.gains:
            require(len(self.gains) == nv, self, "gains",
                    f"must have one gain per velocity (nv = {nv})")
            return np.asarray(self.gains, dtype=float)
        return np.full(nv, float(self.gain))


class DynamicsWorkspace:
    """Per-context scratch of the observer's model: a double and an AutoDiff
    plant context. Lives in a cache entry, never on the system; copying it
    (context cloning) makes fresh contexts."""

    def __init__(self, plant, plant_ad, parameter_context=None,
                 method="autodiff"):
        self.plant = plant
        self.plant_ad = plant_ad
        self.parameter_context = parameter_context
        self.method = method
        if parameter_context is None:
            self.context = plant.CreateDefaultContext()
            self.context_ad = plant_ad.CreateDefaultContext()
        else:
            # The model's parameters (masses, inertias) from the given
            # context, in both scalar types.
            self.context = parameter_context.Clone()
            self.context_ad = plant_ad.CreateDefaultContext()
            self.context_ad.SetTimeStateAndParametersFrom(parameter_context)
        self.spatial = SpatialTreeData(plant, self.context) \
            if method == "spatial" else None

    def __deepcopy__(self, memo):
        return DynamicsWorkspace(self.plant, self.plant_ad,
                                 self.parameter_context, self.method)

    def __copy__(self):
        return self.__deepcopy__(None)


def joint_damping_vector(plant):
    """(nv,) viscous damping [N m s/rad] of every joint of ``plant``."""
    damping = np.zeros(plant.num_velocities())
    for index in plant.GetJointIndices():
        joint = plant.get_joint(index)
        n = joint.num_velocities()
        if n:
            damping[joint.velocity_start():joint.velocity_start() + n] = \
                joint.default_damping_vector()
    return damping


def spatial_method_supported(plant):
    """True if every joint with velocities is a 1-DoF revolute or prismatic
    joint (what :class:`SpatialTreeData` handles)."""
    for index in plant.GetJointIndices():
        joint = plant.get_joint(index)
        if joint.num_velocities() == 0:
            continue
        if joint.num_velocities() != 1 or joint.type_name() not in (
                "revolute", "prismatic"):
            return False
    return True


class SpatialTreeData:
    """Constant data of the "spatial" Cᵀq̇: the joints in topological order
    with their fixed frames, axes and kinds; the subtree matrix; body
    inertias (from the parameters of ``context`` at construction). The
    kernel recomputes the body poses and velocities from (q, v) itself, so a
    step makes no per-body Python calls; a self-check against Drake's
    kinematics at construction guards it (``kinematics_ok``)."""

    def __init__(self, plant, context):
        nv, nb = plant.num_velocities(), plant.num_bodies()
        bodies = [plant.get_body(BodyIndex(b)) for b in range(nb)]
        inertias = [b.CalcSpatialInertiaInBodyFrame(context) for b in bodies]
        self.mass = np.array([M.get_mass() for M in inertias])
        self.com_B = np.array([M.get_com() for M in inertias])
        self.I_Bo_B = np.array([M.CalcRotationalInertia().CopyToFullMatrix3()
                                for M in inertias])
        # The world body's inertia is NaN: it never moves, count it as zero.
        for array in (self.mass, self.com_B, self.I_Bo_B):
            array[~np.isfinite(array)] = 0.0
        joints = [plant.get_joint(j) for j in plant.GetJointIndices()]
        by_child = {int(j.child_body().index()): j for j in joints}
        # Topological order: a joint after the joint of its parent body.
        order, placed = [], {0}
        while len(order) < len(joints):
            progress = False
            for joint in joints:
                child = int(joint.child_body().index())
                if child not in placed and \
                        int(joint.parent_body().index()) in placed:
                    order.append(joint)
                    placed.add(child)
                    progress = True
            if not progress:
                raise ValueError("SpatialTreeData: the joints do not form a "
                                 "tree rooted at the world")
        nj = len(order)
        self.parent = np.array([int(j.parent_body().index()) for j in order])
        self.child_of_joint = np.array([int(j.child_body().index())
                                        for j in order])
        self.kind = np.zeros(nj, dtype=np.int64)  # 0 weld, 1 rev., 2 prism.
        self.axis_F = np.zeros((nj, 3))
        self.q_index = np.zeros(nj, dtype=np.int64)
        self.v_index = np.full(nj, -1, dtype=np.int64)
        self.X_PF = np.zeros((nj, 3, 4))
        self.X_MC = np.zeros((nj, 3, 4))
        self.X_FM_weld = np.zeros((nj, 3, 4))
        for n, joint in enumerate(order):
            self.X_PF[n] = joint.frame_on_parent().GetFixedPoseInBodyFrame() \
                .GetAsMatrix34()
            self.X_MC[n] = joint.frame_on_child().GetFixedPoseInBodyFrame() \
                .inverse().GetAsMatrix34()
            self.X_FM_weld[n] = np.eye(4)[:3]
            name = joint.type_name()
            if name == "revolute":
                self.kind[n], self.axis_F[n] = 1, joint.revolute_axis()
            elif name == "prismatic":
                self.kind[n], self.axis_F[n] = 2, joint.translation_axis()
            elif name == "weld":
                self.X_FM_weld[n] = joint.X_FM().GetAsMatrix34()
            else:
                raise ValueError(f"SpatialTreeData: joint type {name!r}")
            if joint.num_velocities():
                self.q_index[n] = joint.position_start()
                self.v_index[n] = joint.velocity_start()
        # subtree[i, b] = 1 if body b is outboard of the joint with velocity
        # index i (welded bodies included).
        self.subtree = np.zeros((nv, nb))
        self.joint_of_velocity = np.zeros(nv, dtype=np.int64)
        for n in range(nj):
            if self.v_index[n] >= 0:
                self.joint_of_velocity[self.v_index[n]] = n
        for b in range(nb):
            node = b
            while node in by_child:
                joint = by_child[node]
                if joint.num_velocities():
                    self.subtree[joint.velocity_start(), b] = 1.0
                node = int(joint.parent_body().index())
        self.kinematics_ok = self._self_check(plant)

    def _self_check(self, plant):
        """Compares the kernel's body poses and velocities with Drake's at a
        random state."""
        rng = np.random.default_rng(0)
        context = plant.CreateDefaultContext()
        q = rng.uniform(-1, 1, plant.num_positions())
        v = rng.uniform(-1, 1, plant.num_velocities())
        plant.SetPositions(context, q)
        plant.SetVelocities(context, v)
        R, p, w, v_Bo = _tree_kinematics(
            q, v, self.parent, self.child_of_joint, self.kind, self.axis_F,
            self.q_index, self.v_index, self.X_PF, self.X_MC,
            self.X_FM_weld, plant.num_bodies())
        for b in range(plant.num_bodies()):
            body = plant.get_body(BodyIndex(b))
            X = plant.EvalBodyPoseInWorld(context, body).GetAsMatrix34()
            V = plant.EvalBodySpatialVelocityInWorld(context, body)
            if not (np.allclose(R[b], X[:, :3], atol=1e-9) and
                    np.allclose(p[b], X[:, 3], atol=1e-9) and
                    np.allclose(w[b], V.rotational(), atol=1e-9) and
                    np.allclose(v_Bo[b], V.translational(), atol=1e-9)):
                return False
        return True


@njit(cache=True)
def _mv(A, x):
    """3×3 matrix times 3-vector (no BLAS call: these are tiny)."""
    return np.array([A[0, 0] * x[0] + A[0, 1] * x[1] + A[0, 2] * x[2],
                     A[1, 0] * x[0] + A[1, 1] * x[1] + A[1, 2] * x[2],
                     A[2, 0] * x[0] + A[2, 1] * x[1] + A[2, 2] * x[2]])


@njit(cache=True)
def _mm(A, B):
    C = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            C[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + \
                A[i, 2] * B[2, j]
    return C


@njit(cache=True)
def _rotation_about(axis, angle):
    K = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]],
                  [-axis[1], axis[0], 0.0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * _mm(K, K)


@njit(cache=True)
def _tree_kinematics(q, v, parent, child, kind, axis_F, q_index, v_index,
                     X_PF, X_MC, X_FM_weld, num_bodies):
    """Body poses (R_WB, p_WBo) and spatial velocities (ω, v_Bo) in W of a
    tree of weld/revolute/prismatic joints (joints in topological order)."""
    R = np.zeros((num_bodies, 3, 3))
    p = np.zeros((num_bodies, 3))
    w = np.zeros((num_bodies, 3))
    vel = np.zeros((num_bodies, 3))
    R[0] = np.eye(3)
    for n in range(len(parent)):
        P, C = parent[n], child[n]
        R_F = _mm(R[P], X_PF[n, :, :3])
        p_F = p[P] + _mv(R[P], X_PF[n, :, 3])
        a_W = _mv(R_F, axis_F[n])
        if kind[n] == 1:
            R_M = _mm(R_F, _rotation_about(axis_F[n], q[q_index[n]]))
            p_M = p_F
        elif kind[n] == 2:
            R_M = R_F.copy()
            p_M = p_F + a_W * q[q_index[n]]
        else:
            R_M = _mm(R_F, X_FM_weld[n, :, :3])
            p_M = p_F + _mv(R_F, X_FM_weld[n, :, 3])
        R[C] = _mm(R_M, X_MC[n, :, :3])
        p[C] = p_M + _mv(R_M, X_MC[n, :, 3])
        w[C] = w[P]
        vel[C] = vel[P] + _cross(w[P], p[C] - p[P])
        if kind[n] == 1:
            qd = v[v_index[n]]
            w[C] = w[C] + a_W * qd
            vel[C] = vel[C] + _cross(a_W, p[C] - p_M) * qd
        elif kind[n] == 2:
            vel[C] = vel[C] + a_W * v[v_index[n]]
    return R, p, w, vel


def _coriolis_transpose_spatial(workspace, q, v):
    """Cᵀq̇ = ∂T/∂q by the subtree-momentum formula (module docstring)."""
    data = workspace.spatial
    if data.kinematics_ok:
        R, p_WBo, w, v_Bo = _tree_kinematics(
            q, v, data.parent, data.child_of_joint, data.kind, data.axis_F,
            data.q_index, data.v_index, data.X_PF, data.X_MC,
            data.X_FM_weld, len(data.mass))
    else:  # Drake's kinematics (slower: per-body Python calls).
        plant, context = workspace.plant, workspace.context
        poses = plant.get_body_poses_output_port().Eval(context)
        velocities = plant.get_body_spatial_velocities_output_port().Eval(
            context)
        X = np.array([pose.GetAsMatrix34() for pose in poses])
        V = np.array([velocity.get_coeffs() for velocity in velocities])
        R = np.ascontiguousarray(X[:, :, :3])
        p_WBo = np.ascontiguousarray(X[:, :, 3])
        w, v_Bo = np.ascontiguousarray(V[:, :3]), np.ascontiguousarray(
            V[:, 3:])
    return _coriolis_transpose_kernel(
        R, p_WBo, w, v_Bo, data.mass, data.com_B, data.I_Bo_B, data.subtree,
        data.joint_of_velocity, data.parent, data.child_of_joint, data.kind,
        data.axis_F, data.X_PF)


@njit(cache=True)
def _cross(a, b):
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


@njit(cache=True)
def _coriolis_transpose_kernel(R, p_WBo, w, v_Bo, mass, com_B, I_Bo_B,
                               subtree, joint_of_velocity, parent, child,
                               kind, axis_F, X_PF):
    """∂T/∂q_i = −H_iᵀ (ξ_i × V_i), everything about the world origin O in
    W (see the module docstring). Bodies n: pose (R, p_WBo), spatial
    velocity (w, v_Bo) at Bo. For velocity i: its joint's axis a in W and,
    for a revolute joint, a point o on the axis (the origin of frame F)."""
    nb = R.shape[0]
    angular = np.zeros((nb, 3))
    linear = np.zeros((nb, 3))
    for n in range(nb):
        c_W = _mv(R[n], com_B[n])
        I_W = _mm(_mm(R[n], I_Bo_B[n]), R[n].T.copy())
        lin = mass[n] * (v_Bo[n] + _cross(w[n], c_W))
        linear[n] = lin
        angular[n] = _mv(I_W, w[n]) + mass[n] * _cross(c_W, v_Bo[n]) + \
            _cross(p_WBo[n], lin)
    H_ang = subtree @ angular
    H_lin = subtree @ linear
    nv = joint_of_velocity.shape[0]
    out = np.zeros(nv)
    for i in range(nv):
        j = joint_of_velocity[i]
        k = child[j]
        P = parent[j]
        R_F = _mm(R[P], X_PF[j, :, :3])
        a = _mv(R_F, axis_F[j])
        if kind[j] == 1:
            o = p_WBo[P] + _mv(R[P], X_PF[j, :, 3])
            b = _cross(o, a)
        else:
            b = a
            a = np.zeros(3)
        omega = w[k]
        v_O = v_Bo[k] - _cross(omega, p_WBo[k])
        out[i] = -(H_ang[i] @ _cross(a, omega) +
                   H_lin[i] @ (_cross(a, v_O) + _cross(b, omega)))
    return out


def mass_matrix_derivative(workspace, q, v):
    """Ṁ = Σ_i ∂M/∂q_i q̇_i [kg m²/s] at (q, v), exact (AutoDiff, one
    directional derivative along q̇ = N(q) v)."""
    plant, context = workspace.plant, workspace.context
    plant.SetPositions(context, q)
    qdot = plant.MapVelocityToQDot(context, v)
    workspace.plant_ad.SetPositions(
        workspace.context_ad, InitializeAutoDiff(q, qdot.reshape(-1, 1)))
    M_ad = workspace.plant_ad.CalcMassMatrix(workspace.context_ad)
    nv = len(v)
    return ExtractGradient(M_ad.reshape(-1)).reshape(nv, nv)


def momentum_and_model_torque(workspace, q, v, damping):
    """Returns (p, γ, Cᵀq̇): generalized momentum p = M q̇ [kg m²/s] and the
    model torque γ = Cᵀ(q, q̇) q̇ − g(q) − D q̇ [N m] of the momentum dynamics
    ṗ = τ + γ + τ_ext."""
    plant, context = workspace.plant, workspace.context
    if workspace.spatial is not None:
        plant.SetPositions(context, q)
        plant.SetVelocities(context, v)
        Ct_v = _coriolis_transpose_spatial(workspace, q, v)
        M = plant.CalcMassMatrix(context)
    else:
        M_dot = mass_matrix_derivative(workspace, q, v)
        plant.SetVelocities(context, v)
        M = plant.CalcMassMatrix(context)
        Ct_v = M_dot @ v - plant.CalcBiasTerm(context)
    # Drake's tau_g is the generalized gravity force, i.e. −g(q) in the
    # robotics convention M q̈ + C q̇ + g = τ.
    tau_g = plant.CalcGravityGeneralizedForces(context)
    return M @ v, Ct_v + tau_g - damping * v, Ct_v


def coriolis_transpose_times_velocity(workspace, q, v):
    """Cᵀ(q, q̇) q̇ [N m], exact, for the Christoffel-consistent C
    (Ṁ − 2C skew)."""
    return momentum_and_model_torque(
        workspace, q, v, np.zeros(len(v)))[2]


# Layout of the observer's discrete state vector.
def _state_slices(nv):
    return dict(e=slice(0, nv), r=slice(nv, 2 * nv),
                tau_prev=slice(2 * nv, 3 * nv),
                gamma_prev=slice(3 * nv, 4 * nv),
                initialized=4 * nv, valid=4 * nv + 1)


def observer_step(state, q, v, tau, workspace, damping, gains, period,
                  trapezoidal=True):
    """One discrete observer update (pure function of its arguments except
    the scratch ``workspace``). ``state`` is the (4 nv + 2,) vector; returns
    the next one. Non-finite inputs: the state is held and ``valid`` = 0."""
    if not (_all_finite(q) and _all_finite(v) and _all_finite(tau)):
        out = state.copy()
        out[4 * len(v) + 1] = 0.0
        return out
    p, gamma, _ = momentum_and_model_torque(workspace, q, v, damping)
    return _observer_update(state, p, gamma, tau, gains, period,
                            trapezoidal)


@njit(cache=True)
def _all_finite(x):
    for value in x:
        if not np.isfinite(value):
            return False
    return True


@njit(cache=True)
def _observer_update(state, p, gamma, tau, gains, period, trapezoidal):
    """The residual recursion on the state layout of :func:`_state_slices`:
    e (nv), r (nv), τ_prev (nv), γ_prev (nv), initialized, valid."""
    nv = len(p)
    out = state.copy()
    if state[4 * nv] < 0.5:
        out[:nv] = p
        out[nv:2 * nv] = 0.0
    else:
        for i in range(nv):
            gamma_prev = state[3 * nv + i]
            gamma_mean = 0.5 * (gamma_prev + gamma[i]) if trapezoidal \
                else gamma_prev
            e = state[i] + period * (state[2 * nv + i] + gamma_mean +
                                     state[nv + i])
            out[i] = e
            out[nv + i] = gains[i] * (p[i] - e)
    out[2 * nv:3 * nv] = tau
    out[3 * nv:4 * nv] = gamma
    out[4 * nv] = 1.0
    out[4 * nv + 1] = 1.0
    return out


class MomentumObserver(LeafSystem):
    """Discrete momentum observer: residual r ≈ τ_ext and a contact flag.

    ``plant`` is the observer's *model* of the robot (any finalized
    MultibodyPlant; it may differ from the simulated one). Its whole state is
    the robot's: q (nq), v (nv). ``model_context`` (optional) is a context of
    ``plant`` whose parameters the model uses instead of the defaults (e.g.
    link masses off by ±5 % with ``body.SetMass(model_context, m)``).

    .. pydrake_system::

        name: MomentumObserver
        input_ports:
        - position
        - velocity
        - torque
        output_ports:
        - residual
        - contact_detected
        - valid

    Ports:
      position: measured q [rad or m] (nq), the model plant's order.
      velocity: measured v [rad/s or m/s] (nv).
      torque: commanded generalized torque τ [N m] (nv), taken as applied
        over [t_k, t_k + period) (zero-order hold).
      residual: r [N m] (nv), estimate of the external joint torque τ_ext.
      contact_detected: 1 if ‖r‖ > residual_threshold, or if the last input
        was invalid (fail towards caution), else 0.
      valid: 1 if the last update had finite inputs; 0 (state held) if not.

    The first update (at t = 0) initialises p(0) and outputs r = 0.
    """

    def __init__(self, plant, config=None, model_context=None):
        super().__init__()
        self._config = config or MomentumObserverConfig()
        self._config.validate()
        self._plant = plant
        self._plant_ad = plant.ToAutoDiffXd()
        self._method = "spatial" if (
            self._config.coriolis_method == "spatial"
            and spatial_method_supported(plant)) else "autodiff"
        self._model_context = None if model_context is None else \
            model_context.Clone()
        nq, nv = plant.num_positions(), plant.num_velocities()
        self._nv = nv
        self._gains = self._config.gain_vector(nv)
        self._damping = joint_damping_vector(plant)
        self._slices = _state_slices(nv)
        self._position_port = self.DeclareVectorInputPort("position", nq)
        self._velocity_port = self.DeclareVectorInputPort("velocity", nv)
        self._torque_port = self.DeclareVectorInputPort("torque", nv)
        self._state_index = self.DeclareDiscreteState(4 * nv + 2)
        self._workspace = self.DeclareCacheEntry(
            "dynamics_workspace",
            ValueProducer(
                allocate=lambda: AbstractValue.Make(DynamicsWorkspace(
                    plant, self._plant_ad, self._model_context,
                    self._method)),
                calc=lambda context, value: None),
            prerequisites_of_calc={self.nothing_ticket()})
        self.DeclarePeriodicDiscreteUpdateEvent(
            self._config.period, self._config.offset, self._UpdateResidual)
        state_ticket = {self.discrete_state_ticket(self._state_index)}
        self._residual_port = self.DeclareVectorOutputPort(
            "residual", nv, self.CalcResidual,
            prerequisites_of_calc=state_ticket)
        self._contact_port = self.DeclareVectorOutputPort(
            "contact_detected", 1, self.CalcContactDetected,
            prerequisites_of_calc=state_ticket)
        self._valid_port = self.DeclareVectorOutputPort(
            "valid", 1, self.CalcValid, prerequisites_of_calc=state_ticket)

    @property
    def config(self):
        return self._config

    def workspace(self, context):
        """The per-context dynamics scratch (for benchmarks and tests)."""
        return self._workspace.Eval(context)

    def _UpdateResidual(self, context, discrete_state):
        state = context.get_discrete_state(self._state_index).get_value()
        new_state = observer_step(
            state, self._position_port.Eval(context),
            self._velocity_port.Eval(context), self._torque_port.Eval(context),
            self._workspace.Eval(context), self._damping, self._gains,
            self._config.period,
            trapezoidal=self._config.integration == "trapezoidal")
        discrete_state.get_mutable_vector(self._state_index).SetFromVector(
            new_state)

    def _state(self, context):
        return context.get_discrete_state(self._state_index).get_value()

    def CalcResidual(self, context, output):
        output.SetFromVector(self._state(context)[self._slices["r"]])

    def CalcContactDetected(self, context, output):
        state = self._state(context)
        invalid = state[self._slices["valid"]] < 0.5 and \
            state[self._slices["initialized"]] > 0.5
        norm = np.linalg.norm(state[self._slices["r"]])
        output.SetAtIndex(0, float(invalid or
                                   norm > self._config.residual_threshold))

    def CalcValid(self, context, output):
        state = self._state(context)
        output.SetAtIndex(0, float(state[self._slices["valid"]] > 0.5
                                   or state[self._slices["initialized"]] < 0.5))

    def residual_output_port(self):
        return self._residual_port

    def contact_detected_output_port(self):
        return self._contact_port
