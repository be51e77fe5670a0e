"""The optoelectronic proximity/contact-force skin (seed §4.1, Figure 8).

7 modules × 7 elements (LED + photo-detector), mounted on a robot link. Each
element is a *taxel frame* T on the robot: origin on the skin's outer
surface, +z the outward normal. An element is one of

- a **proximity detector**: a proximity point uses two elements (LED of the
  emitter element, photo-detector of the detector element), measuring from
  their midpoint along their mean normal. "The light intensity received ...
  is inversely proportional to the squared distance ... to the reflecting
  surface" and depends on the surface's reflectivity; the model is

      V = min(V_sat, k·ρ·cosθ / d²),   k = V_det·r_det² (human skin ρ = 1),

  d the distance from the point to the nearest non-robot geometry (Drake's
  ``QueryObject.ComputeSignedDistanceToPoint``), θ the angle between the
  normal and the direction to that geometry's nearest point (0 V outside
  the field of view), ρ the body's reflectivity. With the defaults (0.10 V at
  5 cm, the detection range the seed gives for human skin) the signal is
  about 1 mV at 0.5 m, below the ADC's LSB. Of several geometries in view
  the brightest one counts. Touching (d ≤ 0) saturates.
- the **emitter** of a proximity point: it reads its dark level (0 V + noise).
- a **contact-force element**: covered by a silicone layer of thickness h.
  In a kinematic scene there is no contact force, so the force is that of a
  linear elastic pad compressed by the penetration δ of the obstacle into
  the skin surface: δ = max(0, −φ) with φ the signed distance from the
  taxel origin to the obstacle, F = k_s·min(δ, h) [N]; the photo-detector
  sees the deformation: V = V_rest + S·F (clamped to the ADC range).

Every element is sampled by a 10-bit ADC (counts 0..1023 for 0..V_ref) with
Gaussian voltage noise, a pure function of (random_seed, sample index)
(:func:`seeded_gaussian`).

The robot's own geometry (model instances ``ignored_model_instances``,
default: the instance carrying the taxels) is not an obstacle.

Cost: one gating query from the centre of the taxels' bounding sphere finds
the obstacle geometries that can be in range; the distances of all measuring
points to each of them are then evaluated at once with numpy
(:mod:`closerange.systems.skin._point_distance`, primitives; Drake's per-point
query for meshes). ``tests/reference/skin_point_queries.py`` measures with
one Drake query per point, the reference the tests compare against;
``analysis/bench_skin.py`` times both.
"""

import dataclasses
from dataclasses import field

import numpy as np
from numba import njit
from pydrake.common.value import AbstractValue
from pydrake.geometry import QueryObject
from pydrake.multibody.tree import BodyIndex
from pydrake.systems.framework import LeafSystem

from closerange.systems.common.config import (
    ConfigError,
    require,
    require_non_negative,
    require_positive,
    validate_config,
)
from closerange.systems.common.pose_faults import is_non_finite_pose_error
from closerange.systems.skin._point_distance import signed_distance_to_points

ELEMENTS_PER_MODULE = 7
NUM_MODULES = 7
NUM_ELEMENTS = NUM_MODULES * ELEMENTS_PER_MODULE
ADC_MAX_COUNT = 1023

#: Element roles (``ProximitySkin.element_roles``).
ROLE_FORCE, ROLE_EMITTER, ROLE_DETECTOR = 0, 1, 2


def default_proximity_pairs():
    """The seed's example layout: 5 proximity points (10 elements) and 39
    force elements. Points on modules 1..5, elements 2 (emitter) and 3
    (detector): element 7·m + e."""
    return [[7 * m + 2, 7 * m + 3] for m in range(1, 6)]


