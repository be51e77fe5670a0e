"""The contact force estimate from Drake's Jacobians and numpy's SVD: the
reference for the estimator's compiled path and the benchmark's peer."""

import numpy as np
from pydrake.multibody.tree import BodyIndex, JacobianWrtVariable

from closerange.systems.common.plant_scratch import declare_plant_scratch
from closerange.systems.contact.contact_force_estimator import (
    ContactForceEstimate,
    ContactForceEstimator,
)


def stacked_contact_jacobian(plant, context, contacts):
    """(3m, nv) stacked translational Jacobians ∂v_WC/∂v of the contact
    points, expressed in W (CalcJacobianTranslationalVelocity)."""
    rows = []
    for contact in contacts:
        frame = plant.get_body(BodyIndex(contact.body_index)).body_frame()
        rows.append(
            plant.CalcJacobianTranslationalVelocity(
                context,
                JacobianWrtVariable.kV,
                frame,
                np.asarray(contact.p_BoC_B, dtype=float).reshape(3),
                plant.world_frame(),
                plant.world_frame(),
            )
        )
    return np.vstack(rows)


def numpy_contact_forces(J_c, residual, relative_tolerance=1e-3):
    """F̂ = (J_cᵀ)# r by numpy's SVD with a relative singular-value
    cut-off; a ContactForceEstimate. ``J_c``: (3m, nv), ``residual``:
    (nv,)."""
    JT = J_c.T  # (nv, 3m)
    # Thin SVD: with nv ≥ 3m, Vt is already the full (3m, 3m) basis.
    U, s, Vt = np.linalg.svd(JT, full_matrices=JT.shape[0] < JT.shape[1])
    cutoff = relative_tolerance * (s[0] if len(s) and s[0] > 0 else 1.0)
    rank = int(np.count_nonzero(s > cutoff))
    if Vt.shape[0] > len(s):  # nv < 3m: the extra rows are null directions.
        s = np.concatenate([s, np.zeros(Vt.shape[0] - len(s))])
    V = Vt.T
    forces = V[:, :rank] @ ((U[:, :rank].T @ residual) / s[:rank])
    null_basis = V[:, rank:]
    m = J_c.shape[0] // 3
    return ContactForceEstimate(
        forces_W=forces.reshape(m, 3),
        unobservable_projector=null_basis @ null_basis.T,
        rank=rank,
        singular_values=s,
    )


class ReferenceContactForceEstimator(ContactForceEstimator):
    """The ContactForceEstimator with Drake's Jacobians and numpy's SVD."""

    def __init__(self, plant, config=None):
        super().__init__(plant, config)
        self._plant_context = declare_plant_scratch(self, plant)

    def _estimate_forces(self, context, q, residual, contacts):
        m = self._config.max_contacts
        if not (np.isfinite(q).all() and np.isfinite(residual).all()):
            return np.zeros(3 * m), np.eye(3 * m), 0, np.zeros(0)
        self._contact_points(contacts)  # the same input checks
        plant_context = self._plant_context.Eval(context).context
        self._plant.SetPositions(plant_context, q)
        estimate = numpy_contact_forces(
            stacked_contact_jacobian(self._plant, plant_context, contacts),
            residual,
            self._config.relative_singular_value_tolerance,
        )
        k = len(contacts)
        forces, projector = np.zeros(3 * m), np.eye(3 * m)
        forces[: 3 * k] = estimate.forces_W.ravel()
        projector[: 3 * k, : 3 * k] = estimate.unobservable_projector
        return forces, projector, estimate.rank, estimate.singular_values
