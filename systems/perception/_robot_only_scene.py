"""A private, robot-only copy of a robot's kinematics and perception geometry.

The self-filter ("Realtime URDF Filter", seed §3.2) "renders a virtual depth
image based on the known robot model and the current robot state". Drake's
Python API cannot make one renderer see only some geometries of a SceneGraph,
so the filter owns a second MultibodyPlant + SceneGraph holding copies of the
robot's bodies, joints and perception geometries, each inflated by a
padding. It is never stepped: a ``MultibodyPositionToGeometryPose`` poses it
from the *measured* robot positions.

Perception geometry (:func:`inflate_shape`): Box, Sphere, Cylinder, Capsule
and Ellipsoid are grown exactly along their normals; Mesh and Convex (OBJ or
glTF) become the convex polytope bounding their hull grown by the padding
(:func:`closerange.systems.common.mesh_geometry.bounding_polytope`, within
a tolerance of it), registered as a Convex; an unpadded Mesh is registered as
its triangles in an in-memory OBJ, so that neither its file's materials nor
missing texture files reach the private renderer. Any other shape is a
ConfigError naming the body and the geometry.

:class:`RobotOnlyScene` builds that copy from any finalized plant and the names
of the model instances that count as robot; it maps the robot's position
vector (the concatenation of each robot instance's positions, in the order the
instances are named, as ``plant.GetPositions(context, instance)`` returns
them) onto the private plant's positions.
"""

import functools

import numpy as np
from pydrake.common import MemoryFile
from pydrake.geometry import (
    Box,
    Capsule,
    Convex,
    Cylinder,
    Ellipsoid,
    InMemoryMesh,
    Mesh,
    Role,
    SceneGraph,
    Sphere,
)
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import (
    BallRpyJoint,
    FixedOffsetFrame,
    JointIndex,
    PlanarJoint,
    PrismaticJoint,
    QuaternionFloatingJoint,
    RevoluteJoint,
    RpyFloatingJoint,
    WeldJoint,
)
from pydrake.systems.primitives import MatrixGain
from pydrake.systems.rendering import MultibodyPositionToGeometryPose
from scipy.spatial import ConvexHull

from closerange.systems.common.config import ConfigError
from closerange.systems.common.mesh_geometry import (
    UnsupportedMeshError,
    bounding_polytope,
    convex_hull,
    mesh_description,
    mesh_triangles,
    obj_text,
)
from closerange.systems.perception.render_engine import ensure_renderer

# [m] How far a padded mesh's bounding polytope may stand beyond its hull
# grown by the padding (along the hull's face normals) by default.
MESH_TOLERANCE = 0.002


def shape_contains(shape, p_GQ):
    """True if point Q (in the shape's frame G) is inside or on the
    shape; a Mesh or Convex: inside or on its convex hull."""
    x, y, z = (float(c) for c in p_GQ)
    if isinstance(shape, (Mesh, Convex)):
        _, normals, offsets = convex_hull(shape)
        return bool(np.all(normals @ np.array([x, y, z]) <= offsets + 1e-12))
    if isinstance(shape, Box):
        return (
            abs(x) <= shape.width() / 2
            and abs(y) <= shape.depth() / 2
            and abs(z) <= shape.height() / 2
        )
    if isinstance(shape, Sphere):
        return x * x + y * y + z * z <= shape.radius() ** 2
    if isinstance(shape, Cylinder):
        return (
            x * x + y * y <= shape.radius() ** 2
            and abs(z) <= shape.length() / 2
        )
    if isinstance(shape, Capsule):
        zc = min(max(z, -shape.length() / 2), shape.length() / 2)
        return x * x + y * y + (z - zc) ** 2 <= shape.radius() ** 2
    if isinstance(shape, Ellipsoid):
        return (x / shape.a()) ** 2 + (y / shape.b()) ** 2 + (
            z / shape.c()
        ) ** 2 <= 1.0
    return False


