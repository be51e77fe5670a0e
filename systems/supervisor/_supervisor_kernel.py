"""The supervisor's per-step numbers at the closest point pair (numba).

Protective separation distance (ISO/TS 15066:2016 clause 5.5.4.2.3, eq. 1
and 2 with constant speeds):

    S_p = S_h + S_r + S_s + C + Z_d + Z_r,
    S_h = v_h (T_r + T_s),    S_r = v_r T_r,

v_r = n · J v the robot's speed towards the person at the closest robot
point (n the unit vector to the closest obstacle point; moving away counts
as 0), T_s and S_s from the braking model
(:mod:`closerange.systems.supervisor.braking`), Z_d = leaf + detection
margin + n_σ σ(r) with the Kinect noise σ(r) = a + b (r − z0)² at the
obstacle point's range r from the farthest sensor.

SSM scale: the largest λ ∈ [0, 1] with S_p(λ v_nom) ≤ d. S_p grows with λ
in both braking models: for deceleration braking S_p(λ) = c0 + b λ + a λ²
(c0 = v_h T_r + C + Z_d + Z_r, b = v_h τ + u T_r, a = u τ / 2, τ = max_i
|v_nom,i| / a_i, u the nominal speed towards the person), solved in closed
form; for tables, the largest of 65 grid values 0, 1/64, ..., 1 that fits.

PFL (Annex A.3): v_max = F / sqrt(μ k) per region, μ = (1/m_H + 1/m_R)⁻¹,
1 / m_R = nᵀ J_f M_f⁻¹ J_fᵀ n over the joints f free during an impact; the
PFL scale keeps the nominal speed towards the person at most v_max.

Without a direction (the points coincide) the worst case is taken: the
point's full speed ‖J v‖, lever_i = ‖J_i‖ and the direction of the largest
effective mass (the smallest eigenvalue of J_f M_f⁻¹ J_fᵀ). Without a
nominal velocity every joint is taken at its velocity limit in the worst
direction.
"""

import math
from typing import NamedTuple

import numba
import numpy as np
from numba import njit

#: BrakingModel kinds (closerange.systems.supervisor.braking).
BRAKING_DECELERATION = 0
BRAKING_TABLE = 1
#: Resolution of the resampled stopping tables over fractions 0..1.
TABLE_GRID = 256
_SCALES = 64  # grid of the table model's λ search


class RobotConstants(NamedTuple):
    """The robot's and the regions' fixed data."""

    v_index: np.ndarray  # (n,) plant velocity index of each robot velocity
    free: np.ndarray  # robot-local indices free during an impact
    velocity_limits: np.ndarray  # (n,) [rad/s or m/s]
    region_force: np.ndarray  # (r,) [N] transient force limits
    region_quasi_static_force: np.ndarray  # (r,) [N]
    region_inverse_mass: np.ndarray  # (r,) [1/kg] 1 / m_H
    region_spring: np.ndarray  # (r,) [N/m] k
    unknown_region: int  # region without a known one; -1: most restrictive


class SeparationParameters(NamedTuple):
    """The configured terms of S_p (SI units)."""

    human_speed: float  # v_h [m/s]
    intrusion: float  # C [m]
    leaf_size: float  # [m]
    detection_margin: float  # [m]
    noise_a: float  # [m]
    noise_b: float  # [1/m]
    noise_z0: float  # [m]
    noise_sigmas: float
    robot_uncertainty: float  # Z_r [m]
    max_sensor_range: float  # [m] r without sensor positions


class PairInputs(NamedTuple):
    """One step's inputs at the closest pair."""

    J_spatial: np.ndarray  # (6, plant nv) closest body's origin, ω then v
    p_WBo: np.ndarray  # (3,) that origin [m]
    M: np.ndarray  # (plant nv, plant nv) mass matrix
    v: np.ndarray  # (n,) robot velocity
    v_nominal: np.ndarray  # (n,) at scale 1; empty: unknown
    p_WR: np.ndarray  # (3,) closest robot point [m]
    p_WO: np.ndarray  # (3,) closest obstacle point [m]
    p_WS: np.ndarray  # (3, k) sensor positions [m] (k = 0: none)
    separation: float  # d [m]
    reaction_time: float  # T_r [s]
    region: int  # body region index (-1 or out of range: unknown)
    pfl_enabled: bool  # a contact detector is connected


