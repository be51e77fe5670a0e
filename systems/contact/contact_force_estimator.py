"""Contact force estimation from the residual (seed §6.1).

With r ≈ τ_ext = J_cᵀ(q) F_c for a contact force F_c at a point C of a robot
body, the force is estimated by pseudo-inversion

    F̂_c = (J_cᵀ(q))# r,

and for several simultaneous contacts the translational Jacobians are
stacked: (F̂_1; F̂_2; …) = (J_1ᵀ J_2ᵀ …)# r. Components of F_c in the null
space of J_cᵀ produce no joint torque and cannot be recovered: F̂ is the
projection of the true force onto range(J_c), i.e. F̂ = (I − P_N) F_c with
P_N the orthogonal projector onto N(J_cᵀ). The estimator reports P_N and the
rank.

Per step the contact Jacobians come from the tree kernel
(:func:`closerange.systems.common.kinematics.points_and_jacobians`) and the
pseudo-inverse from a small compiled Jacobi SVD (:func:`pseudo_inverse`).
"""

import dataclasses

import numpy as np
from numba import njit
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem, ValueProducer

from closerange.systems.common.config import (
    require,
    require_positive,
    validate_config,
)
from closerange.systems.common.kinematics import (
    points_and_jacobians,
    tree_model,
)


@dataclasses.dataclass
class ContactLocation:
    """A located contact: point C fixed in body B.

    Attributes:
      body_index: int(BodyIndex) of B in the plant the estimator uses (an
        int, so that the value can be copied with the context).
      p_BoC_B: (3,) position of C [m] from B's origin, in B.
    """

    body_index: int
    p_BoC_B: np.ndarray

    def __post_init__(self):
        self.body_index = int(self.body_index)
        self.p_BoC_B = np.asarray(self.p_BoC_B, dtype=float).reshape(3)

    def __deepcopy__(self, memo):
        # Drake copies abstract values (e.g. a source's output) every step;
        # this is ~10× cheaper than the generic dataclass deep copy.
        return ContactLocation(self.body_index, self.p_BoC_B.copy())


@dataclasses.dataclass
class ContactForceEstimatorConfig:
    """Attributes:
    max_contacts: number of simultaneous contacts the stacked estimate
      supports (output size 3 · max_contacts).
    relative_singular_value_tolerance: singular values of J_cᵀ below this
      fraction of the largest are treated as zero (those directions are
      reported as unobservable instead of being amplified).
    """

    max_contacts: int = 1
    relative_singular_value_tolerance: float = 1e-3

    def validate(self):
        require(
            isinstance(self.max_contacts, int)
            and not isinstance(self.max_contacts, bool)
            and self.max_contacts >= 1,
            self,
            "max_contacts",
            "must be an integer >= 1",
        )
        require_positive(self, "relative_singular_value_tolerance")
        require(
            self.relative_singular_value_tolerance < 1,
            self,
            "relative_singular_value_tolerance",
            "must be < 1",
        )


@dataclasses.dataclass
class ContactForceEstimate:
    """Result of one estimate.

    Attributes:
      forces_W: (m, 3) estimated forces F̂_i [N], in W, one per contact.
      unobservable_projector: (3m, 3m) orthogonal projector P_N onto
        N(J_cᵀ): P_N F_true is the part of any true force that r cannot see.
      rank: rank of J_cᵀ (number of observable force directions).
      singular_values: of J_cᵀ [m].
    """

    forces_W: np.ndarray
    unobservable_projector: np.ndarray
    rank: int
    singular_values: np.ndarray


def estimate_contact_forces(J_c, residual, relative_tolerance=1e-3):
    """F̂ = (J_cᵀ)# r for stacked translational Jacobians ``J_c`` (3m, nv)
    and a residual (nv,): a ContactForceEstimate (the estimator's own
    arithmetic, :func:`pseudo_inverse`)."""
    J_c = np.asarray(J_c, dtype=float)
    m = J_c.shape[0] // 3
    forces, projector, rank, s = pseudo_inverse(
        np.ascontiguousarray(J_c.T),
        np.asarray(residual, dtype=float),
        relative_tolerance,
        m,
    )
    return ContactForceEstimate(forces.reshape(m, 3), projector, int(rank), s)


