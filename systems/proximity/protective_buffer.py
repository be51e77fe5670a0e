"""The protective buffer of springs around the robot (seed §5.1).

Each proximity sensor k carries a virtual spring of rest length r_k. With
d_k the measured distance and v_dk the unit direction from the sensor point
p_sk to the obstacle point p_ok:

  eps_k(q) = 1/2 (d_k - r_k)^2 if d_k <= r_k, else 0              (5.1)
  sigma(q) = sum_k eps_k(q)                                       (5.2)
  J_o(q) = d sigma / d q = sum_k d eps_k / d q                    (5.6)
  d eps_k / d q = -(d_k - r_k) v_dk^T d p_sk / d q  if d_k <= r_k  (5.7)

with p_sk(q) = p_i(q) + R_i(q) dp_k (the seed prints a minus: a typo, the
sensor point is p_i + R_i dp_k, see models/README.md) and dp_k the sensor's
position in its body frame. (5.7) holds with p_ok held fixed, i.e. it is the
derivative of sigma for a fixed obstacle point (the obstacle is unknown; the
sensor only says where it is now). d p_sk / d q is the translational Jacobian
of the sensor point, taken with respect to q-dot; we require q-dot = v on the
plant (revolute and prismatic joints, as on the youBot), which load checks.
"""

import dataclasses
import math
from dataclasses import field

import numpy as np
from numba import njit
from pydrake.common.value import AbstractValue
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import LeafSystem, ValueProducer

from closerange.systems.common.config import (
    ConfigError,
    require,
    validate_config,
)
from closerange.systems.common.kinematics import TreeKinematics
from closerange.systems.proximity.ir_proximity import (
    SENSOR_TYPES,
    IrProximitySensors,
)

DEFAULT_REST_LENGTH = {"GP2Y0A21YK": 0.30, "GP2D120XJ00F": 0.15}  # [m]


@dataclasses.dataclass
class ProtectiveBufferConfig:
    """Rest lengths of the springs.

    Attributes:
      rest_lengths: r_k [m] per sensor, in the sensors' order; empty = the
        per-type defaults DEFAULT_REST_LENGTH (0.30 m for the long-range
        GP2Y0A21YK, 0.15 m for the GP2D120). Each r_k must lie inside the
        sensor's range, else its spring could never (or always) be touched.
    """

    rest_lengths: list[float] = field(default_factory=list)

    def validate(self):
        require(
            all(np.isfinite(r) and r > 0 for r in self.rest_lengths),
            self,
            "rest_lengths",
            "must be finite numbers > 0 [m]",
        )


@njit(cache=True)
def all_finite(values):
    """True iff every entry of the 1-D array is finite (numba)."""
    for i in range(values.shape[0]):
        if not math.isfinite(values[i]):
            return False
    return True


@njit(cache=True)
def buffer_energy_and_gradient(distance, direction_W, rest_length, Jv_WS):
    """sigma (5.2), J_o (5.6)-(5.7) and the energies (5.1).

    Args:
      distance: (N,) d_k [m]; direction_W: (3N,) v_dk (unit, in W, sensor
        k at [3k:3k+3]); rest_length: (N,) r_k [m];
      Jv_WS: (N, 3, n) d p_sk / d q, sensor point Jacobians in W (rows of
        uncompressed springs are not read).
    Returns:
      sigma [m^2], J_o (n,) [m^2 per unit of q], energies (N,) [m^2].
    """
    n = distance.shape[0]
    nv = Jv_WS.shape[2]
    energies = np.empty(n)
    J_o = np.zeros(nv)
    sigma = 0.0
    for k in range(n):
        stretch = min(distance[k] - rest_length[k], 0.0)
        energies[k] = 0.5 * stretch * stretch
        sigma += energies[k]
        if stretch == 0.0:
            continue
        for i in range(3):
            c = -stretch * direction_W[3 * k + i]
            for j in range(nv):
                J_o[j] += c * Jv_WS[k, i, j]
    return sigma, J_o, energies