@dataclasses.dataclass
class ProximitySkinConfig:
    """Layout, optics, silicone, ADC and noise of the skin."""

    #: Name of the taxel frame of module M, element E (in the robot's model
    #: instance); ``{module}`` and ``{element}`` count from
    #: ``taxel_index_base``.
    taxel_frame_format: str = "taxel_{module}_{element}"
    #: First module/element number in the frame names (0 or 1).
    taxel_index_base: int = 0
    #: [emitter, detector] element indices (7·module + element) of each
    #: proximity point; every other element is a force element.
    proximity_pairs: list[list[int]] = field(
        default_factory=default_proximity_pairs
    )
    #: Detection range for the reference reflectivity (human skin) [cm]
    #: (seed: "about 5 cm"); converted to m.
    detection_range_cm: float = 5.0
    #: Proximity signal at the detection range, reference reflectivity [V].
    detection_voltage: float = 0.10
    #: Half angle of the LED/photo-detector field of view [deg].
    field_of_view_half_angle_deg: float = 60.0
    #: Obstacles farther than this are not queried [m]. With the defaults
    #: the signal of human skin falls below 1 LSB (4.9 mV) at 0.23 m.
    max_query_distance: float = 0.25
    #: Reflectivity relative to human skin, by body name; others get
    #: ``default_reflectivity``.
    reflectivity: dict[str, float] = field(default_factory=dict)
    default_reflectivity: float = 1.0
    #: Silicone layer over the force elements: thickness [mm] (converted to
    #: m), pad stiffness [N/m], photo-detector sensitivity [V/N], rest [V].
    silicone_thickness_mm: float = 3.0
    silicone_stiffness: float = 2000.0
    force_sensitivity: float = 0.5
    force_rest_voltage: float = 0.5
    #: ADC reference (full scale) [V] and voltage noise (1σ) [V].
    adc_reference_voltage: float = 5.0
    noise_std: float = 0.002
    random_seed: int = 0
    #: Sampling period [s].
    period: float = 0.001

    def validate(self):
        require(
            all(len(p) == 2 for p in self.proximity_pairs),
            self,
            "proximity_pairs",
            "each pair must be [emitter, detector]",
        )
        pairs = (
            np.asarray(self.proximity_pairs, dtype=int).reshape(-1, 2)
            if len(self.proximity_pairs)
            else np.zeros((0, 2), int)
        )
        require(
            np.all((pairs >= 0) & (pairs < NUM_ELEMENTS)),
            self,
            "proximity_pairs",
            f"element indices must be in 0..{NUM_ELEMENTS - 1}",
        )
        require(
            len(np.unique(pairs)) == pairs.size,
            self,
            "proximity_pairs",
            "an element can belong to one proximity point only",
        )
        require(
            self.taxel_index_base in (0, 1),
            self,
            "taxel_index_base",
            "must be 0 or 1",
        )
        require_positive(
            self,
            "detection_range_cm",
            "detection_voltage",
            "max_query_distance",
            "silicone_thickness_mm",
            "silicone_stiffness",
            "force_sensitivity",
            "adc_reference_voltage",
            "period",
        )
        require_non_negative(
            self, "default_reflectivity", "noise_std", "force_rest_voltage"
        )
        require(
            0 < self.field_of_view_half_angle_deg <= 90,
            self,
            "field_of_view_half_angle_deg",
            "must be in (0, 90] deg",
        )
        require(
            all(np.isfinite(v) and v >= 0 for v in self.reflectivity.values()),
            self,
            "reflectivity",
            "values must be finite and >= 0",
        )
        require(
            self.force_rest_voltage < self.adc_reference_voltage,
            self,
            "force_rest_voltage",
            "must be below adc_reference_voltage",
        )

    @property
    def detection_range(self):
        return self.detection_range_cm * 1e-2

    @property
    def silicone_thickness(self):
        return self.silicone_thickness_mm * 1e-3

    @property
    def light_gain(self):
        """k in V = k·ρ·cosθ/d² [V·m²]."""
        return self.detection_voltage * self.detection_range**2