def inflate_shape(shape, padding, mesh_tolerance=MESH_TOLERANCE):
    """A copy of a shape grown by ``padding`` [m] along every outward
    normal: primitives exactly (Box faces, Sphere/Cylinder/Capsule radii,
    Cylinder end caps; Ellipsoid semi-axes, which bounds the true offset
    surface from inside by at most padding·(1 − b/a)); a Mesh or Convex as
    a Convex, the polytope bounding its convex hull grown by the padding
    within ``mesh_tolerance`` (mesh_geometry.bounding_polytope: the
    padded robot covers the padded mesh, and more in its concave parts);
    with padding 0 a Convex is itself and a Mesh its triangles as an
    in-memory OBJ (:func:`render_mesh`). UnsupportedMeshError for a mesh
    file that is not a surface (OBJ, glTF), ConfigError for any other
    shape."""
    p = float(padding)
    if isinstance(shape, Box):
        return Box(
            shape.width() + 2 * p,
            shape.depth() + 2 * p,
            shape.height() + 2 * p,
        )
    if isinstance(shape, Sphere):
        return Sphere(shape.radius() + p)
    if isinstance(shape, Cylinder):
        return Cylinder(shape.radius() + p, shape.length() + 2 * p)
    if isinstance(shape, Capsule):
        return Capsule(shape.radius() + p, shape.length())
    if isinstance(shape, Ellipsoid):
        return Ellipsoid(shape.a() + p, shape.b() + p, shape.c() + p)
    if isinstance(shape, (Mesh, Convex)):
        if p == 0.0:
            return shape if isinstance(shape, Convex) else render_mesh(shape)
        polytope = bounding_polytope(shape, p, mesh_tolerance)
        return Convex(
            np.asfortranarray(polytope.vertices.T),
            f"padded {mesh_description(shape)}".replace("\n", " "),
        )
    raise ConfigError(
        f"unsupported shape {type(shape).__name__}: the self-filter "
        f"supports Box, Sphere, Cylinder, Capsule, Ellipsoid, Mesh and "
        f"Convex (OBJ, glTF)"
    )


def render_mesh(shape):
    """A Mesh's triangles as an in-memory OBJ Mesh with vertex normals and
    no materials (scale applied): what a depth render of the robot needs,
    without the file's materials (Drake warns that a colour given to a
    glTF is ignored) or its texture files (VTK refuses a glTF whose
    textures are missing, and an OBJ without normals)."""
    return Mesh(
        InMemoryMesh(
            mesh_file=MemoryFile(
                _obj_contents(shape), ".obj", mesh_description(shape)
            )
        )
    )


def _obj_contents(shape):
    source = shape.source()
    if not source.is_path():
        return obj_text(*mesh_triangles(shape))
    return _obj_of_file(
        str(source.path()), tuple(float(s) for s in shape.scale3())
    )


@functools.lru_cache(maxsize=64)
def _obj_of_file(path, scale):
    return obj_text(*mesh_triangles(Mesh(path, np.array(scale))))


@functools.lru_cache(maxsize=None)
def _unit_sphere_polytope(n):
    """UV polyhedron with n latitude bands and 2n meridians, vertices on
    the unit sphere (inscribed, as VTK tessellates a sphere): (V, 3)
    vertices and the smallest distance of a face plane from the centre
    (<= 1; scaling the vertices by its inverse gives a polyhedron that
    contains the unit ball)."""
    theta = np.pi * np.arange(1, n) / n
    phi = 2.0 * np.pi * np.arange(2 * n) / (2 * n)
    st, ct = np.sin(theta)[:, None], np.cos(theta)[:, None]
    ring = np.stack(
        [
            st * np.cos(phi),
            st * np.sin(phi),
            np.broadcast_to(ct, (n - 1, 2 * n)),
        ],
        axis=-1,
    )
    points = np.vstack(
        [[[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]], ring.reshape(-1, 3)]
    )
    points.flags.writeable = False
    # ConvexHull equations: unit outward normal n and offset b, n·x + b = 0.
    return points, float((-ConvexHull(points).equations[:, 3]).min())


