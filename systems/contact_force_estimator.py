"""Contact force estimation from the residual (seed §6.1).

With r ≈ τ_ext = J_cᵀ(q) F_c for a contact force F_c at a point C of a robot
body, the force is estimated by pseudo-inversion

    F̂_c = (J_cᵀ(q))# r,

and for several simultaneous contacts the translational Jacobians are
stacked: (F̂_1; F̂_2; …) = (J_1ᵀ J_2ᵀ …)# r. Components of F_c in the null space
of J_cᵀ produce no joint torque and cannot be recovered: F̂ is the projection
of the true force onto range(J_c), i.e. F̂ = (I − P_N) F_c with P_N the
orthogonal projector onto N(J_cᵀ). The estimator reports P_N and the rank.
"""

import dataclasses

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.tree import BodyIndex, JacobianWrtVariable
from pydrake.systems.framework import LeafSystem, ValueProducer

from systems.config import require, require_positive
from systems.plant_scratch import declare_plant_scratch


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
        require(isinstance(self.max_contacts, int) and self.max_contacts >= 1,
                self, "max_contacts", "must be an integer >= 1")
        require_positive(self, "relative_singular_value_tolerance")
        require(self.relative_singular_value_tolerance < 1, self,
                "relative_singular_value_tolerance", "must be < 1")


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


def stacked_contact_jacobian(plant, context, contacts):
    """(3m, nv) stacked translational Jacobians ∂v_WC/∂v of the contact
    points, expressed in W."""
    rows = []
    for contact in contacts:
        frame = plant.get_body(BodyIndex(contact.body_index)).body_frame()
        rows.append(plant.CalcJacobianTranslationalVelocity(
            context, JacobianWrtVariable.kV, frame,
            np.asarray(contact.p_BoC_B, dtype=float).reshape(3),
            plant.world_frame(), plant.world_frame()))
    return np.vstack(rows)


def estimate_contact_forces(J_c, residual, relative_tolerance=1e-3):
    """F̂ = (J_cᵀ)# r by SVD with a relative singular-value cut-off; returns
    a ContactForceEstimate. ``J_c``: (3m, nv), ``residual``: (nv,)."""
    JT = J_c.T  # (nv, 3m)
    # Thin SVD: with nv ≥ 3m, Vt is already the full (3m, 3m) basis.
    U, s, Vt = np.linalg.svd(JT, full_matrices=JT.shape[0] < JT.shape[1])
    cutoff = relative_tolerance * (s[0] if len(s) and s[0] > 0 else 1.0)
    rank = int(np.count_nonzero(s > cutoff))
    if Vt.shape[0] > len(s):  # nv < 3m: the extra rows are null directions.
        s = np.concatenate([s, np.zeros(Vt.shape[0] - len(s))])
    # (Jᵀ)# = V Σ⁺ Uᵀ restricted to the kept singular values.
    V = Vt.T
    coefficients = (U[:, :rank].T @ residual) / s[:rank]
    forces = V[:, :rank] @ coefficients
    null_basis = V[:, rank:]
    projector = null_basis @ null_basis.T
    m = J_c.shape[0] // 3
    return ContactForceEstimate(forces_W=forces.reshape(m, 3),
                                unobservable_projector=projector, rank=rank,
                                singular_values=s)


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
      position: q of ``plant`` (nq) [rad].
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
    """

    def __init__(self, plant, config=None):
        super().__init__()
        self._config = config or ContactForceEstimatorConfig()
        self._config.validate()
        self._plant = plant
        m = self._config.max_contacts
        self._position_port = self.DeclareVectorInputPort(
            "position", plant.num_positions())
        self._residual_port = self.DeclareVectorInputPort(
            "residual", plant.num_velocities())
        self._contacts_port = self.DeclareAbstractInputPort(
            "contact_locations", AbstractValue.Make([ContactLocation(
                body_index=int(plant.world_body().index()),
                p_BoC_B=np.zeros(3))]))
        self._plant_context = declare_plant_scratch(self, plant)
        inputs = {self._position_port.ticket(), self._residual_port.ticket(),
                  self._contacts_port.ticket()}
        self._estimate = self.DeclareCacheEntry(
            "estimate", ValueProducer(
                allocate=lambda: AbstractValue.Make(ContactForceEstimate(
                    np.zeros((m, 3)), np.eye(3 * m), 0, np.zeros(0))),
                calc=self._CalcEstimateCache),
            prerequisites_of_calc=inputs)
        ticket = {self._estimate.ticket()}
        self.DeclareVectorOutputPort("force_estimate_W", 3 * m,
                                     self.CalcForceEstimate,
                                     prerequisites_of_calc=ticket)
        self.DeclareVectorOutputPort("unobservable_projector", 9 * m * m,
                                     self.CalcUnobservableProjector,
                                     prerequisites_of_calc=ticket)
        self.DeclareVectorOutputPort("observable_rank", 1,
                                     self.CalcObservableRank,
                                     prerequisites_of_calc=ticket)
        self.DeclareAbstractOutputPort(
            "estimate", lambda: AbstractValue.Make(ContactForceEstimate(
                np.zeros((m, 3)), np.eye(3 * m), 0, np.zeros(0))),
            self.CalcEstimate, prerequisites_of_calc=ticket)

    def _CalcEstimateCache(self, context, value):
        m = self._config.max_contacts
        contacts = list(self._contacts_port.Eval(context))
        if len(contacts) > m:
            raise RuntimeError(
                f"ContactForceEstimator: {len(contacts)} contact_locations, "
                f"more than max_contacts = {m}")
        residual = self._residual_port.Eval(context)
        forces = np.zeros((m, 3))
        projector = np.eye(3 * m)
        rank, singular_values = 0, np.zeros(0)
        q = self._position_port.Eval(context)
        if contacts and np.all(np.isfinite(residual)) and \
                np.all(np.isfinite(q)):
            holder = self._plant_context.Eval(context)
            self._plant.SetPositions(holder.context, q)
            J_c = stacked_contact_jacobian(self._plant, holder.context,
                                           contacts)
            estimate = estimate_contact_forces(
                J_c, residual,
                self._config.relative_singular_value_tolerance)
            k = len(contacts)
            forces[:k] = estimate.forces_W
            projector[:3 * k, :3 * k] = estimate.unobservable_projector
            rank, singular_values = estimate.rank, estimate.singular_values
        value.set_value(ContactForceEstimate(forces, projector, rank,
                                             singular_values))

    def CalcForceEstimate(self, context, output):
        output.SetFromVector(self._estimate.Eval(context).forces_W.ravel())

    def CalcUnobservableProjector(self, context, output):
        output.SetFromVector(
            self._estimate.Eval(context).unobservable_projector.ravel())

    def CalcObservableRank(self, context, output):
        output.SetAtIndex(0, float(self._estimate.Eval(context).rank))

    def CalcEstimate(self, context, output):
        output.set_value(self._estimate.Eval(context))
