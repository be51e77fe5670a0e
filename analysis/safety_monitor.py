"""Safety evidence for the obstacle octree: randomized scenes.

Each scene: the OmniRob + LWR at a random arm configuration and platform
yaw, the person at a random pose beside it (random arm), 2–4 props at random
places, inside a closed room. The demo's sensor set-up (two mast Kinects,
two corner lasers) measures it with Drake's renderer; ground truth of which
body each pixel sees comes from Drake's label image, so the self-filter here
is perfect and what is tested is the octree alone. C(t) is the real
reachability grid of the robot state.

* Noise off: every reachable leaf (in C(t)) holding a visible obstacle
  point must be in O(t): zero misses.
* Noise on (Kinect σ(z) = 0.0012 + 0.0019 (z − 0.4)², laser σ = 1 cm): the
  miss rate, and for each missed leaf the distance to the nearest leaf of
  O(t).
* False alarms: the share of O(t) that holds no obstacle (no true obstacle
  point and no obstacle geometry within the leaf's half diagonal of its
  centre) and is not hidden from every sensor (some sensor sees its centre
  free: the true range on the ray through the centre goes beyond it).

  python -m closerange.analysis.safety_monitor [--scenes 50]

prints the table; ``python -m closerange.analysis.evidence safety_study``
writes it into docs/close_range_monitor.md.
"""

import argparse
import dataclasses
import math

import numpy as np
from pydrake.geometry import (
    ColorRenderCamera,
    MakeRenderEngineVtk,
    RenderEngineVtkParams,
)
from pydrake.multibody.parsing import (
    ModelDirectives,
    Parser,
    ProcessModelDirectives,
)
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import DiagramBuilder
from scipy.spatial import cKDTree

from closerange.systems.common.model_paths import (
    add_closerange_models,
    model_url,
)
from closerange.systems.mapping.obstacle_octree import (
    OCCUPIED,
    ObstacleOctreeConfig,
    ObstacleOctreeFuser,
    OctreeSensorConfig,
)
from closerange.systems.perception.classified_rays import (
    INVALID,
    OBSTACLE,
    ROBOT,
    ClassifiedRays,
)
from closerange.systems.perception.depth_camera import (
    DepthCameraConfig,
    pixel_ray_directions,
    resolve_frame,
)
from closerange.systems.perception.laser_scanner import (
    LaserScannerConfig,
    PlanarScanRenderer,
)
from closerange.systems.reachability.reachability_grid import (
    ReachabilityGridConfig,
    RobotSweepModel,
)

RENDERER = "safety_vtk"
PROPS = ("crate", "column", "table", "box")
ROOM = [
    ((2.75, 1.5), 90),
    ((2.75, -1.5), 90),
    ((-2.6, 1.5), 90),
    ((-2.6, -1.5), 90),
    ((1.2, 2.45), 0),
    ((-1.8, 2.45), 0),
    ((1.2, -2.45), 0),
    ((-1.8, -2.45), 0),
]


@dataclasses.dataclass
class StudyConfig:
    width: int = 640
    height: int = 480
    leaf_size: float = 0.09
    floor_clearance: float = 0.06
    kinect_noise: bool = False
    laser_sigma: float = 0.0


def _directives(rng):
    text = [
        "directives:",
        f"- add_model: {{name: floor, file: {model_url('props/floor.sdf')}}}",
        "- add_weld: {parent: world, child: floor::floor}",
        f"- add_model: {{name: omnirob_lwr, file: "
        f"{model_url('omnirob_lwr/omnirob_lwr.sdf')}}}",
        "- add_weld: {parent: world, child: omnirob_lwr::omnirob_origin}",
        f"- add_model: {{name: human, file: {model_url('human/human.sdf')}}}",
        "- add_weld: {parent: world, child: human::human_origin}",
    ]
    for k, ((x, y), yaw) in enumerate(ROOM):
        text.append(
            f"- add_model: {{name: wall_{k}, file: "
            f"{model_url('props/wall.sdf')}}}"
        )
        text.append(
            f"- add_weld: {{parent: world, child: wall_{k}::wall, "
            f"X_PC: {{translation: [{x}, {y}, 0], rotation: !Rpy "
            f"{{deg: [0, 0, {yaw}]}}}}}}"
        )
    props = rng.choice(PROPS, size=rng.integers(2, 5), replace=False)
    props = sorted(props, key=lambda n: n != "table")  # table before box
    placed = []
    for name in props:
        for _ in range(50):
            r, a = rng.uniform(1.0, 1.9), rng.uniform(-np.pi, np.pi)
            x, y = r * math.cos(a) + 0.2, r * math.sin(a)
            if all(math.hypot(x - px, y - py) > 0.9 for px, py in placed):
                break
        placed.append((x, y))
        z = 0.0
        if name == "box" and "table" in props:
            x, y = placed[0]
            z = 0.75
        text.append(
            f"- add_model: {{name: {name}, file: "
            f"{model_url(f'props/{name}.sdf')}}}"
        )
        text.append(
            f"- add_weld: {{parent: world, child: {name}::{name}, "
            f"X_PC: {{translation: [{x:.3f}, {y:.3f}, {z}], "
            f"rotation: !Rpy {{deg: [0, 0, "
            f"{rng.uniform(0, 90):.1f}]}}}}}}"
        )
    return "\n".join(text), list(props)