@njit(cache=True)
def _jacobi_svd(A):
    """One-sided (Hestenes) Jacobi SVD of a small (r, n) matrix: returns
    (W, s, V) with A V = W, the columns of W orthogonal with norms s
    (descending), V (n, n) orthogonal. Accurate to rounding for the tiny
    J_cᵀ here, and without LAPACK's call and workspace overhead."""
    rows, n = A.shape
    W = A.copy()
    V = np.zeros((n, n))
    for k in range(n):
        V[k, k] = 1.0
    for _ in range(60):
        rotated = False
        for a in range(n - 1):
            for b in range(a + 1, n):
                alpha = beta = gamma = 0.0
                for i in range(rows):
                    alpha += W[i, a] * W[i, a]
                    beta += W[i, b] * W[i, b]
                    gamma += W[i, a] * W[i, b]
                if gamma == 0.0 or abs(gamma) <= 1e-15 * np.sqrt(alpha * beta):
                    continue
                rotated = True
                zeta = (beta - alpha) / (2.0 * gamma)
                t = (1.0 if zeta >= 0 else -1.0) / (
                    abs(zeta) + np.sqrt(1.0 + zeta * zeta)
                )
                c = 1.0 / np.sqrt(1.0 + t * t)
                s = c * t
                for i in range(rows):
                    wa, wb = W[i, a], W[i, b]
                    W[i, a] = c * wa - s * wb
                    W[i, b] = s * wa + c * wb
                for i in range(n):
                    va, vb = V[i, a], V[i, b]
                    V[i, a] = c * va - s * vb
                    V[i, b] = s * va + c * vb
        if not rotated:
            break
    norms = np.empty(n)
    for k in range(n):
        total = 0.0
        for i in range(rows):
            total += W[i, k] * W[i, k]
        norms[k] = np.sqrt(total)
    order = np.argsort(-norms)
    return W[:, order].copy(), norms[order].copy(), V[:, order].copy()


@njit(cache=True)
def pseudo_inverse(JT, residual, relative_tolerance, max_contacts):
    """F̂ = (J_cᵀ)# r by a Jacobi SVD of J_cᵀ (nv, 3m) with a relative
    singular-value cut-off, padded to ``max_contacts``: (forces (3M,),
    P_N (3M, 3M) with identity for unused slots, rank, singular values
    (3m,), zero beyond min(nv, 3m))."""
    nv, n3 = JT.shape
    W, s, V = _jacobi_svd(JT)
    cutoff = relative_tolerance * (s[0] if n3 > 0 and s[0] > 0 else 1.0)
    rank = 0
    for k in range(n3):
        if s[k] > cutoff:
            rank += 1
    for k in range(min(nv, n3), n3):
        s[k] = 0.0
    big = 3 * max_contacts
    forces = np.zeros(big)
    for k in range(rank):
        # u_k · r / s_k with u_k = W[:, k] / s_k.
        coefficient = 0.0
        for i in range(nv):
            coefficient += W[i, k] * residual[i]
        coefficient /= s[k] * s[k]
        for r in range(n3):
            forces[r] += V[r, k] * coefficient
    projector = np.zeros((big, big))
    for k in range(n3, big):
        projector[k, k] = 1.0
    for k in range(rank, n3):
        for r in range(n3):
            for c in range(n3):
                projector[r, c] += V[r, k] * V[c, k]
    return forces, projector, rank, s


@njit(cache=True)
def _estimate_from_point_jacobians(
    q, J, residual, relative_tolerance, max_contacts
):
    """:func:`pseudo_inverse` of the stacked J (m, 3, nv) at q; nothing
    observed (zero forces, P_N = I, rank 0) if q or the residual is not
    finite, rank −1 if J is not (a non-finite contact point)."""
    big = 3 * max_contacts
    finite = True
    for value in q:
        finite = finite and np.isfinite(value)
    for value in residual:
        finite = finite and np.isfinite(value)
    if not finite:
        return np.zeros(big), np.eye(big), 0, np.zeros(0)
    for value in J.ravel():
        if not np.isfinite(value):
            return np.zeros(big), np.eye(big), -1, np.zeros(0)
    m, _, nv = J.shape
    JT = np.empty((nv, 3 * m))
    for k in range(m):
        for r in range(3):
            for i in range(nv):
                JT[i, 3 * k + r] = J[k, r, i]
    return pseudo_inverse(JT, residual, relative_tolerance, max_contacts)