class ProtectiveBuffer(LeafSystem):
    """Pseudo-energy sigma of the protective buffer and its gradient J_o.

    .. pydrake_system::

        name: ProtectiveBuffer
        input_ports:
        - distance
        - direction_W
        - positions
        - sensor_fault (optional)
        output_ports:
        - sigma
        - J_o
        - energies
        - fault

    Ports (N sensors, n = plant.num_velocities()):
      distance: (N,) d_k [m] (e.g. IrProximitySensors.distance).
      direction_W: (3N,) v_dk, unit, in W.
      positions: (plant.num_positions(),) the plant's full q [m, rad].
      sensor_fault: optional, (1,) the sensors' fault flag
        (IrProximitySensors.fault); nonzero (or NaN) is a fault here too:
        the sensors' conservative distances come with stale directions.
      sigma: (1,) total pseudo-energy sigma [m^2].
      J_o: (n,) d sigma / d q over the plant's full velocity vector (equal
        to q-dot here) [m^2/m or m^2/rad].
      energies: (N,) eps_k [m^2].
      fault: (1,) 1.0 when an input (distance, direction_W or positions)
        holds NaN or inf, or ``sensor_fault`` is raised. The outputs are
        then the most restrictive: every spring fully compressed (d_k = 0,
        eps_k = r_k^2 / 2, sigma their sum) and J_o = 0 (no gradient is
        known); they return to the measured values as soon as the inputs
        are finite (and ``sensor_fault`` clear) again.

    Kinematics: the sensor-point Jacobians come from
    :class:`closerange.systems.common.kinematics.TreeKinematics` (one numba
    kernel from q, checked against Drake at construction) when the
    sensors' chains have joints the kernel models; for other chains the
    generic fallback is Drake's CalcJacobianTranslationalVelocity on a
    per-context plant context.
    """

    def __init__(self, plant, sensors, config):
        super().__init__()
        validate_config(config)
        for sensor in sensors:
            validate_config(sensor)
        self._plant = plant
        n = len(sensors)
        self._n = n
        if plant.num_positions() != plant.num_velocities():
            raise ConfigError(
                "ProtectiveBuffer: the plant has num_positions "
                f"{plant.num_positions()} != num_velocities "
                f"{plant.num_velocities()}; J_o needs q-dot = v (no "
                "quaternion floating bodies)"
            )
        if config.rest_lengths:
            require(
                len(config.rest_lengths) == n,
                config,
                "rest_lengths",
                f"must have one entry per sensor ({n})",
            )
            rest = np.array(config.rest_lengths, dtype=float)
        else:
            rest = np.array([DEFAULT_REST_LENGTH[s.type] for s in sensors])
        for k, s in enumerate(sensors):
            max_range = SENSOR_TYPES[s.type]["max_range"]
            require(
                0 < rest[k] <= max_range,
                config,
                "rest_lengths",
                f"r_{k + 1} = {rest[k]} m must be in (0, {max_range}] "
                f"(the range of sensor {s.name!r}, {s.type})",
            )
        self._rest = rest
        self._frames = []
        self._p_BS = np.array([s.p_BS for s in sensors], dtype=float)
        for s in sensors:
            body = IrProximitySensors._find_body(plant, s)
            self._frames.append(body.body_frame())
        self._kinematics = TreeKinematics.create(
            plant, self._frames, self._p_BS
        )
        self._no_jacobians = np.zeros((n, 3, plant.num_velocities()))

        self._distance_port = self.DeclareVectorInputPort("distance", n)
        self._direction_port = self.DeclareVectorInputPort(
            "direction_W", 3 * n
        )
        self._positions_port = self.DeclareVectorInputPort(
            "positions", plant.num_positions()
        )
        self._sensor_fault_port = self.DeclareVectorInputPort(
            "sensor_fault", 1
        )
        self._plant_context_cache = self.DeclareCacheEntry(
            "plant_context",
            ValueProducer(
                allocate=lambda: AbstractValue.Make(
                    plant.CreateDefaultContext()
                ),
                calc=self._calc_plant_context,
            ),
            prerequisites_of_calc={self._positions_port.ticket()},
        )
        inputs = {
            self._distance_port.ticket(),
            self._direction_port.ticket(),
            self._positions_port.ticket(),
            self._sensor_fault_port.ticket(),
        }
        self._result_cache = self.DeclareCacheEntry(
            "sigma_and_gradient",
            ValueProducer(
                allocate=lambda: AbstractValue.Make(
                    (0.0, np.zeros(1), np.zeros(1), 0.0)
                ),
                calc=self._calc_result,
            ),
            prerequisites_of_calc=inputs,
        )
        self._sigma_port = self.DeclareVectorOutputPort(
            "sigma",
            1,
            self.CalcSigma,
            prerequisites_of_calc={self._result_cache.ticket()},
        )
        self._gradient_port = self.DeclareVectorOutputPort(
            "J_o",
            plant.num_velocities(),
            self.CalcGradient,
            prerequisites_of_calc={self._result_cache.ticket()},
        )
        self._energies_port = self.DeclareVectorOutputPort(
            "energies",
            n,
            self.CalcEnergies,
            prerequisites_of_calc={self._result_cache.ticket()},
        )
        self.DeclareVectorOutputPort(
            "fault",
            1,
            self.CalcFault,
            prerequisites_of_calc={self._result_cache.ticket()},
        )
        # The most restrictive outputs (every spring fully compressed).
        self._fault_energies = 0.5 * rest * rest
        self._fault_energies.setflags(write=False)

    def uses_kinematics_kernel(self):
        """True when the Jacobians come from the numba kernel, False on
        Drake's generic fallback."""
        return self._kinematics is not None

    def rest_lengths(self):
        return self._rest.copy()

    def sensor_jacobians(self, plant_context, which=None):
        """(N, 3, n) translational Jacobians of the sensor points in W (rows
        of sensors not in ``which``, a boolean mask, are left zero)."""
        plant = self._plant
        world = plant.world_frame()
        J = np.zeros((self._n, 3, plant.num_velocities()))
        if which is None:
            which = np.ones(self._n, dtype=bool)
        for k in np.flatnonzero(which):
            J[k] = plant.CalcJacobianTranslationalVelocity(
                plant_context,
                JacobianWrtVariable.kV,
                self._frames[k],
                self._p_BS[k],
                world,
                world,
            )
        return J

    def _upstream_healthy(self, context):
        if not self._sensor_fault_port.HasValue(context):
            return True
        return self._sensor_fault_port.Eval(context)[0] == 0.0

    def _calc_plant_context(self, context, abstract_value):
        self._plant.SetPositions(
            abstract_value.get_mutable_value(),
            self._positions_port.Eval(context),
        )

    def _calc_result(self, context, abstract_value):
        distance = self._distance_port.Eval(context)
        direction_flat = self._direction_port.Eval(context)
        positions = self._positions_port.Eval(context)
        if not (
            self._upstream_healthy(context)
            and all_finite(distance)
            and all_finite(direction_flat)
            and all_finite(positions)
        ):
            abstract_value.set_value(
                (
                    float(self._fault_energies.sum()),
                    np.zeros(self._plant.num_velocities()),
                    self._fault_energies.copy(),
                    1.0,
                )
            )
            return
        # Only compressed springs (d_k <= r_k) contribute to J_o (5.7):
        # skip the other sensors' Jacobians.
        compressed = distance <= self._rest
        if not compressed.any():
            J = self._no_jacobians
        elif self._kinematics is not None:
            J = self._kinematics.points_and_jacobians(positions, compressed)[1]
        else:
            J = self.sensor_jacobians(
                self._plant_context_cache.Eval(context), compressed
            )
        sigma, J_o, energies = buffer_energy_and_gradient(
            distance, direction_flat, self._rest, J
        )
        abstract_value.set_value((sigma, J_o, energies, 0.0))

    def CalcSigma(self, context, output):
        output.SetAtIndex(0, self._result_cache.Eval(context)[0])

    def CalcGradient(self, context, output):
        output.SetFromVector(self._result_cache.Eval(context)[1])

    def CalcEnergies(self, context, output):
        output.SetFromVector(self._result_cache.Eval(context)[2])

    def CalcFault(self, context, output):
        output.SetAtIndex(0, self._result_cache.Eval(context)[3])
