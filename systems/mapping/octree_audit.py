"""Ground-truth audit of the obstacle octree in a running simulation.

Validation needs to know, per sample, how often the monitor missed an
obstacle and how much free space it called an obstacle, against what the
simulated scene really holds. :class:`OctreeGroundTruthAudit` renders, every
``period``, each camera's noise-free depth image and Drake's label image
(which body every pixel sees) from the SceneGraph, and compares them with
the tree fused from that very capture:

* a **truth leaf** is a leaf of C(t) holding a visible obstacle point: a
  pixel whose label is neither the robot nor a background instance (the
  floor), within the camera's valid range, above the fuser's floor
  clearance. Every such pixel counts, also where the camera model returns
  nothing (grazing incidence, the edges of thin legs): a leaf seen only
  through such pixels is missed by the sensor, and the audit says so;
* a **missed leaf** is a truth leaf not in O(t); it is **isolated** when no
  leaf of its 26-neighbourhood is in O(t) either (noise moves a point by
  a few mm across a leaf boundary; an isolated miss is an obstacle the
  monitor does not see at all);
* a **false-alarm leaf** is a leaf of O(t) that holds no truth point and
  that some camera sees to be empty: the true range along the ray through
  the leaf centre goes more than half a leaf beyond it.

Timing: the cameras capture at the fuser's instants; the fusion at t_k
reads the images captured at t_{k-1} (Drake updates every system at one
instant from the state before that instant). The audit renders at t_a and
compares with the first tree fused after t_a, which is the one built from
the capture at t_a. The constructor checks that every camera runs at the
fuser's rate.

It also says, at every evaluation, whether the obstacle point of the true
closest robot–obstacle pair lies in C(t) and which label its leaf has:
the monitor claims a distance only for obstacles in C(t).
"""

import dataclasses
import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import ColorRenderCamera, QueryObject
from pydrake.systems.framework import BasicVector, LeafSystem
from scipy.ndimage import binary_dilation

from closerange.systems.common.config import (
    ConfigError,
    require,
    validate_config,
)
from closerange.systems.mapping.obstacle_octree import (
    OCCUPIED,
    OUTSIDE,
    ObstacleOctree,
)
from closerange.systems.perception.depth_camera import (
    pixel_ray_directions,
    resolve_frame,
)

#: Columns of the ``leaf_audit`` output (running totals since t = 0).
AUDIT_COLUMNS = (
    "audits",  # comparisons made
    "truth_leaves",  # truth leaves over all audits
    "missed_leaves",
    "missed_isolated",
    "max_missed_one_audit",
    "false_alarm_leaves",
    "obstacle_leaves",  # leaves of O(t) over all audits
)


@dataclasses.dataclass
class OctreeAuditConfig:
    """Attributes:
    period: [s] time between audits (a multiple of the fuser's update
      period, rounded to it); 0 = no audit.
    resolution_scale: the truth images' width and height as a share of
      each camera's (same field of view); 0.5 renders a quarter of the
      pixels, still about 1 cm per pixel at 3 m for a Kinect.
    background_instances: model instances whose surfaces are not
      obstacles (the floor; walls inside C(t) are obstacles).
    """

    period: float = 0.0
    resolution_scale: float = 0.5
    background_instances: list[str] = dataclasses.field(
        default_factory=lambda: ["floor"]
    )

    def validate(self):
        require(
            math.isfinite(self.period) and self.period >= 0,
            self,
            "period",
            "must be a finite number of seconds >= 0 (0: no audit)",
        )
        require(
            0 < self.resolution_scale <= 1,
            self,
            "resolution_scale",
            "must be in (0, 1]",
        )


class _Truth:
    """One render: obstacle points and per-camera depth (immutable)."""

    def __init__(self, time, p_W, views):
        self.time = time
        self.p_W = p_W  # (N, 3) visible obstacle points [m]
        self.views = views  # [(X_SW, camera_info, range_along_ray (H, W))]

    def __deepcopy__(self, memo):
        return self  # never mutated; Drake clones abstract state often

    @property
    def pending(self):
        return self.time is not None


#: The state between audits (no truth waiting for its tree).
_NO_TRUTH = _Truth(None, np.zeros((0, 3)), ())