def _sphere_polytope(radius, tolerance, contain):
    """Vertices (V, 3) of a UV polyhedron for the ball of ``radius`` with
    the fewest bands (>= 3) whose surface is within ``tolerance`` of the
    sphere: outside it and containing the ball (``contain``), or inside it
    with the vertices on the sphere."""
    for n in range(3, 129):
        points, d_min = _unit_sphere_polytope(n)
        if contain and radius * (1.0 / d_min - 1.0) <= tolerance:
            return radius / d_min * points
        if not contain and radius * (1.0 - d_min) <= tolerance:
            return radius * points
    return radius * points / (d_min if contain else 1.0)


def _polygon(radius, tolerance, contain):
    """(sides, vertex radius) of the fewest-sided regular polygon (>= 6)
    within ``tolerance`` of the circle of ``radius``: circumscribed
    (``contain``) or inscribed."""
    for n in range(6, 513):
        c = np.cos(np.pi / n)
        if contain and radius * (1.0 / c - 1.0) <= tolerance:
            return n, radius / c
        if not contain and radius * (1.0 - c) <= tolerance:
            return n, radius
    return n, radius / (c if contain else 1.0)


def render_polytope(shape, tolerance, label="robot", contain=True):
    """A coarse stand-in for a curved primitive, for fast rendering: a
    Convex within ``tolerance`` [m] of the shape's surface that either
    *contains* the shape (``contain``: lies outside it, for a padded robot
    that must cover the robot) or is *inscribed* in it (vertices on the
    surface, like VTK's own tessellation, never outside the robot).
    Sphere, Ellipsoid: a UV polyhedron (an Ellipsoid's is the sphere's
    mapped by the semi-axes, within max semi-axis × the unit error);
    Capsule: that polyhedron swept along the axis (the hull of two copies:
    Minkowski sum with the segment, same error); Cylinder: a regular prism.
    VTK tessellates Drake's primitives finely (thousands of triangles per
    sphere or capsule, ≈ 1 ms each per 640 × 480 render on llvmpipe); these
    have tens to hundreds. Box, Mesh and Convex are returned unchanged, and
    so is every shape when ``tolerance`` is 0."""
    t = float(tolerance)
    if t <= 0.0:
        return shape
    if isinstance(shape, Sphere):
        points = _sphere_polytope(shape.radius(), t, contain)
    elif isinstance(shape, Ellipsoid):
        axes = np.array([shape.a(), shape.b(), shape.c()])
        points = _sphere_polytope(axes.max(), t, contain) / axes.max() * axes
    elif isinstance(shape, Capsule):
        ball = _sphere_polytope(shape.radius(), t, contain)
        half = np.array([0.0, 0.0, shape.length() / 2])
        points = np.vstack([ball + half, ball - half])
    elif isinstance(shape, Cylinder):
        n, rim_radius = _polygon(shape.radius(), t, contain)
        phi = 2.0 * np.pi * (np.arange(n) + 0.5) / n
        rim = rim_radius * np.stack([np.cos(phi), np.sin(phi)], axis=1)
        half = shape.length() / 2
        points = np.vstack(
            [np.c_[rim, np.full(n, half)], np.c_[rim, np.full(n, -half)]]
        )
    else:
        return shape
    return Convex(np.asfortranarray(points.T), label)