class PairLimits(NamedTuple):
    """The numbers behind the speed scale at the closest pair."""

    s_h: float
    s_r: float
    s_s: float
    intrusion: float
    z_d: float
    z_r: float
    stopping_time: float
    v_toward: float  # [m/s]
    inverse_mass: float  # [1/kg] 1 / m_R (0: rigid along n)
    scale_ssm: float
    region: int
    v_pfl: float  # [m/s]
    scale_pfl: float


@njit(cache=True)
def all_finite(x):
    """Every entry finite (one call instead of two numpy ones)."""
    for value in x:
        if not np.isfinite(value):
            return False
    return True


@njit(cache=True)
def all_zero(x):
    """Every entry exactly 0 (NaN is not)."""
    for value in x:
        if not value == 0.0:
            return False
    return True


@njit(cache=True)
def _table_value(table, i, f):
    """Row i of a resampled stopping table at speed fraction f ≥ 0 (linear;
    above 1: the value at 1 times ``f`` for times, see the callers)."""
    x = min(f, 1.0) * TABLE_GRID
    k = min(int(x), TABLE_GRID - 1)
    w = x - k
    return table[i, k] * (1.0 - w) + table[i, k + 1] * w


@njit(cache=True)
def stop(braking, v, v_toward, lever):
    """(T_s [s], S_s [m]) for joint velocity ``v`` (n,), the point's speed
    towards the person ``v_toward`` [m/s] and ``lever`` (n,) = |n·J_i|."""
    n = v.shape[0]
    t_s = 0.0
    if braking.kind == BRAKING_DECELERATION:
        for i in range(n):
            t_s = max(t_s, abs(v[i]) * braking.inverse_deceleration[i])
        return t_s, max(v_toward, 0.0) * t_s / 2.0
    s_s = 0.0
    for i in range(n):
        f = abs(v[i]) * braking.inverse_max_speed[i]
        over = max(f, 1.0)
        t_s = max(t_s, _table_value(braking.table_times, i, f) * over)
        s_s += (
            _table_value(braking.table_distances, i, f) * over * over
        ) * lever[i]
    return t_s, s_s


@njit(cache=True)
def max_scale(
    braking, v_nom, u_nom, lever, separation, human_speed, t_r, margin
):
    """Largest λ ∈ [0, 1] with S_p(λ v_nom) ≤ ``separation`` [m] (0 when
    even the stopped robot does not fit); ``margin`` = C + Z_d + Z_r."""
    u = max(u_nom, 0.0)
    c = human_speed * t_r + margin - separation
    if c > 0.0:
        return 0.0
    if braking.kind == BRAKING_DECELERATION:
        tau = 0.0
        for i in range(v_nom.shape[0]):
            tau = max(tau, abs(v_nom[i]) * braking.inverse_deceleration[i])
        if not (math.isfinite(tau) and math.isfinite(u)):
            return 0.0  # unbounded nominal speed: only the stopped robot
        a = 0.5 * u * tau
        b = human_speed * tau + u * t_r
        if a + b + c <= 0.0:
            return 1.0
        # The positive root of a λ² + b λ + c (c ≤ 0 < a + b + c), in the
        # form that stays accurate as a → 0.
        return -2.0 * c / (b + math.sqrt(b * b - 4.0 * a * c))
    scaled = np.empty_like(v_nom)
    best = 0.0
    for k in range(1, _SCALES + 1):  # S_p grows with λ: stop at a misfit
        scale = k / _SCALES
        for i in range(v_nom.shape[0]):
            scaled[i] = scale * v_nom[i]
        t_s, s_s = stop(braking, scaled, scale * u, lever)
        s_p = human_speed * (t_r + t_s) + scale * u * t_r + s_s + margin
        if s_p > separation:
            break
        best = scale
    return best


@njit(cache=True)
def human_uncertainty(params, sensor_range):
    """Z_d [m] at ``sensor_range`` [m]."""
    sigma = params.noise_a + params.noise_b * (
        (sensor_range - params.noise_z0) ** 2
    )
    return (
        params.leaf_size
        + params.detection_margin
        + params.noise_sigmas * sigma
    )