def proximity_voltage(distance, cos_angle, reflectivity, config):
    """The proximity model (vectorised): V [V] for distances [m] to the
    reflecting surface, cosines of the angle off the normal, reflectivities.
    Touching (d ≤ 0) saturates; d = +inf (nothing) gives 0 V; a NaN
    distance saturates (unknown is never "nothing near")."""
    distance = np.asarray(distance, dtype=float)
    v_max = config.adc_reference_voltage
    cos_min = np.cos(np.radians(config.field_of_view_half_angle_deg))
    in_view = np.asarray(cos_angle) >= cos_min - 1e-12
    apart = distance > 0  # False for NaN as well
    safe = np.where(apart, distance, 1.0)  # 1/inf² = 0: no warnings
    v = (
        config.light_gain
        * np.asarray(reflectivity)
        * np.clip(cos_angle, 0.0, 1.0)
        / (safe * safe)
    )
    v = np.where(in_view, v, 0.0)
    v = np.where(apart, v, v_max)
    return np.minimum(v, v_max)


def seeded_gaussian(seed, step, size):
    """Standard normal samples, a pure function of (seed, step): splitmix64
    of a counter, then Box–Muller (numba; a fresh numpy Generator per
    sample costs ~50 µs)."""
    mask = 0xFFFFFFFFFFFFFFFF
    base = (
        (int(seed) * 0xD1B54A32D192ED03) ^ (int(step) * 0xAEF17502108EF2D9)
    ) & mask
    return _splitmix_gaussian(np.uint64(base), int(size))


@njit(cache=True)
def _splitmix_gaussian(base, size):
    out = np.empty(size)
    golden = np.uint64(0x9E3779B97F4A7C15)
    m1 = np.uint64(0xBF58476D1CE4E5B9)
    m2 = np.uint64(0x94D049BB133111EB)
    scale = 1.0 / 9007199254740992.0  # 2^-53
    for i in range(size):
        u = np.empty(2)
        for j in range(2):
            z = base + np.uint64(2 * i + j + 1) * golden
            z = (z ^ (z >> np.uint64(30))) * m1
            z = (z ^ (z >> np.uint64(27))) * m2
            z = z ^ (z >> np.uint64(31))
            u[j] = (float(z >> np.uint64(11)) + 0.5) * scale
        out[i] = np.sqrt(-2.0 * np.log(u[0])) * np.cos(2.0 * np.pi * u[1])
    return out


def force_from_penetration(penetration, config):
    """Silicone pad force [N] for penetration depths [m] (vectorised)."""
    compression = np.clip(penetration, 0.0, config.silicone_thickness)
    return config.silicone_stiffness * compression


def voltages_to_counts(voltages, config):
    """10-bit ADC: counts 0..1023 for 0..V_ref (round to nearest)."""
    counts = np.round(
        np.asarray(voltages) / config.adc_reference_voltage * ADC_MAX_COUNT
    )
    return np.clip(counts, 0, ADC_MAX_COUNT)