def build_scene(rng):
    from pydrake.common.yaml import yaml_load_typed

    text, props = _directives(rng)
    directives = yaml_load_typed(schema=ModelDirectives, data=text)
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    scene_graph.AddRenderer(
        RENDERER, MakeRenderEngineVtk(RenderEngineVtkParams())
    )
    parser = Parser(plant)
    add_closerange_models(parser)
    ProcessModelDirectives(directives, plant, parser)
    plant.Finalize()
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    pc = plant.GetMyMutableContextFromRoot(context)
    robot = plant.GetModelInstanceByName("omnirob_lwr")
    human = plant.GetModelInstanceByName("human")
    # Random robot state: platform yaw and a small offset, LWR within 60 %
    # of its limits.
    for j in plant.GetJointIndices(robot):
        joint = plant.get_joint(j)
        if joint.num_positions() != 1:
            continue
        name = joint.name()
        if name.startswith("lwr_joint"):
            lim = 0.6 * min(joint.position_upper_limits()[0], 2.5)
            joint.set_angle(pc, rng.uniform(-lim, lim))
    plant.GetJointByName("omnirob_yaw", robot).set_angle(
        pc, rng.uniform(-0.4, 0.4)
    )
    # The person beside the robot, facing it, arm random.
    r, a = rng.uniform(0.75, 1.4), rng.uniform(-np.pi, np.pi)
    hx, hy = r * math.cos(a) + 0.1, r * math.sin(a)
    plant.GetJointByName("human_x", human).set_translation(pc, hx)
    plant.GetJointByName("human_y", human).set_translation(pc, hy)
    plant.GetJointByName("human_yaw", human).set_angle(
        pc, math.atan2(-hy, -hx) + rng.uniform(-0.4, 0.4)
    )
    for name, lo, hi in (
        ("shoulder_r_pitch", 0.0, 1.6),
        ("elbow_r", 0, 1.2),
        ("shoulder_l_pitch", 0.0, 1.0),
        ("waist_pitch", 0.0, 0.4),
    ):
        plant.GetJointByName(name, human).set_angle(pc, rng.uniform(lo, hi))
    return diagram, plant, scene_graph, context, robot, props


def robot_labels(plant, robot):
    return {int(b) for b in plant.GetBodyIndices(robot)}


def floor_and_walls(plant):
    out = set()
    for i in range(plant.num_model_instances()):
        from pydrake.multibody.tree import ModelInstanceIndex

        inst = ModelInstanceIndex(i)
        name = plant.GetModelInstanceName(inst)
        if name == "floor" or name.startswith("wall_"):
            out |= {int(b) for b in plant.GetBodyIndices(inst)}
    return out