@njit(cache=True)
def stopped_separation(braking, params, v, t_r):
    """(S_p [m], T_s [s]) without the robot's motion towards the person
    (S_h, C, Z_d at the largest range, Z_r): the blind-spot test without a
    closest pair."""
    t_s, _ = stop(braking, v, 0.0, np.zeros(v.shape[0]))
    s_p = (
        params.human_speed * (t_r + t_s)
        + params.intrusion
        + human_uncertainty(params, params.max_sensor_range)
        + params.robot_uncertainty
    )
    return s_p, t_s


@njit(cache=True)
def _cholesky_solve_lower(M, B):
    """Y = L⁻¹ Bᵀ for M = L Lᵀ (M symmetric positive definite, small):
    loops, cheaper than LAPACK's calls at these sizes."""
    m = M.shape[0]
    L = np.zeros((m, m))
    for j in range(m):
        acc = M[j, j]
        for k in range(j):
            acc -= L[j, k] * L[j, k]
        L[j, j] = np.sqrt(acc)
        for i in range(j + 1, m):
            acc = M[i, j]
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            L[i, j] = acc / L[j, j]
    Y = np.empty((m, 3))
    for c in range(3):
        for i in range(m):
            acc = B[c, i]
            for k in range(i):
                acc -= L[i, k] * Y[k, c]
            Y[i, c] = acc / L[i, i]
    return Y


@njit(cache=True)
def closest_pair_limits(robot, braking, params, step):
    """PairLimits from one step's PairInputs."""
    n = robot.v_index.shape[0]
    # The robot point's translational Jacobian: v_R = v_Bo + ω × r.
    r = step.p_WR - step.p_WBo
    J = np.empty((3, n))
    for i in range(n):
        c = robot.v_index[i]
        Js = step.J_spatial
        w0, w1, w2 = Js[0, c], Js[1, c], Js[2, c]
        J[0, i] = Js[3, c] + w1 * r[2] - w2 * r[1]
        J[1, i] = Js[4, c] + w2 * r[0] - w0 * r[2]
        J[2, i] = Js[5, c] + w0 * r[1] - w1 * r[0]
    offset = step.p_WO - step.p_WR
    length = np.sqrt(np.sum(offset * offset))
    has_direction = length > 1e-9
    direction = offset / length if has_direction else np.zeros(3)
    Jn = np.empty(n)
    lever = np.empty(n)
    for i in range(n):
        if has_direction:
            Jn[i] = (
                direction[0] * J[0, i]
                + direction[1] * J[1, i]
                + direction[2] * J[2, i]
            )
            lever[i] = abs(Jn[i])
        else:
            lever[i] = np.sqrt(J[0, i] ** 2 + J[1, i] ** 2 + J[2, i] ** 2)
    # Speeds towards the person, now and at scale 1.
    if has_direction:
        v_toward = np.dot(Jn, step.v)
    else:
        v_toward = np.sqrt(np.sum((J @ step.v) ** 2))
    # PFL bounds the robot point's full speed at scale 1: the direction of
    # an impact is not the monitored pair's (the person moves, the pair is
    # quantised to a leaf), and the full speed bounds every direction's.
    if step.v_nominal.shape[0] == 0:
        v_nominal = robot.velocity_limits
        u_nominal = np.dot(lever, robot.velocity_limits)
        u_pfl = 0.0
        for i in range(n):
            column = np.sqrt(J[0, i] ** 2 + J[1, i] ** 2 + J[2, i] ** 2)
            u_pfl += column * robot.velocity_limits[i]
    else:
        v_nominal = step.v_nominal
        u_pfl = np.sqrt(np.sum((J @ v_nominal) ** 2))
        if has_direction:
            u_nominal = np.dot(Jn, v_nominal)
        else:
            u_nominal = u_pfl
    # 1 / m_R over the joints free during an impact.
    free = robot.free
    m = free.shape[0]
    inverse_mass = 0.0
    if m > 0:
        M = np.empty((m, m))
        J_free = np.empty((3, m))
        for a in range(m):
            J_free[:, a] = J[:, free[a]]
            for b in range(m):
                M[a, b] = step.M[
                    robot.v_index[free[a]], robot.v_index[free[b]]
                ]
        # Y = L⁻¹ J_freeᵀ with M = L Lᵀ, so J_free M⁻¹ J_freeᵀ = Yᵀ Y.
        Y = _cholesky_solve_lower(M, J_free)
        inverse_lambda = Y.T @ Y
        if has_direction:
            inverse_mass = direction @ (inverse_lambda @ direction)
        else:
            inverse_mass = np.linalg.eigvalsh(inverse_lambda)[0]
        inverse_mass = max(inverse_mass, 0.0)
    # Z_d at the obstacle point's range from the farthest sensor.
    sensor_range = params.max_sensor_range
    if step.p_WS.shape[1] > 0:
        sensor_range = 0.0
        for k in range(step.p_WS.shape[1]):
            range_k = np.sqrt(np.sum((step.p_WO - step.p_WS[:, k]) ** 2))
            sensor_range = max(sensor_range, range_k)
    z_d = human_uncertainty(params, sensor_range)
    # S_p now and the SSM scale.
    t_r = step.reaction_time
    t_s, s_s = stop(braking, step.v, v_toward, lever)
    margin = params.intrusion + z_d + params.robot_uncertainty
    scale_ssm = max_scale(
        braking,
        v_nominal,
        u_nominal,
        lever,
        step.separation,
        params.human_speed,
        t_r,
        margin,
    )
    # PFL: v_max of the region the robot would hit.
    n_regions = robot.region_force.shape[0]
    region = step.region
    if not 0 <= region < n_regions:
        region = robot.unknown_region
    best = np.inf
    chosen = 0
    v_pfl = 0.0
    for k in range(n_regions):
        mu = 1.0 / (robot.region_inverse_mass[k] + inverse_mass)
        v_k = robot.region_force[k] / np.sqrt(mu * robot.region_spring[k])
        if k == region:
            v_pfl = v_k
        elif region < 0:
            # Most restrictive: the lowest v_max; among equals the lowest
            # clamping force.
            if v_k < best or (
                v_k == best
                and robot.region_quasi_static_force[k]
                < robot.region_quasi_static_force[chosen]
            ):
                best, chosen = v_k, k
    if region < 0:
        region, v_pfl = chosen, best
    if not step.pfl_enabled:
        scale_pfl = 0.0
    elif u_pfl <= v_pfl:
        scale_pfl = 1.0
    else:
        scale_pfl = v_pfl / u_pfl
    return PairLimits(
        params.human_speed * (t_r + t_s),
        max(v_toward, 0.0) * t_r,
        s_s,
        params.intrusion,
        z_d,
        params.robot_uncertainty,
        t_s,
        v_toward,
        inverse_mass,
        scale_ssm,
        region,
        v_pfl,
        scale_pfl,
    )


