"""Reference for :meth:`ProximitySkin.measure`: the same measurement with
one Drake ``ComputeSignedDistanceToPoint`` query per measuring point (no
candidate gating, no vectorised primitive distances), the taxel poses from
the plant's frames and the body poses in the QueryObject."""

import numpy as np
from pydrake.multibody.tree import BodyIndex

from closerange.systems.skin.proximity_skin import (
    ELEMENTS_PER_MODULE,
    NUM_ELEMENTS,
    NUM_MODULES,
    force_from_penetration,
    proximity_voltage,
)


class SkinByPointQueries:
    """Measures like ``ProximitySkin(plant, config, model_instance,
    ignored_model_instances)`` from a QueryObject."""

    def __init__(
        self, plant, config, model_instance, ignored_model_instances=None
    ):
        self._config = config
        base = config.taxel_index_base
        self._taxels = []  # (body frame id, X_BT) per element
        for module in range(NUM_MODULES):
            for element in range(ELEMENTS_PER_MODULE):
                frame = plant.GetFrameByName(
                    config.taxel_frame_format.format(
                        module=module + base, element=element + base
                    ),
                    model_instance,
                )
                self._taxels.append(
                    (
                        plant.GetBodyFrameIdOrThrow(frame.body().index()),
                        frame.GetFixedPoseInBodyFrame(),
                    )
                )
        self._pairs = np.asarray(config.proximity_pairs, int).reshape(-1, 2)
        paired = set(self._pairs.ravel())
        self._force = np.array(
            [k for k in range(NUM_ELEMENTS) if k not in paired]
        )
        ignored = {
            int(i) for i in (ignored_model_instances or [model_instance])
        }
        self._ignored = set()
        self._reflectivity = {}
        for i in range(plant.num_bodies()):
            body = plant.get_body(BodyIndex(i))
            for gid in plant.GetCollisionGeometriesForBody(body):
                if int(body.model_instance()) in ignored:
                    self._ignored.add(gid)
                else:
                    self._reflectivity[gid] = config.reflectivity.get(
                        body.name(), config.default_reflectivity
                    )

    def _taxel_poses_W(self, query):
        p_WT = np.empty((NUM_ELEMENTS, 3))
        n_WT = np.empty((NUM_ELEMENTS, 3))
        for k, (frame_id, X_BT) in enumerate(self._taxels):
            X_WT = query.GetPoseInWorld(frame_id) @ X_BT
            p_WT[k] = X_WT.translation()
            n_WT[k] = X_WT.rotation().matrix()[:, 2]
        return p_WT, n_WT

    def _nearest(self, query, p_WQ, threshold):
        """(distance, unit direction Q→obstacle, reflectivity) of the
        obstacle geometries within ``threshold`` of Q."""
        kept = [
            r
            for r in query.ComputeSignedDistanceToPoint(p_WQ, threshold)
            if r.id_G not in self._ignored
        ]
        distance = np.array([r.distance for r in kept])
        grad = np.array([r.grad_W for r in kept]).reshape(-1, 3)
        rho = np.array([self._reflectivity[r.id_G] for r in kept])
        # Outside: grad points obstacle → Q; inside it points Q → surface.
        direction = np.where((distance > 0)[:, None], -grad, grad)
        return distance, direction, rho

    def measure(self, query):
        """(voltages, distance, force) without noise, (49,) each."""
        config = self._config
        p_WT, n_WT = self._taxel_poses_W(query)
        voltages = np.zeros(NUM_ELEMENTS)
        distance = np.full(NUM_ELEMENTS, np.inf)
        distance[self._pairs[:, 0]] = np.nan
        force = np.zeros(NUM_ELEMENTS)
        for emitter, detector in self._pairs:
            p_WQ = 0.5 * (p_WT[emitter] + p_WT[detector])
            n_W = n_WT[emitter] + n_WT[detector]
            n_W /= np.linalg.norm(n_W)
            d, u, rho = self._nearest(query, p_WQ, config.max_query_distance)
            if d.size == 0:
                continue
            v = proximity_voltage(d, u @ n_W, rho, config)
            best = int(np.argmax(v))
            voltages[detector] = v[best]
            distance[detector] = d[best] if v[best] > 0 else float(np.min(d))
        for k in self._force:
            d, _, _ = self._nearest(query, p_WT[k], config.silicone_thickness)
            if d.size:
                distance[k] = float(np.min(d))
        penetration = np.where(
            np.isfinite(distance[self._force]), -distance[self._force], 0.0
        )
        force[self._force] = force_from_penetration(penetration, config)
        voltages[self._force] = np.minimum(
            config.force_rest_voltage
            + config.force_sensitivity * force[self._force],
            config.adc_reference_voltage,
        )
        return voltages, distance, force