def measure(plant, scene_graph, context, robot, study, rng):
    """Ground-truth and noisy ClassifiedRays + poses for the 4 sensors.
    Returns dict name → (rays_true, rays_noisy, X_WS, truth dict)."""
    sg_context = scene_graph.GetMyContextFromRoot(context)
    query = scene_graph.get_query_output_port().Eval(sg_context)
    robot_set = robot_labels(plant, robot)
    background = floor_and_walls(plant)
    out = {}
    for side in ("left", "right"):
        cfg = DepthCameraConfig(
            name=f"kinect_{side}",
            width=study.width,
            height=study.height,
            parent_frame=f"omnirob_lwr::camera_{side}_mount",
            renderer_name=RENDERER,
        )
        frame = resolve_frame(plant, cfg.parent_frame)
        fid = plant.GetBodyFrameIdOrThrow(frame.body().index())
        X_BC = frame.GetFixedPoseInBodyFrame()
        cam = cfg.depth_render_camera()
        z = (
            query.RenderDepthImage(cam, fid, X_BC)
            .data[:, :, 0]
            .astype(float)
            .reshape(-1)
        )
        labels = (
            query.RenderLabelImage(ColorRenderCamera(cam.core()), fid, X_BC)
            .data[:, :, 0]
            .reshape(-1)
        )
        d = pixel_ray_directions(cfg.camera_info()).reshape(-1, 3)
        norm = np.linalg.norm(d, axis=1)
        is_robot = np.isin(labels, list(robot_set))
        is_obstacle_truth = ~is_robot & ~np.isin(labels, list(background))
        z_noisy = z.copy()
        if study.kinect_noise:
            sigma = 0.0012 + 0.0019 * (z - 0.4) ** 2
            z_noisy = z + sigma * rng.standard_normal(len(z))
        rays = []
        for zz in (z, z_noisy):
            valid = (
                np.isfinite(zz) & (zz >= cfg.min_range) & (zz <= cfg.max_range)
            )
            classes = np.where(is_robot, ROBOT, OBSTACLE).astype(np.uint8)
            classes[~valid] = INVALID
            ranges = np.where(valid, zz * norm, np.nan)
            rays.append(
                ClassifiedRays(
                    d / norm[:, None],
                    ranges,
                    classes,
                    cfg.min_range,
                    cfg.max_range,
                    0.0,
                    cfg.name,
                    (cfg.height, cfg.width),
                )
            )
        X_WS = plant.CalcRelativeTransform(
            plant.GetMyContextFromRoot(context), plant.world_frame(), frame
        )
        out[cfg.name] = (
            rays[0],
            rays[1],
            X_WS,
            dict(
                obstacle=is_obstacle_truth,
                kind="camera",
                camera_info=cfg.camera_info(),
                z=z,
            ),
        )
    for corner in ("front", "rear"):
        cfg = LaserScannerConfig(
            name=f"laser_{corner}",
            max_range=10.0,
            parent_frame=f"omnirob_lwr::laser_{corner}_mount",
            renderer_name=RENDERER,
            noise_enabled=False,
        )
        frame = resolve_frame(plant, cfg.parent_frame)
        fid = plant.GetBodyFrameIdOrThrow(frame.body().index())
        r = PlanarScanRenderer(cfg).render_ranges(
            query, fid, frame.GetFixedPoseInBodyFrame()
        )
        d = cfg.beam_directions_S()
        r_noisy = r + study.laser_sigma * rng.standard_normal(len(r))
        rays = []
        for rr in (r, r_noisy):
            valid = (
                np.isfinite(rr) & (rr >= cfg.min_range) & (rr <= cfg.max_range)
            )
            classes = np.where(valid, OBSTACLE, INVALID).astype(np.uint8)
            rays.append(
                ClassifiedRays(
                    d,
                    np.where(valid, rr, np.nan),
                    classes,
                    cfg.min_range,
                    cfg.max_range,
                    0.0,
                    cfg.name,
                    (1, len(d)),
                )
            )
        X_WS = plant.CalcRelativeTransform(
            plant.GetMyContextFromRoot(context), plant.world_frame(), frame
        )
        out[cfg.name] = (
            rays[0],
            rays[1],
            X_WS,
            dict(obstacle=np.ones(len(d), bool), kind="laser", r=r),
        )
    return out, query


def fuse(fuser, sensors, X_WB, grid, which):
    context = fuser.CreateDefaultContext()
    fuser.GetInputPort("X_WB").FixValue(context, X_WB)
    fuser.GetInputPort("close_range").FixValue(context, grid)
    for name, data in sensors.items():
        fuser.rays_input_port(name).FixValue(context, data[which])
        fuser.X_WS_input_port(name).FixValue(context, data[2])
    return fuser.compute(context)


def true_obstacle_leaves(fuser, sensors, X_WB, tree):
    """Flat indices of reachable leaves holding a true visible obstacle
    point (above the floor clearance), and the count dropped by it."""
    X_BW = X_WB.inverse()
    pts = []
    for name, (rays, _, X_WS, truth) in sensors.items():
        ok = (rays.classes == OBSTACLE) & truth["obstacle"]
        p_S = rays.directions_S[ok] * rays.ranges[ok, None]
        pts.append(X_BW.multiply(X_WS.multiply(p_S.T)).T)
    p_B = np.concatenate(pts)
    cfg = fuser.config
    low = p_B[:, 2] < cfg.floor_z + cfg.floor_clearance
    flat = fuser.grid.flat_index_B(p_B[~low])
    flat = np.unique(flat[flat >= 0])
    flat = flat[tree.in_close_range[flat]]
    low_flat = fuser.grid.flat_index_B(p_B[low])
    low_flat = np.unique(low_flat[low_flat >= 0])
    return flat, int(np.count_nonzero(tree.in_close_range[low_flat]))


