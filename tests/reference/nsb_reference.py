"""The seed's NSB formulas (5.4), (5.5), (5.8) written out in numpy, the
reference ``nsb_controller.nsb_command`` (numba, with joint-limit freezing
and velocity scaling) is tested against."""

import numpy as np


def weighted_pseudo_inverse(J, w, damping=0.0):
    """W J^T (J W J^T + damping^2 I)^-1 with W = diag(w)."""
    JW = J * w
    A = JW @ J.T + damping * damping * np.eye(J.shape[0])
    return np.linalg.solve(A, JW).T


def nsb_velocity(
    J_g, x_error, xdot_d, w, J_o, sigma, lam, gamma_g, gamma_o, damping
):
    """q-dot (5.8) from the two task velocities (5.4), (5.5).

    Returns (qdot, qdot_g, qdot_o)."""
    qdot_g = weighted_pseudo_inverse(J_g, w, damping) @ (
        xdot_d + gamma_g * x_error
    )
    norm2 = float(J_o @ J_o)
    if lam == 0.0 or norm2 == 0.0:
        # J_o^+ = 0: the null-space projector is I and q_o-dot = 0.
        return qdot_g, qdot_g, np.zeros_like(qdot_g)
    J_o_pinv = J_o / norm2
    qdot_o = J_o_pinv * (gamma_o * (0.0 - sigma))
    projected = qdot_g - J_o_pinv * float(J_o @ qdot_g)
    qdot = (1.0 - lam) * qdot_g + lam * (qdot_o + projected)
    return qdot, qdot_g, qdot_o