class OctreeGroundTruthAudit(LeafSystem):
    """Compares the fused obstacle tree with the rendered ground truth.

    .. pydrake_system::

        name: OctreeGroundTruthAudit
        input_ports:
        - query_object
        - octree
        - true_closest_points_W
        output_ports:
        - leaf_audit
        - true_closest_in_close_range

    Inputs:
      query_object: the SceneGraph's QueryObject (renders the truth).
      octree: the fuser's ObstacleOctree.
      true_closest_points_W: [p_WA, p_WB] (6) of the true closest robot (A)
        – obstacle (B) pair [m], from GroundTruthDistance.

    Outputs:
      leaf_audit: running totals, the columns of ``AUDIT_COLUMNS``.
      true_closest_in_close_range: [in C(t) (1/0), label of the leaf
        holding p_WB (``obstacle_octree`` labels; 255 outside the box)].

    Args:
      plant: the scene's MultibodyPlant.
      cameras: the DepthCameraConfigs of the cameras fused.
      robot_instances: the robot's model instances (their pixels are not
        obstacles).
      octree_config: the fuser's ObstacleOctreeConfig (update period, floor
        clearance).
      config: OctreeAuditConfig.
    """

    def __init__(self, plant, cameras, robot_instances, octree_config, config):
        super().__init__()
        validate_config(config)
        require(config.period > 0, config, "period", "must be > 0 to audit")
        tick = octree_config.update_period
        for camera in cameras:
            if abs(camera.rate_hz * tick - 1.0) > 1e-6:
                raise ConfigError(
                    f"OctreeGroundTruthAudit: camera {camera.name!r} runs "
                    f"at {camera.rate_hz} Hz, the fuser every {tick} s; the "
                    "audit needs cameras that capture at the fuser's rate"
                )
        self._every = max(1, round(config.period / tick))
        self._floor_top = octree_config.floor_z + octree_config.floor_clearance
        not_obstacle = set()
        for instance in robot_instances:
            not_obstacle |= {int(b) for b in plant.GetBodyIndices(instance)}
        for name in config.background_instances:
            if not plant.HasModelInstanceNamed(name):
                raise ConfigError(
                    f"OctreeAuditConfig.background_instances: no model "
                    f"instance {name!r} in the scene"
                )
            instance = plant.GetModelInstanceByName(name)
            not_obstacle |= {int(b) for b in plant.GetBodyIndices(instance)}
        self._obstacle_labels = np.array(
            [
                b
                for b in range(plant.num_bodies())
                if b not in not_obstacle and b != 0
            ],
            dtype=np.int64,
        )
        self._cameras = []
        for camera in cameras:
            scaled = dataclasses.replace(
                camera,
                width=max(3, round(camera.width * config.resolution_scale)),
                height=max(3, round(camera.height * config.resolution_scale)),
            )
            frame = resolve_frame(plant, camera.parent_frame)
            X_BS = (
                frame.GetFixedPoseInBodyFrame()
                @ camera.X_PS.GetDeterministicValue()
            )
            depth_camera = scaled.depth_render_camera()
            info = scaled.camera_info()
            directions = pixel_ray_directions(info).reshape(-1, 3)
            self._cameras.append(
                (
                    plant.GetBodyFrameIdOrThrow(frame.body().index()),
                    X_BS,
                    depth_camera,
                    ColorRenderCamera(depth_camera.core()),
                    info,
                    directions,
                    np.linalg.norm(directions, axis=1),
                    (scaled.min_range, scaled.max_range),
                )
            )

        self._query_port = self.DeclareAbstractInputPort(
            "query_object", AbstractValue.Make(QueryObject())
        )
        self._octree_port = self.DeclareAbstractInputPort(
            "octree", AbstractValue.Make(object())
        )
        self._closest_port = self.DeclareVectorInputPort(
            "true_closest_points_W", 6
        )
        self._totals = self.DeclareDiscreteState(len(AUDIT_COLUMNS))
        # [ticks since start]; the truth waiting for its tree.
        self._ticks = self.DeclareDiscreteState(1)
        self._pending = self.DeclareAbstractState(
            AbstractValue.Make(_NO_TRUTH)
        )
        self.DeclarePeriodicUnrestrictedUpdateEvent(tick, 0.0, self._Update)
        self.DeclareStateOutputPort("leaf_audit", self._totals)
        self.DeclareVectorOutputPort(
            "true_closest_in_close_range",
            BasicVector(2),
            self.CalcTrueClosestInCloseRange,
            prerequisites_of_calc={
                self._octree_port.ticket(),
                self._closest_port.ticket(),
            },
        )

    # Closest pair ------------------------------------------------------------
    def CalcTrueClosestInCloseRange(self, context, output):
        tree = self._octree_port.Eval(context)
        p_WB = np.asarray(self._closest_port.Eval(context))[3:6]
        if not isinstance(tree, ObstacleOctree) or not np.all(
            np.isfinite(p_WB)
        ):
            output.SetFromVector([0.0, float(OUTSIDE)])
            return
        p_B = tree.X_WB.inverse().multiply(p_WB.reshape(3, 1)).T
        flat = tree.grid.flat_index_B(p_B)[0]
        if flat < 0:
            output.SetFromVector([0.0, float(OUTSIDE)])
            return
        output.SetFromVector(
            [float(tree.in_close_range[flat]), float(tree.labels[flat])]
        )

    # Audit ---------------------------------------------------------------
    def _Update(self, context, state):
        ticks = int(context.get_discrete_state(self._ticks).GetAtIndex(0))
        state.get_mutable_discrete_state(self._ticks).SetAtIndex(0, ticks + 1)
        pending = context.get_abstract_state(int(self._pending)).get_value()
        tree = self._octree_port.Eval(context)
        if pending.pending and isinstance(tree, ObstacleOctree):
            if self.is_tree_of(tree, pending):
                totals = np.array(
                    context.get_discrete_state(self._totals).value()
                )
                counts = self.compare(pending, tree)
                maximum = max(totals[4], counts[4])
                totals += counts
                totals[4] = maximum
                state.get_mutable_discrete_state(self._totals).SetFromVector(
                    totals
                )
                pending = _NO_TRUTH
        if not pending.pending and ticks > 0 and ticks % self._every == 0:
            pending = self.render(
                self._query_port.Eval(context), context.get_time()
            )
        state.get_mutable_abstract_state(int(self._pending)).set_value(pending)

    @staticmethod
    def is_tree_of(tree, truth):
        """Whether ``tree`` is the one fused from the capture ``truth``
        renders: the first tree fused after it (see module docstring)."""
        return tree.time > truth.time + 1e-9

    def render(self, query, time):
        """The truth of this instant: obstacle points and depth per
        camera."""
        points, views = [], []
        for (
            frame_id,
            X_BS,
            depth_camera,
            label_camera,
            info,
            directions,
            norms,
            (near, far),
        ) in self._cameras:
            X_WS = query.GetPoseInWorld(frame_id) @ X_BS
            z = (
                query.RenderDepthImage(depth_camera, frame_id, X_BS)
                .data[:, :, 0]
                .reshape(-1)
                .astype(float)
            )
            labels = (
                query.RenderLabelImage(label_camera, frame_id, X_BS)
                .data[:, :, 0]
                .reshape(-1)
            )
            valid = np.isfinite(z) & (z >= near) & (z <= far)
            obstacle = valid & np.isin(labels, self._obstacle_labels)
            p_S = directions[obstacle] * z[obstacle, None]
            points.append(X_WS.multiply(p_S.T).T)
            # Range along each pixel's ray. Only a valid return shows space
            # to be empty (as the sensor could): a ray beyond the valid
            # range frees nothing here either.
            ranges = np.where(valid, z, 0.0) * norms
            ranges.setflags(write=False)
            views.append((X_WS.inverse(), info, ranges))
        p_W = np.concatenate(points) if points else np.zeros((0, 3))
        p_W.setflags(write=False)
        return _Truth(time, p_W, views)

    def compare(self, truth, tree):
        """Counts (AUDIT_COLUMNS) of one audit of ``tree`` against
        ``truth``."""
        grid = tree.grid
        p_B = tree.X_WB.inverse().multiply(truth.p_W.T).T
        p_B = p_B[p_B[:, 2] >= self._floor_top]
        flat = grid.flat_index_B(p_B)
        holding = np.unique(flat[flat >= 0])
        truth_leaves = holding[tree.in_close_range[holding]]
        in_O = tree.labels >= OCCUPIED
        missed = truth_leaves[~in_O[truth_leaves]]
        near_O = binary_dilation(
            in_O.reshape(grid.shape), structure=np.ones((3, 3, 3), bool)
        ).reshape(-1)
        isolated = missed[~near_O[missed]]
        obstacle_leaves = np.flatnonzero(in_O)
        empty = obstacle_leaves[~np.isin(obstacle_leaves, holding)]
        centres_W = tree.X_WB.multiply(grid.centres_B(empty).T).T
        seen_free = self._seen_free(truth, centres_W, grid.leaf_size)
        return np.array(
            [
                1,
                len(truth_leaves),
                len(missed),
                len(isolated),
                len(missed),  # this audit's; the caller keeps the maximum
                int(np.count_nonzero(seen_free)),
                len(obstacle_leaves),
            ],
            dtype=float,
        )

    @staticmethod
    def _seen_free(truth, centres_W, h):
        """Whether some camera's true ray through each centre goes more
        than h/2 beyond it."""
        free = np.zeros(len(centres_W), bool)
        for X_SW, info, ranges in truth.views:
            p_S = X_SW.multiply(centres_W.T).T
            z = p_S[:, 2]
            ahead = z > 1e-6
            safe_z = np.where(ahead, z, 1.0)
            u = np.rint(info.focal_x() * p_S[:, 0] / safe_z + info.center_x())
            v = np.rint(info.focal_y() * p_S[:, 1] / safe_z + info.center_y())
            inside = (
                ahead
                & (u >= 0)
                & (u < info.width())
                & (v >= 0)
                & (v < info.height())
            )
            index = np.where(
                inside,
                v.astype(np.int64) * info.width() + u.astype(np.int64),
                0,
            )
            distance = np.linalg.norm(p_S, axis=1)
            free |= inside & (ranges[index] > distance + h / 2)
        return free