def seen_free_by_some_sensor(centres_W, sensors, h):
    """For each point: some sensor's true ray through it reaches beyond it
    (by more than h/2) — the point is observed free by that sensor."""
    free = np.zeros(len(centres_W), bool)
    for name, (rays, _, X_WS, truth) in sensors.items():
        p_S = X_WS.inverse().multiply(centres_W.T).T
        dist = np.linalg.norm(p_S, axis=1)
        if truth["kind"] == "camera":
            info = truth["camera_info"]
            zc = p_S[:, 2]
            with np.errstate(divide="ignore", invalid="ignore"):
                u = np.round(
                    info.focal_x() * p_S[:, 0] / zc + info.center_x()
                ).astype(int)
                v = np.round(
                    info.focal_y() * p_S[:, 1] / zc + info.center_y()
                ).astype(int)
            inside = (
                (zc > 0)
                & (u >= 0)
                & (u < info.width())
                & (v >= 0)
                & (v < info.height())
            )
            idx = np.where(inside, v * info.width() + u, 0)
            r_true = np.where(inside, rays.ranges[idx], np.nan)
            ok = inside & (rays.classes[idx] != INVALID)
            ok &= dist >= rays.min_range / max(1e-9, 1.0)
        else:
            inplane = np.abs(p_S[:, 2]) <= h / 2
            ang = np.arctan2(p_S[:, 1], p_S[:, 0])
            a0 = math.radians(-135.0)
            k = np.round((ang - a0) / math.radians(0.5)).astype(int)
            inside = inplane & (k >= 0) & (k < len(rays.ranges))
            idx = np.where(inside, k, 0)
            r_true = np.where(inside, rays.ranges[idx], np.nan)
            ok = inside & (rays.classes[idx] != INVALID)
        free |= ok & (r_true > dist + h / 2)
    return free


def obstacle_geometry_near(query, plant, robot, centres_W, radius):
    """Leaf centres within ``radius`` of non-robot, non-floor geometry."""
    background = floor_and_walls(plant) | robot_labels(plant, robot)
    inspector = query.inspector()
    near = np.zeros(len(centres_W), bool)
    for k, p in enumerate(centres_W):
        for r in query.ComputeSignedDistanceToPoint(p, radius):
            body = plant.GetBodyFromFrameId(inspector.GetFrameId(r.id_G))
            if int(body.index()) not in background and r.distance <= radius:
                near[k] = True
                break
    return near