class ContactForceEstimator(LeafSystem):
    """Estimated contact force(s) from the residual and located contacts.

    .. pydrake_system::

        name: ContactForceEstimator
        input_ports:
        - position
        - residual
        - contact_locations
        output_ports:
        - force_estimate_W
        - unobservable_projector
        - observable_rank
        - estimate

    Ports:
      position: q of ``plant`` (nq) [rad or m], the state the residual was
        computed at.
      residual: r [N m] (nv), from the MomentumObserver.
      contact_locations: abstract list[ContactLocation] (at most
        ``max_contacts``; from the ContactLocator). An empty list (no contact
        located) gives a zero force, rank 0 and P_N = I: nothing observed.
        So does a non-finite residual or position (nothing is estimated
        from bad data; rank 0 flags it).
      force_estimate_W: (3 · max_contacts,) F̂_1, F̂_2, … [N] in W, zero for
        unused slots.
      unobservable_projector: (3 · max_contacts)² row-major P_N (unused
        slots: identity block, i.e. unobservable).
      observable_rank: (1,) rank of J_cᵀ.
      estimate: abstract ContactForceEstimate.

    ``plant``: any finalized MultibodyPlant of weld, revolute, prismatic,
    planar and floating joints.
    """

    def __init__(self, plant, config=None):
        super().__init__()
        self._config = validate_config(config or ContactForceEstimatorConfig())
        self._plant = plant
        self._model = tree_model(plant)
        self._num_bodies = plant.num_bodies()
        m = self._config.max_contacts
        self._all_points = np.ones(m, dtype=np.bool_)
        self._all_points.setflags(write=False)
        self._position_port = self.DeclareVectorInputPort(
            "position", plant.num_positions()
        )
        self._residual_port = self.DeclareVectorInputPort(
            "residual", plant.num_velocities()
        )
        self._contacts_port = self.DeclareAbstractInputPort(
            "contact_locations",
            AbstractValue.Make(
                [
                    ContactLocation(
                        body_index=int(plant.world_body().index()),
                        p_BoC_B=np.zeros(3),
                    )
                ]
            ),
        )
        inputs = {
            self._position_port.ticket(),
            self._residual_port.ticket(),
            self._contacts_port.ticket(),
        }
        self._estimate = self.DeclareCacheEntry(
            "estimate",
            ValueProducer(
                allocate=lambda: AbstractValue.Make(_nothing_observed(m)),
                calc=self._CalcEstimateCache,
            ),
            prerequisites_of_calc=inputs,
        )
        ticket = {self._estimate.ticket()}
        self.DeclareVectorOutputPort(
            "force_estimate_W",
            3 * m,
            self.CalcForceEstimate,
            prerequisites_of_calc=ticket,
        )
        self.DeclareVectorOutputPort(
            "unobservable_projector",
            9 * m * m,
            self.CalcUnobservableProjector,
            prerequisites_of_calc=ticket,
        )
        self.DeclareVectorOutputPort(
            "observable_rank",
            1,
            self.CalcObservableRank,
            prerequisites_of_calc=ticket,
        )
        self.DeclareAbstractOutputPort(
            "estimate",
            lambda: AbstractValue.Make(_nothing_observed(m)),
            self.CalcEstimate,
            prerequisites_of_calc=ticket,
        )

    def _CalcEstimateCache(self, context, value):
        m = self._config.max_contacts
        contacts = self._contacts_port.Eval(context)
        if len(contacts) > m:
            raise RuntimeError(
                f"ContactForceEstimator: {len(contacts)} contact_locations, "
                f"more than max_contacts = {m}"
            )
        if len(contacts):
            forces, projector, rank, singular_values = self._estimate_forces(
                context,
                self._position_port.Eval(context),
                self._residual_port.Eval(context),
                contacts,
            )
        else:
            forces, projector = np.zeros(3 * m), np.eye(3 * m)
            rank, singular_values = 0, np.zeros(0)
        # Filled in place: set_value would deep-copy the dataclass.
        result = value.get_mutable_value()
        result.forces_W = forces.reshape(m, 3)
        result.unobservable_projector = projector
        result.rank = int(rank)
        result.singular_values = singular_values

    def _contact_points(self, contacts):
        """(bodies (m,), p_BoC_B (m, 3)) of the located contacts; an error
        naming the entry for a body that is not the plant's."""
        m = len(contacts)
        bodies = np.empty(m, dtype=np.int64)
        p_BoC_B = np.empty((m, 3))
        for n in range(m):
            contact = contacts[n]
            if not 0 <= contact.body_index < self._num_bodies:
                raise RuntimeError(
                    f"ContactForceEstimator: contact_locations[{n}]."
                    f"body_index = {contact.body_index} is not a body of "
                    f"the plant (0..{self._num_bodies - 1})"
                )
            bodies[n] = contact.body_index
            p_BoC_B[n] = contact.p_BoC_B
        return bodies, p_BoC_B

    def _estimate_forces(self, context, q, residual, contacts):
        """(forces (3M,), P_N, rank, singular values) at q."""
        bodies, p_BoC_B = self._contact_points(contacts)
        model = self._model
        _, J = points_and_jacobians(
            model.joints,
            model.columns,
            model.bodies,
            model.num_velocities,
            q,
            bodies,
            p_BoC_B,
            self._all_points[: len(bodies)],
        )
        estimate = _estimate_from_point_jacobians(
            q,
            J,
            residual,
            self._config.relative_singular_value_tolerance,
            self._config.max_contacts,
        )
        if estimate[2] < 0:
            raise RuntimeError(
                f"ContactForceEstimator: contact_locations p_BoC_B = "
                f"{p_BoC_B.tolist()} is not finite"
            )
        return estimate

    def CalcForceEstimate(self, context, output):
        output.SetFromVector(self._estimate.Eval(context).forces_W.ravel())

    def CalcUnobservableProjector(self, context, output):
        output.SetFromVector(
            self._estimate.Eval(context).unobservable_projector.ravel()
        )

    def CalcObservableRank(self, context, output):
        output.SetAtIndex(0, float(self._estimate.Eval(context).rank))

    def CalcEstimate(self, context, output):
        output.set_value(self._estimate.Eval(context))


def _nothing_observed(m):
    return ContactForceEstimate(
        np.zeros((m, 3)), np.eye(3 * m), 0, np.zeros(0)
    )
