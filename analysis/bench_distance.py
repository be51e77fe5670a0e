"""ObstacleDistance timing and accuracy (seed §3.2, minimum distance).

* ``distance*_ms``: ``ObstacleDistance.compute`` on ≥ 20 consecutive fused
  obstacle trees of the ``close_range_monitor`` demo scene (the frames
  ``closerange.analysis.bench_monitor`` times, t = 2.8 s on, the person
  reaching towards the arm; the OmniRob's primitive collision geometry) at
  leaf sizes 0.09 m and 0.05 m, with the robot geometry poses of each
  frame. Wall and process-CPU medians over the frames.
* ``distance_mesh*``: the KUKA iiwa 14 with mesh collision everywhere
  (each link its ``collision/link_N.obj``, measured as Drake's convex hull)
  at 20 random configurations, against a fixed tree of 0.05 m leaves (a
  standing person and a table): the whole ``min_distance`` evaluation in
  the diagram (poses from the plant's new positions, then the query), and
  as the peer, in the same
  process and on the same input, Drake's own
  ``QueryObject.ComputeSignedDistancePairwiseClosestPoints(max_distance =
  1 m)`` with every leaf registered as an anchored box (broad phase +
  FCL narrow phase, all robot–leaf and robot–robot pairs within 1 m:
  ``distance_mesh_drake_ms``). ``distance_mesh_error_mm``: the largest
  per-body difference from the minimum of Drake's narrow-phase signed
  distance over every (link, leaf) pair within 1 m (from that same
  query), over all configurations; ``distance_mesh_qp_error_mm``: the
  largest difference of the minimum distance from the exact distance of
  the closest body's hulls to the reported leaf, solved as a convex QP
  (Drake's MathematicalProgram).

  python -m closerange.analysis.bench_distance [--frames 20]
"""

import argparse
import statistics
import time

import numpy as np

from closerange.analysis.benchutil import print_table

N_FRAMES = 20
LEAF_SIZES = (0.09, 0.05)


def capture(n_frames=N_FRAMES, leaf_sizes=LEAF_SIZES):
    """(ObstacleDistance system, [{leaf size: tree}], [X_WG list]) of
    ``n_frames`` consecutive monitor frames."""
    from pydrake.systems.analysis import Simulator

    from closerange.analysis.bench_monitor import START_TIME, _build
    from closerange.systems.mapping.obstacle_octree import close_range_mask

    scenario, built, fusers = _build(leaf_sizes)
    diagram = built.diagram
    sys_ = {s.get_name(): s for s in diagram.GetSystems()}
    reach = sys_["reachability"]
    fuser_demo = sys_["octree_fuser"]
    distance = sys_["obstacle_distance"]
    names_all = [c.name for c in scenario.cameras] + [
        s.name for s in scenario.lasers
    ]
    simulator = Simulator(diagram)
    root = simulator.get_mutable_context()
    root.SetTime(START_TIME)
    simulator.Initialize()
    period = scenario.octree.update_period
    views = {h: [None] * len(fusers[h].config.sensors) for h in leaf_sizes}
    trees, poses = [], []
    for k in range(n_frames):
        simulator.AdvanceTo(START_TIME + (k + 0.5) * period)
        f_ctx = fuser_demo.GetMyContextFromRoot(root)
        X_WB = fuser_demo.GetInputPort("X_WB").Eval(f_ctx)
        X_BW = X_WB.inverse()
        rays = {
            n: fuser_demo.GetInputPort(f"rays_{n}").Eval(f_ctx)
            for n in names_all
        }
        X_WS = {
            n: fuser_demo.GetInputPort(f"X_WS_{n}").Eval(f_ctx)
            for n in names_all
        }
        r_ctx = reach.GetMyContextFromRoot(root)
        grid = reach.sweep_model.compute(
            reach._plant_context_entry.Eval(r_ctx), time=root.get_time()
        )
        frame_trees = {}
        for h in leaf_sizes:
            fuser = fusers[h]
            names = [s.name for s in fuser.config.sensors]
            flags = np.zeros((len(names), fuser.grid.n_leaves), np.uint8)
            for i, n in enumerate(names):
                flags[i], views[h][i] = fuser.sensor_flags(
                    i, rays[n], X_BW.multiply(X_WS[n]), views[h][i]
                )
            C, missing = close_range_mask(grid, fuser.grid, X_WB)
            frame_trees[h] = fuser.fuse(
                flags,
                np.zeros(len(names), np.int64),
                C,
                missing,
                X_WB,
                root.get_time(),
            )
        d_ctx = distance.GetMyContextFromRoot(root)
        query = distance.GetInputPort("query_object").Eval(d_ctx)
        trees.append(frame_trees)
        poses.append([query.GetPoseInWorld(g) for g in distance._ids])
    return distance, trees, poses