def run_study(n_scenes=50, seed=0, study=None, verbose=True):
    study = study or StudyConfig()
    octree_cfg = ObstacleOctreeConfig(
        box_min_B=[-1.4, -1.8, 0.0],
        box_max_B=[2.1, 1.8, 2.3],
        leaf_size=study.leaf_size,
        floor_clearance=study.floor_clearance,
        invalid_rays="unobserved",
        sensors=[
            OctreeSensorConfig("kinect_left", "camera"),
            OctreeSensorConfig("kinect_right", "camera"),
            OctreeSensorConfig("laser_front", "laser"),
            OctreeSensorConfig("laser_rear", "laser"),
        ],
    )
    fuser = ObstacleOctreeFuser(octree_cfg)
    rng = np.random.default_rng(seed)
    rows = []
    for s in range(n_scenes):
        diagram, plant, scene_graph, context, robot, props = build_scene(rng)
        pc = plant.GetMyContextFromRoot(context)
        sweep = RobotSweepModel(
            plant,
            scene_graph,
            [robot],
            ReachabilityGridConfig(boolean_mode=True),
        )
        grid = sweep.compute(pc)
        X_WB = plant.EvalBodyPoseInWorld(
            pc, plant.GetBodyByName("omnirob_base", robot)
        )
        sensors, query = measure(
            plant, scene_graph, context, robot, study, rng
        )
        tree_true = fuse(fuser, sensors, X_WB, grid, 0)
        tree_noisy = fuse(fuser, sensors, X_WB, grid, 1)
        truth, n_low = true_obstacle_leaves(fuser, sensors, X_WB, tree_true)
        in_O_true = tree_true.labels[truth] >= OCCUPIED
        in_O_noisy = tree_noisy.labels[truth] >= OCCUPIED
        missed = truth[~in_O_noisy]
        O_idx = tree_noisy.obstacle_indices()
        miss_dist = np.zeros(0)
        if len(missed) and len(O_idx):
            miss_dist = cKDTree(fuser.grid.centres_B(O_idx)).query(
                fuser.grid.centres_B(missed)
            )[0]
        # False alarms of the noise-free tree.
        O_true = tree_true.obstacle_indices()
        centres_W = X_WB.multiply(fuser.grid.centres_B(O_true).T).T
        h = fuser.grid.leaf_size
        holds_point = np.isin(O_true, truth)
        near_geometry = obstacle_geometry_near(
            query, plant, robot, centres_W[~holds_point], h * math.sqrt(3) / 2
        )
        is_obstacle = holds_point.copy()
        is_obstacle[~holds_point] = near_geometry
        seen_free = seen_free_by_some_sensor(centres_W, sensors, h)
        false_alarm = ~is_obstacle & seen_free
        rows.append(
            dict(
                scene=s,
                props=props,
                truth_leaves=len(truth),
                misses_noise_free=int(np.count_nonzero(~in_O_true)),
                misses_noisy=len(missed),
                miss_distances=miss_dist,
                dropped_by_floor_clearance=n_low,
                O_leaves=len(O_true),
                false_alarms=int(np.count_nonzero(false_alarm)),
                coverage=tree_true.coverage,
            )
        )
        if verbose:
            r = rows[-1]
            print(
                f"scene {s:2d}: {r['truth_leaves']:4d} obstacle leaves in "
                f"C, misses {r['misses_noise_free']} (noise-free) / "
                f"{r['misses_noisy']} (noisy), O(t) {r['O_leaves']}, false "
                f"alarms {r['false_alarms']}, coverage "
                f"{r['coverage']:.2f}",
                flush=True,
            )
    return rows


def summarize(rows):
    truth = sum(r["truth_leaves"] for r in rows)
    d = (
        np.concatenate([r["miss_distances"] for r in rows])
        if rows
        else np.zeros(0)
    )
    O = sum(r["O_leaves"] for r in rows)
    return dict(
        scenes=len(rows),
        obstacle_leaves=truth,
        misses_noise_free=sum(r["misses_noise_free"] for r in rows),
        misses_noisy=sum(r["misses_noisy"] for r in rows),
        miss_rate_noisy=(
            sum(r["misses_noisy"] for r in rows) / truth if truth else 0.0
        ),
        miss_distance_max=float(d.max()) if len(d) else 0.0,
        miss_distance_median=float(np.median(d)) if len(d) else 0.0,
        miss_distance_within_one_leaf=(
            float(np.mean(d <= 0.0901)) if len(d) else 1.0
        ),
        dropped_by_floor_clearance=sum(
            r["dropped_by_floor_clearance"] for r in rows
        ),
        O_leaves=O,
        false_alarm_share=(
            sum(r["false_alarms"] for r in rows) / O if O else 0.0
        ),
        coverage_mean=float(np.mean([r["coverage"] for r in rows])),
    )


def markdown(summary, study, n_scenes):
    """The study's settings and its summary as a Markdown table."""
    lines = [
        f"Randomized scenes: {n_scenes}, cameras {study.width}×"
        f"{study.height}, leaf {study.leaf_size} m, floor clearance "
        f"{study.floor_clearance} m; noisy run: Kinect σ(z) = 0.0012 + "
        f"0.0019 (z − 0.4)² m, laser σ = {study.laser_sigma} m.",
        "",
        "| quantity | value |",
        "|---|---|",
    ]
    lines += [
        f"| {k} | {v:.4g} |" if isinstance(v, float) else f"| {k} | {v} |"
        for k, v in summary.items()
    ]
    return "\n".join(lines)


def _noisy_study(width=640, height=480):
    return StudyConfig(
        width=width, height=height, kinect_noise=True, laser_sigma=0.01
    )


def evidence(context, scenes=50):
    """Evidence producer of block ``safety_study``
    (docs/close_range_monitor.md)."""
    study = _noisy_study()
    rows = run_study(scenes, study=study)
    return markdown(summarize(rows), study, scenes)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--scenes", type=int, default=50)
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    args = parser.parse_args()
    study = _noisy_study(args.width, args.height)
    rows = run_study(args.scenes, study=study)
    print(markdown(summarize(rows), study, args.scenes))


if __name__ == "__main__":
    main()