class ProximitySkin(LeafSystem):
    """49-element proximity/contact-force skin on a robot link.

    .. pydrake_system::

        name: ProximitySkin
        input_ports:
        - query_object
        output_ports:
        - adc_counts
        - element_voltages
        - element_distance
        - contact_force
        - fault

    - ``query_object``: SceneGraph's query output (poses of the robot link
      carrying the taxels and of the obstacles).
    - ``adc_counts`` (49,): the ADC counts (0..1023) of the last sample,
      element 7·module + element, updated every ``period``.
    - ``element_voltages`` (49,) [V]: the noiseless element voltages of the
      last sample (ground truth for tests and plots).
    - ``element_distance`` (49,) [m]: per proximity detector, the distance
      from its measuring point to the obstacle it sees; per force element
      the signed distance from the taxel origin (negative = penetration);
      ``inf`` when nothing is within ``max_query_distance`` (force
      elements: within the silicone thickness); emitters: NaN.
    - ``contact_force`` (49,) [N]: the silicone pad force of force elements
      (0 elsewhere).
    - ``fault`` (1,): 1 when the last sample could not be measured because
      a pose in the SceneGraph was NaN/inf (Drake's RuntimeError on reading
      the query). Such a sample has no valid data: ``adc_counts``,
      ``element_voltages`` and ``contact_force`` are NaN (the bus encoder
      sends no frame for them, so the decoder raises ``skin_fault`` and the
      classifier outputs its fault level, 7 = stop, by default) and
      ``element_distance`` is 0 (an obstacle at every element; emitters
      NaN). It clears at the next sample whose poses are finite.

    Args:
      plant: the finalized MultibodyPlant registered with the SceneGraph.
      config: ProximitySkinConfig.
      model_instance: the robot model instance holding the taxel frames.
      ignored_model_instances: instances whose geometry is never an
        obstacle (default ``[model_instance]``).
    """

    def __init__(
        self, plant, config, model_instance, ignored_model_instances=None
    ):
        super().__init__()
        self._config = validate_config(config)
        frames = []
        for module in range(NUM_MODULES):
            for element in range(ELEMENTS_PER_MODULE):
                base = config.taxel_index_base
                name = config.taxel_frame_format.format(
                    module=module + base, element=element + base
                )
                if not plant.HasFrameNamed(name, model_instance):
                    raise ConfigError(
                        f"ProximitySkinConfig.taxel_frame_format = "
                        f"{config.taxel_frame_format!r}: no frame {name!r} in "
                        f"model instance "
                        f"{plant.GetModelInstanceName(model_instance)!r}"
                    )
                frames.append(plant.GetFrameByName(name, model_instance))
        # Taxels grouped by body: the body's geometry frame id, the taxel
        # indices and their poses X_BT (origin, normal) in the body frame.
        self._body_groups = []
        bodies = {}
        for index, frame in enumerate(frames):
            bodies.setdefault(int(frame.body().index()), []).append(index)
        for body_index, indices in bodies.items():
            body = frames[indices[0]].body()
            X_BT = [frames[i].GetFixedPoseInBodyFrame() for i in indices]
            p_BT = np.array([X.translation() for X in X_BT])
            n_BT = np.array([X.rotation().matrix()[:, 2] for X in X_BT])
            self._body_groups.append(
                (
                    plant.GetBodyFrameIdOrThrow(body.index()),
                    np.array(indices),
                    p_BT,
                    n_BT,
                )
            )

        pairs = np.asarray(config.proximity_pairs, dtype=int).reshape(-1, 2)
        roles = np.full(NUM_ELEMENTS, ROLE_FORCE)
        roles[pairs[:, 0]] = ROLE_EMITTER
        roles[pairs[:, 1]] = ROLE_DETECTOR
        self._roles = roles
        self._pairs = pairs
        self._force_indices = np.nonzero(roles == ROLE_FORCE)[0]

        # Geometry ids that are never obstacles, and reflectivity of others.
        if ignored_model_instances is None:
            ignored_model_instances = [model_instance]
        ignored = {int(i) for i in ignored_model_instances}
        self._ignored_ids = set()
        self._reflectivity = {}
        unknown = set(config.reflectivity)
        for i in range(plant.num_bodies()):
            body = plant.get_body(BodyIndex(i))
            ids = plant.GetCollisionGeometriesForBody(body)
            if int(body.model_instance()) in ignored:
                self._ignored_ids.update(ids)
                continue
            rho = config.reflectivity.get(
                body.name(), config.default_reflectivity
            )
            unknown.discard(body.name())
            for gid in ids:
                self._reflectivity[gid] = rho
        if unknown:
            raise ConfigError(
                f"ProximitySkinConfig.reflectivity: no body "
                f"named {sorted(unknown)} in the plant"
            )

        self._query_port = self.DeclareAbstractInputPort(
            "query_object", AbstractValue.Make(QueryObject())
        )
        n = NUM_ELEMENTS
        # State: [counts (n), voltages (n), distance (n), force (n), fault].
        initial = np.concatenate(
            [np.zeros(n), np.zeros(n), np.full(n, np.inf), np.zeros(n), [0.0]]
        )
        self._state_index = self.DeclareDiscreteState(initial)
        self.DeclarePeriodicDiscreteUpdateEvent(
            config.period, 0.0, self._Sample
        )
        self.DeclareInitializationDiscreteUpdateEvent(self._Sample)
        self.DeclareForcedDiscreteUpdateEvent(self._Sample)
        ticket = {self.discrete_state_ticket(self._state_index)}
        for k, name in enumerate(
            (
                "adc_counts",
                "element_voltages",
                "element_distance",
                "contact_force",
            )
        ):
            self.DeclareVectorOutputPort(
                name,
                n,
                self._make_output(slice(k * n, (k + 1) * n)),
                prerequisites_of_calc=ticket,
            )
        self.DeclareVectorOutputPort(
            "fault",
            1,
            self._make_output(slice(4 * n, 4 * n + 1)),
            prerequisites_of_calc=ticket,
        )

    # Layout accessors (for the classifier and plots).
    @property
    def element_roles(self):
        """(49,) ROLE_FORCE / ROLE_EMITTER / ROLE_DETECTOR per element."""
        return self._roles.copy()

    @property
    def detector_indices(self):
        return self._pairs[:, 1].copy()

    @property
    def force_indices(self):
        return self._force_indices.copy()

    def _make_output(self, part):
        def calc(context, output):
            output.SetFromVector(
                context.get_discrete_state(self._state_index).value()[part]
            )

        return calc

    def taxel_poses_W(self, query):
        """(p_WT (49, 3), n_WT (49, 3)) from the query object."""
        p_WT = np.empty((NUM_ELEMENTS, 3))
        n_WT = np.empty((NUM_ELEMENTS, 3))
        for frame_id, indices, p_BT, n_BT in self._body_groups:
            X_WB = query.GetPoseInWorld(frame_id)
            R = X_WB.rotation().matrix()
            p_WT[indices] = p_BT @ R.T + X_WB.translation()
            n_WT[indices] = n_BT @ R.T
        return p_WT, n_WT

    def _measuring_points(self, p_WT, n_WT):
        """Proximity points (midpoints of the pairs, mean normals) and force
        element points, in W."""
        p_WP = 0.5 * (p_WT[self._pairs[:, 0]] + p_WT[self._pairs[:, 1]])
        n_WP = n_WT[self._pairs[:, 0]] + n_WT[self._pairs[:, 1]]
        n_WP /= np.linalg.norm(n_WP, axis=1, keepdims=True)
        return p_WP, n_WP, p_WT[self._force_indices]

    def _candidates(self, query, p_WT):
        """Obstacle geometries that can be within range of a taxel: one
        query from the centre of the taxels' bounding sphere (the distance
        is 1-Lipschitz, so nothing else can be). Returns (ids, rho)."""
        centre = p_WT.mean(axis=0)
        radius = float(np.max(np.linalg.norm(p_WT - centre, axis=1)))
        results = query.ComputeSignedDistanceToPoint(
            centre, radius + self._config.max_query_distance
        )
        ids = [r.id_G for r in results if r.id_G not in self._ignored_ids]
        rho = np.array(
            [
                self._reflectivity.get(g, self._config.default_reflectivity)
                for g in ids
            ]
        )
        return ids, rho

    def _distances(self, query, ids, points):
        """φ (G, N) and ∇φ_W (G, N, 3) of the points to each geometry:
        vectorised for primitives, Drake's point query otherwise."""
        inspector = query.inspector()
        phi = np.empty((len(ids), len(points)))
        grad = np.empty((len(ids), len(points), 3))
        for g, geometry_id in enumerate(ids):  # the few geometries near
            result = signed_distance_to_points(
                inspector.GetShape(geometry_id),
                query.GetPoseInWorld(geometry_id),
                points,
            )
            if result is None:  # meshes, ellipsoids
                result = self._distances_by_query(query, geometry_id, points)
            phi[g], grad[g] = result
        return phi, grad

    @staticmethod
    def _distances_by_query(query, geometry_id, points):
        phi = np.full(len(points), np.inf)
        grad = np.zeros((len(points), 3))
        for k, p in enumerate(points):
            for r in query.ComputeSignedDistanceToPoint(p):
                if r.id_G == geometry_id:
                    phi[k], grad[k] = r.distance, r.grad_W
        return phi, grad

    def measure(self, query):
        """(voltages, distance, force) without noise, (49,) each."""
        config = self._config
        p_WT, n_WT = self.taxel_poses_W(query)
        voltages = np.zeros(NUM_ELEMENTS)
        distance = np.full(NUM_ELEMENTS, np.inf)
        distance[self._pairs[:, 0]] = np.nan
        force = np.zeros(NUM_ELEMENTS)
        voltages[self._force_indices] = config.force_rest_voltage
        ids, rho = self._candidates(query, p_WT)
        if not ids:
            return voltages, distance, force
        p_WP, n_WP, p_WF = self._measuring_points(p_WT, n_WT)
        phi, grad = self._distances(query, ids, np.vstack([p_WP, p_WF]))
        n_pairs = len(p_WP)
        # Proximity: the brightest geometry in range of each point.
        phi_P, grad_P = phi[:, :n_pairs], grad[:, :n_pairs]
        in_range = phi_P <= config.max_query_distance
        # Direction from the point to the obstacle: −∇φ outside, ∇φ inside.
        u = np.where((phi_P > 0)[..., None], -grad_P, grad_P)
        cos_angle = np.einsum("gnk,nk->gn", u, n_WP)
        v = np.where(
            in_range,
            proximity_voltage(phi_P, cos_angle, rho[:, None], config),
            0.0,
        )
        best = np.argmax(v, axis=0)
        columns = np.arange(n_pairs)
        detectors = self._pairs[:, 1]
        voltages[detectors] = v[best, columns]
        nearest = np.where(in_range, phi_P, np.inf).min(axis=0)
        distance[detectors] = np.where(
            v[best, columns] > 0, phi_P[best, columns], nearest
        )
        # Force elements: penetration of the nearest geometry.
        phi_F = phi[:, n_pairs:].min(axis=0)
        touching = phi_F <= config.silicone_thickness
        distance[self._force_indices] = np.where(touching, phi_F, np.inf)
        force[self._force_indices] = force_from_penetration(
            np.where(touching, -phi_F, 0.0), config
        )
        voltages[self._force_indices] = np.minimum(
            config.force_rest_voltage
            + config.force_sensitivity * force[self._force_indices],
            config.adc_reference_voltage,
        )
        return voltages, distance, force

    def _fault_sample(self):
        """No valid data; an obstacle at every element (see ``fault``)."""
        n = NUM_ELEMENTS
        distance = np.zeros(n)
        distance[self._pairs[:, 0]] = np.nan
        return np.concatenate(
            [np.full(2 * n, np.nan), distance, np.full(n, np.nan), [1.0]]
        )

    def _Sample(self, context, discrete_state):
        config = self._config
        query = self._query_port.Eval(context)
        try:
            voltages, distance, force = self.measure(query)
        except RuntimeError as error:
            if not is_non_finite_pose_error(error):
                raise
            discrete_state.set_value(self._state_index, self._fault_sample())
            return
        step = int(round(context.get_time() / config.period))
        noisy = voltages + config.noise_std * seeded_gaussian(
            config.random_seed, step, NUM_ELEMENTS
        )
        counts = voltages_to_counts(noisy, config)
        discrete_state.set_value(
            self._state_index,
            np.concatenate([counts, voltages, distance, force, [0.0]]),
        )