def _interleaved(fns, frames, rounds=2):
    """{name: (wall median, CPU median)} [s], each fn timed once per frame,
    the functions alternating in blocks of frames."""
    samples = {name: ([], []) for name in fns}
    for name, fn in fns.items():  # warm-up (JIT, caches)
        fn(frames[0])
    block = max(1, len(frames) // rounds)
    for r in range(rounds):
        for name, fn in fns.items():
            wall, cpu = samples[name]
            for frame in frames[r * block : (r + 1) * block]:
                w0, c0 = time.perf_counter(), time.process_time()
                fn(frame)
                cpu.append(time.process_time() - c0)
                wall.append(time.perf_counter() - w0)
    return {
        name: (statistics.median(w), statistics.median(c))
        for name, (w, c) in samples.items()
    }


def _person_tree(leaf=0.05):
    """A fixed obstacle tree around the iiwa: a standing person (a
    cylinder, r 0.2 m, 1.8 m tall, 0.65 m from the base) and a table top
    (Drake registers anchored boxes in time quadratic in their number, so
    the occlusion behind the person is left out): (ObstacleOctree, leaf
    centres in W)."""
    from pydrake.math import RigidTransform

    from closerange.systems.mapping.obstacle_octree import (
        OCCUPIED,
        LeafGrid,
        ObstacleOctree,
    )

    grid = LeafGrid([-1.0, -1.0, 0.0], [1.0, 1.0, 1.6], leaf)
    c = grid.centres_B(np.arange(grid.n_leaves))
    person = (np.hypot(c[:, 0] - 0.55, c[:, 1] - 0.35) <= 0.2) & (
        c[:, 2] <= 1.8
    )
    table = (
        (np.abs(c[:, 0] + 0.1) <= 0.3)
        & (np.abs(c[:, 1] + 0.6) <= 0.35)
        & (np.abs(c[:, 2] - 0.72) <= 0.03)
    )
    labels = np.zeros(grid.n_leaves, np.uint8)
    labels[person | table] = OCCUPIED
    n = grid.n_leaves
    tree = ObstacleOctree(
        grid,
        RigidTransform(),
        labels,
        np.ones(n, bool),
        np.ones(n, bool),
        np.zeros((1, n), np.uint8),
        np.zeros(1, int),
        False,
        0.0,
    )
    return tree, grid.centres_B(tree.obstacle_indices())


def _qp_check(distance, d_context, query, grid):
    """|min_distance − the exact distance| [m] between the closest body's
    collision hulls and the leaf holding the reported obstacle point, the
    latter by a convex QP (points as convex combinations of the hull
    vertices, the box as bounds; Drake's MathematicalProgram): an
    independent check of the GJK value."""
    from pydrake.solvers import MathematicalProgram, Solve

    from closerange.systems.common.mesh_geometry import convex_hull

    d = distance.GetOutputPort("min_distance").Eval(d_context)[0]
    if not np.isfinite(d) or d == 0.0:
        return 0.0
    p_W = distance.GetOutputPort("closest_points_W").Eval(d_context)
    body = int(distance.GetOutputPort("closest_body").Eval(d_context)[0])
    # The leaf holding the obstacle witness (on its surface: nudged
    # inwards, away from the robot witness, by a hair; the tree frame is W).
    inward = p_W[3:] - 1e-7 * (p_W[:3] - p_W[3:]) / d
    c = grid.centres_B(grid.flat_index_B(inward[None]))[0]
    leaf = grid.leaf_size
    inspector = query.inspector()
    owner = distance._geometry.owner
    best = np.inf
    for g, k in zip(distance._ids, owner):
        if distance.body_indices[k] != body:
            continue
        vertices, _, _ = convex_hull(inspector.GetShape(g))
        V = query.GetPoseInWorld(g).multiply(vertices.T).T
        prog = MathematicalProgram()
        lam = prog.NewContinuousVariables(len(V), "lambda")
        y = prog.NewContinuousVariables(3, "y")
        prog.AddBoundingBoxConstraint(0.0, 1.0, lam)
        prog.AddLinearEqualityConstraint(np.ones((1, len(V))), [1.0], lam)
        prog.AddBoundingBoxConstraint(c - leaf / 2, c + leaf / 2, y)
        x = V.T @ lam
        prog.AddQuadraticCost((x - y) @ (x - y), is_convex=True)
        best = min(best, np.sqrt(max(Solve(prog).get_optimal_cost(), 0.0)))
    return abs(d - best)


def mesh_robot_distance(n_frames=N_FRAMES):
    """The ``distance_mesh*`` keys (module doc)."""
    import tempfile

    from pydrake.geometry import Box
    from pydrake.math import RigidTransform
    from pydrake.multibody.plant import (
        AddMultibodyPlantSceneGraph,
        CoulombFriction,
    )
    from pydrake.systems.framework import DiagramBuilder

    from closerange.systems.distance.obstacle_distance import (
        ObstacleDistance,
    )
    from tests.fixtures.third_party_robots import (
        drake_models_parser,
        iiwa14_mesh_collision_urdf,
    )

    tree, centres_W = _person_tree()
    leaf = tree.grid.leaf_size
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    with tempfile.TemporaryDirectory() as tmp:
        (iiwa,) = drake_models_parser(plant).AddModels(
            str(iiwa14_mesh_collision_urdf(tmp))
        )
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base"))
    friction = CoulombFriction(0.5, 0.5)
    for j, c in enumerate(centres_W):
        plant.RegisterCollisionGeometry(
            plant.world_body(),
            RigidTransform(c),
            Box(leaf, leaf, leaf),
            f"leaf{j}",
            friction,
        )
    plant.Finalize()
    distance = builder.AddSystem(
        ObstacleDistance(plant, scene_graph.model_inspector(), [iiwa])
    )
    builder.Connect(
        scene_graph.get_query_output_port(),
        distance.GetInputPort("query_object"),
    )
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    d_context = distance.GetMyContextFromRoot(context)
    sg_context = scene_graph.GetMyContextFromRoot(context)
    distance.GetInputPort("octree").FixValue(d_context, tree)
    rng = np.random.default_rng(0)
    lo = plant.GetPositionLowerLimits()
    hi = plant.GetPositionUpperLimits()
    configurations = [rng.uniform(0.8 * lo, 0.8 * hi) for _ in range(n_frames)]
    robot_ids = [
        g
        for b in plant.GetBodyIndices(iiwa)
        for g in plant.GetCollisionGeometriesForBody(plant.get_body(b))
    ]
    robot_set = set(robot_ids)

    def ours(q):
        plant.SetPositions(plant_context, q)
        return distance.GetOutputPort("min_distance").Eval(d_context)[0]

    def drake(q):
        plant.SetPositions(plant_context, q)
        query = scene_graph.get_query_output_port().Eval(sg_context)
        best = np.inf
        for pair in query.ComputeSignedDistancePairwiseClosestPoints(1.0):
            if (pair.id_A in robot_set) != (pair.id_B in robot_set):
                best = min(best, pair.distance)
        return max(best, 0.0)

    # Accuracy: per body, our distance against the minimum of Drake's
    # narrow-phase signed distance over every (link, leaf) pair within
    # 1 m (its broad phase drops only pairs farther than that).
    body_of = {
        g: k
        for k, b in enumerate(plant.GetBodyIndices(iiwa))
        for g in plant.GetCollisionGeometriesForBody(plant.get_body(b))
    }
    error = 0.0
    qp_error = 0.0
    for q in configurations:
        plant.SetPositions(plant_context, q)
        got = distance.GetOutputPort("per_body_distance").Eval(d_context)
        query = scene_graph.get_query_output_port().Eval(sg_context)
        ref = np.full(len(got), np.inf)
        for pair in query.ComputeSignedDistancePairwiseClosestPoints(1.0):
            if (pair.id_A in robot_set) == (pair.id_B in robot_set):
                continue
            k = body_of[pair.id_A if pair.id_A in robot_set else pair.id_B]
            ref[k] = min(ref[k], max(pair.distance, 0.0))
        near = ref < 1.0
        error = max(error, float(np.abs(got[near] - ref[near]).max()))
        qp_error = max(
            qp_error, _qp_check(distance, d_context, query, tree.grid)
        )
    timed = _interleaved({"ours": ours, "drake": drake}, configurations)
    return {
        "distance_mesh_ms": 1e3 * timed["ours"][0],
        "distance_mesh_cpu_ms": 1e3 * timed["ours"][1],
        "distance_mesh_drake_ms": 1e3 * timed["drake"][0],
        "distance_mesh_drake_cpu_ms": 1e3 * timed["drake"][1],
        "distance_mesh_error_mm": 1e3 * error,
        "distance_mesh_qp_error_mm": 1e3 * qp_error,
        "distance_mesh_leaves": float(len(centres_W)),
    }


def run(n_frames=N_FRAMES):
    distance, trees, poses = capture(n_frames)
    results = {}
    rows = []
    for h in LEAF_SIZES:
        suffix = "" if h == 0.09 else "_5cm"
        frames = [(t[h], X) for t, X in zip(trees, poses)]
        timed = _interleaved(
            {"kernel": lambda f: distance.compute(f[0], f[1])}, frames
        )
        n_leaves = statistics.median(
            len(t.obstacle_indices()) for t, _ in frames
        )
        wall, cpu = timed["kernel"]
        results[f"distance{suffix}_ms"] = 1e3 * wall
        results[f"distance{suffix}_cpu_ms"] = 1e3 * cpu
        results[f"obstacle_leaves{suffix}"] = float(n_leaves)
        rows.append(
            (
                f"distance{suffix}_ms ({h} m, {n_leaves:.0f} leaves)",
                1e3 * wall,
                1e3 * cpu,
                "",
                "",
            )
        )
    results["frames"] = float(n_frames)
    mesh = mesh_robot_distance(n_frames)
    results.update(mesh)
    rows.append(
        (
            f"distance_mesh_ms (iiwa mesh, 0.05 m, "
            f"{mesh['distance_mesh_leaves']:.0f} leaves)",
            mesh["distance_mesh_ms"],
            mesh["distance_mesh_cpu_ms"],
            mesh["distance_mesh_drake_ms"],
            mesh["distance_mesh_cpu_ms"] / mesh["distance_mesh_drake_cpu_ms"],
        )
    )
    print_table(
        f"ObstacleDistance on {n_frames} frames [ms]; peer (mesh robot): "
        f"Drake's ComputeSignedDistancePairwiseClosestPoints(1 m) on the "
        f"same scene, ratio = CPU / peer CPU; largest error against "
        f"Drake's per-pair signed distance: "
        f"{mesh['distance_mesh_error_mm']:.2g} mm, against an exact QP: "
        f"{mesh['distance_mesh_qp_error_mm']:.2g} mm",
        rows,
        columns=(
            "metric",
            "wall median",
            "CPU median",
            "peer wall",
            "CPU ratio",
        ),
    )
    return results


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=N_FRAMES)
    run(parser.parse_args().frames)