class RobotOnlyScene:
    """The robot-only MultibodyPlant + SceneGraph of a self-filter.

    Build it with :meth:`AddTo` into a DiagramBuilder: that adds the private
    SceneGraph (with its own RenderEngineVtk), a MatrixGain that permutes the
    robot position vector into the private plant's order, and the
    MultibodyPositionToGeometryPose. Then

    * ``positions_input``: the input port to feed the robot positions;
    * ``query_output``: the private SceneGraph's QueryObject port;
    * :meth:`camera_mount` gives (FrameId, X_FS) for a camera mounted on a
      frame of the source plant, in the private scene.
    """

    def __init__(
        self,
        plant,
        scene_graph,
        robot_model_instances,
        padding,
        renderer_name,
        sensor_on_body=None,
        facet_tolerance=0.0,
        render_bodies=None,
    ):
        """``facet_tolerance`` [m] > 0 renders curved primitives as the
        coarse polyhedra of :func:`render_polytope` (a fast render), within
        that distance of the (padded) surface: containing it when
        ``padding`` > 0 (the padded robot still covers the padded shapes),
        inscribed when ``padding`` is 0 (never outside the robot, as VTK's
        own tessellation); 0 renders Drake's primitives (VTK's fine
        tessellation).

        ``sensor_on_body``: optional (source Body, p_BS) of a sensor
        rigidly attached to a robot body: geometries of that body whose
        *padded* shape contains the sensor origin S (a padded camera housing
        or mast would blind the virtual camera) are left out; their names
        are in ``excluded_geometries``.

        ``render_bodies``: optional set of source-plant BodyIndex values
        whose geometry is registered for rendering; the (padded) perception
        geometries of the other robot bodies are not registered but listed
        in ``unrendered_geometries`` as (source BodyIndex, padded shape,
        X_BG, name), for a caller that draws them itself (the depth
        self-filter ray-casts them). None: every body's geometry."""
        if not plant.is_finalized():
            raise ConfigError(
                "self-filter: the source plant must be finalized"
            )
        if not robot_model_instances:
            raise ConfigError(
                "self-filter robot_model_instances = []: name "
                "at least one model instance"
            )
        self.source_plant = plant
        self.padding = float(padding)
        self.facet_tolerance = float(facet_tolerance)
        self.renderer_name = renderer_name
        inspector = scene_graph.model_inspector()
        self._source_instances = []
        for name in robot_model_instances:
            if not plant.HasModelInstanceNamed(name):
                raise ConfigError(
                    f"self-filter robot_model_instances: no model instance "
                    f"{name!r} in the plant"
                )
            self._source_instances.append(plant.GetModelInstanceByName(name))
        self._source_context = plant.CreateDefaultContext()
        self._sensor_on_body = sensor_on_body
        self._render_bodies = (
            None if render_bodies is None else {int(b) for b in render_bodies}
        )
        self.excluded_geometries = []
        self.unrendered_geometries = []
        # Private GeometryId -> the source plant's (uninflated) shape.
        self.source_shapes = {}

        self.plant = MultibodyPlant(0.0)
        self.scene_graph = SceneGraph()
        self.plant.RegisterAsSourceForSceneGraph(self.scene_graph)
        self._bodies = {}  # source BodyIndex -> private body
        self._frames = {}  # source FrameIndex -> private frame
        self._joint_pairs = []
        robot_set = set(self._source_instances)
        self._robot_body_indices = set()
        for instance in self._source_instances:
            new_instance = self.plant.AddModelInstance(
                plant.GetModelInstanceName(instance)
            )
            for body_index in plant.GetBodyIndices(instance):
                body = plant.get_body(body_index)
                new_body = self.plant.AddRigidBody(body.name(), new_instance)
                self._bodies[body_index] = new_body
                self._robot_body_indices.add(body_index)
                self._copy_geometry(plant, inspector, body, new_body)
        # Every joint that moves a robot body, whichever instance owns it
        # (a directive's add_weld may live in another instance).
        for k in range(plant.num_joints()):
            joint = plant.get_joint(JointIndex(k))
            if joint.child_body().index() in self._bodies:
                self._copy_joint(joint, robot_set)
        self.plant.Finalize()
        self._permutation = self._position_permutation()

    # ---------------------------------------------------------------- build
    def _copy_geometry(self, plant, inspector, body, new_body):
        frame_id = plant.GetBodyFrameIdOrThrow(body.index())
        for geometry_id in inspector.GetGeometries(frame_id, Role.kPerception):
            try:
                shape = inflate_shape(
                    inspector.GetShape(geometry_id),
                    self.padding,
                    self.facet_tolerance or MESH_TOLERANCE,
                )
            except (ConfigError, UnsupportedMeshError, RuntimeError) as e:
                raise ConfigError(
                    f"self-filter: body {body.name()!r} perception geometry "
                    f"{inspector.GetName(geometry_id)!r}: {e}"
                ) from e
            X_BG = inspector.GetPoseInFrame(geometry_id)
            if (
                self._sensor_on_body is not None
                and self._sensor_on_body[0].index() == body.index()
                and shape_contains(
                    shape, X_BG.inverse() @ np.asarray(self._sensor_on_body[1])
                )
            ):
                self.excluded_geometries.append(inspector.GetName(geometry_id))
                continue
            name = inspector.GetName(geometry_id).replace("::", "_")
            if (
                self._render_bodies is not None
                and int(body.index()) not in self._render_bodies
            ):
                self.unrendered_geometries.append(
                    (body.index(), shape, X_BG, name)
                )
                continue
            shape = render_polytope(
                shape, self.facet_tolerance, name, contain=self.padding > 0
            )
            new_id = self.plant.RegisterVisualGeometry(
                new_body, X_BG, shape, name, np.array([0.8, 0.8, 0.8, 1.0])
            )
            self.source_shapes[new_id] = inspector.GetShape(geometry_id)

    def _private_frame(self, frame):
        """The private copy of a source frame on a robot body, or the
        private world frame carrying the pose of a frame fixed to the world.
        """
        src = self.source_plant
        if frame.index() in self._frames:
            return self._frames[frame.index()]
        body = frame.body()
        if body.index() in self._bodies:
            new_body = self._bodies[body.index()]
            if frame.index() == body.body_frame().index():
                result = new_body.body_frame()
            else:
                result = self.plant.AddFrame(
                    FixedOffsetFrame(
                        frame.name(),
                        new_body.body_frame(),
                        frame.GetFixedPoseInBodyFrame(),
                        new_body.model_instance(),
                    )
                )
        else:
            X_WF = self._world_fixed_pose(frame)
            if X_WF.IsExactlyIdentity():
                result = self.plant.world_frame()
            else:
                result = self.plant.AddFrame(
                    FixedOffsetFrame(
                        f"{src.GetModelInstanceName(frame.model_instance())}_"
                        f"{frame.name()}",
                        self.plant.world_frame(),
                        X_WF,
                    )
                )
        self._frames[frame.index()] = result
        return result

    def _world_fixed_pose(self, frame):
        """X_WF of a source frame on a body welded to the world; ConfigError
        for a frame on a body that moves but is not part of the robot."""
        src = self.source_plant
        body = frame.body()
        welded = {b.index() for b in src.GetBodiesWeldedTo(src.world_body())}
        if body.index() not in welded:
            raise ConfigError(
                f"self-filter: frame {frame.name()!r} is on body "
                f"{body.name()!r} of model instance "
                f"{src.GetModelInstanceName(body.model_instance())!r}, which "
                f"moves but is not in robot_model_instances; add its "
                f"instance to the robot"
            )
        return frame.CalcPoseInWorld(self._source_context)

    def _copy_joint(self, joint, robot_set):
        fp = self._private_frame(joint.frame_on_parent())
        fc = self._private_frame(joint.frame_on_child())
        name = joint.name()
        if isinstance(joint, RevoluteJoint):
            new = RevoluteJoint(name, fp, fc, joint.revolute_axis())
        elif isinstance(joint, PrismaticJoint):
            new = PrismaticJoint(name, fp, fc, joint.translation_axis())
        elif isinstance(joint, WeldJoint):
            new = WeldJoint(name, fp, fc, joint.X_FM())
        elif isinstance(joint, PlanarJoint):
            new = PlanarJoint(name, fp, fc)
        elif isinstance(joint, QuaternionFloatingJoint):
            new = QuaternionFloatingJoint(name, fp, fc)
        elif isinstance(joint, RpyFloatingJoint):
            new = RpyFloatingJoint(name, fp, fc)
        elif isinstance(joint, BallRpyJoint):
            new = BallRpyJoint(name, fp, fc)
        else:
            raise ConfigError(
                f"self-filter: joint {name!r} of type {joint.type_name()} "
                f"is not supported"
            )
        if (
            joint.num_positions() > 0
            and joint.model_instance() not in robot_set
        ):
            raise ConfigError(
                f"self-filter: joint {name!r} moves robot body "
                f"{joint.child_body().name()!r} but belongs to model "
                "instance "
                f"{self.source_plant.GetModelInstanceName(joint.model_instance())!r}"
                f", which is not in robot_model_instances"
            )
        new_joint = self.plant.AddJoint(new)
        self._joint_pairs.append((joint, new_joint))

    def _position_permutation(self):
        """P (n_private × n_robot) with q_private = P q_robot."""
        src = self.source_plant
        tags = np.arange(src.num_positions(), dtype=float)
        robot_order = np.concatenate(
            [
                src.GetPositionsFromArray(i, tags)
                for i in self._source_instances
            ]
        ).astype(int)
        where = {int(k): n for n, k in enumerate(robot_order)}
        self.num_robot_positions = len(robot_order)
        P = np.zeros((self.plant.num_positions(), self.num_robot_positions))
        for joint, new_joint in self._joint_pairs:
            for k in range(joint.num_positions()):
                P[
                    new_joint.position_start() + k,
                    where[joint.position_start() + k],
                ] = 1.0
        if not np.all(P.sum(axis=1) == 1.0):
            raise ConfigError(
                "self-filter: could not map every private "
                "position to a robot position"
            )
        return P

    # --------------------------------------------------------------- wiring
    def AddTo(self, builder, name_prefix):
        """Adds the private scene to ``builder``; sets ``positions_input``
        and ``query_output``."""
        sg = builder.AddSystem(self.scene_graph)
        sg.set_name(f"{name_prefix}_robot_scene_graph")
        ensure_renderer(sg, self.renderer_name)
        permute = builder.AddSystem(MatrixGain(self._permutation))
        permute.set_name(f"{name_prefix}_robot_positions_permutation")
        to_pose = builder.AddSystem(
            MultibodyPositionToGeometryPose(self.plant)
        )
        to_pose.set_name(f"{name_prefix}_robot_positions_to_poses")
        builder.Connect(permute.get_output_port(), to_pose.get_input_port())
        builder.Connect(
            to_pose.get_output_port(),
            sg.get_source_pose_port(self.plant.get_source_id()),
        )
        self.positions_input = permute.get_input_port()
        self.query_output = sg.get_query_output_port()

    def camera_mount(self, frame, X_FS):
        """(FrameId in the private SceneGraph, X_PS) for a sensor fixed at
        X_FS to the source-plant frame ``frame``."""
        body = frame.body()
        X_BS = frame.GetFixedPoseInBodyFrame() @ X_FS
        if body.index() in self._bodies:
            new_body = self._bodies[body.index()]
            return self.plant.GetBodyFrameIdOrThrow(new_body.index()), X_BS
        X_WB = self._world_fixed_pose(body.body_frame())
        world_id = self.scene_graph.model_inspector().world_frame_id()
        return world_id, X_WB @ X_BS

    def private_body_frame_id(self, source_body_index):
        """FrameId in the private SceneGraph of the copy of a robot body."""
        return self.plant.GetBodyFrameIdOrThrow(
            self._bodies[source_body_index].index()
        )

    def robot_body_indices(self):
        """Source-plant BodyIndex values of the robot's bodies."""
        return set(self._robot_body_indices)

    def robot_positions_from_full(self, q_full):
        """The robot position vector from a full source-plant position
        vector (for tests and offline use)."""
        return np.concatenate(
            [
                self.source_plant.GetPositionsFromArray(i, q_full)
                for i in self._source_instances
            ]
        )