def compiled_pair_kernel(robot, braking, params):
    """:func:`closest_pair_limits` compiled for these constants and for
    PairInputs whose arrays are C-contiguous float64 (build them with
    :func:`pair_inputs`), returned as the compiled entry point: it skips
    numba's per-call type dispatch, which costs about 6 µs for these
    NamedTuples (more than the kernel's own work)."""
    template = pair_inputs(
        np.zeros((6, 1)),
        np.zeros(3),
        np.zeros((1, 1)),
        np.zeros(1),
        np.zeros(0),
        np.zeros(3),
        np.zeros(3),
        np.zeros((3, 0)),
        0.0,
        0.0,
        0,
        False,
    )
    signature = tuple(
        numba.typeof(x) for x in (robot, braking, params, template)
    )
    closest_pair_limits.compile(signature)
    return closest_pair_limits.overloads[signature].entry_point


def pair_inputs(
    J_spatial,
    p_WBo,
    M,
    v,
    v_nominal,
    p_WR,
    p_WO,
    p_WS,
    separation,
    reaction_time,
    region,
    pfl_enabled,
):
    """PairInputs with every array C-contiguous float64 and the scalars
    typed, so they match :func:`compiled_pair_kernel`'s signature."""
    c = np.ascontiguousarray
    return PairInputs(
        c(J_spatial, dtype=np.float64),
        c(p_WBo, dtype=np.float64),
        c(M, dtype=np.float64),
        c(v, dtype=np.float64),
        c(v_nominal, dtype=np.float64),
        c(p_WR, dtype=np.float64),
        c(p_WO, dtype=np.float64),
        c(p_WS, dtype=np.float64),
        float(separation),
        float(reaction_time),
        int(region),
        bool(pfl_enabled),
    )
