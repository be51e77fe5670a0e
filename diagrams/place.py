"""``closerange place SCENARIO --mounts MOUNTS.yaml --out DIR``: where to
mount the depth sensors so that the close range is watched (issue 21).

For a close-range monitor scenario (``diagram: close_range_monitor`` or a
scenario built on it): samples candidate sensor poses from the mount
regions of MOUNTS.yaml (:class:`~closerange.systems.placement.mounts.
PlacementConfig`), evaluates which leaves of C(t) each candidate observes
in every *frame* (an instant of the task motion, the robot and the person
posed by their keyframes, C(t) from the reachability grid the monitor
uses; of the scenario as given, or of each of ``random_scenes`` samples of
its ``randomize:`` section), and picks the sensors greedily, then refines
their poses. The frames are evaluated by worker processes (``--backend
local``, the default, or ``ray``; validate's backends), the refinement in
this process. Writes to DIR:

* ``placed.yaml``: a scenario overlay (``base:`` the scenario, with its
  ``cameras``, ``lasers`` and ``octree.sensors`` replaced) that
  ``closerange run`` accepts;
* ``coverage_vs_sensor_count.csv`` / ``.png``: the mean and worst share of
  C(t) observed by >= 1 and >= 2 sensors after each pick, and the
  scenario's own sensors for comparison;
* ``replay.html``: a Meshcat replay of the first scene's frames with the
  chosen mounts: C(t) observed by >= 2 sensors (green), by one (yellow),
  unobserved (red).
"""

import csv
import dataclasses
import functools
import os
import re
from pathlib import Path

import numpy as np
import yaml
from pydrake.common.schema import Transform
from pydrake.geometry import Rgba
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import DiagramBuilder
from tqdm import tqdm

from closerange.diagrams.keyframes import keyframe_trajectory
from closerange.diagrams.scene import add_meshcat_visualizers, load_directives
from closerange.systems.common.config import ConfigError, load_config
from closerange.systems.common.meshcat_tools import TimedMeshcatObject
from closerange.systems.mapping.octree_meshcat import surface_mesh
from closerange.systems.perception.depth_camera import (
    DepthCameraConfig,
    ensure_renderer,
)
from closerange.systems.perception.laser_scanner import LaserScannerConfig
from closerange.systems.placement._leaf_times import min_time_in_leaves
from closerange.systems.placement.coverage import (
    CoverageConfig,
    CoverageEvaluator,
)
from closerange.systems.placement.greedy import (
    Objective,
    greedy_select,
    objective_value,
    shares,
)
from closerange.systems.placement.mounts import (
    PlacementConfig,
    sample_candidates,
)
from closerange.systems.placement.refine import refine
from closerange.systems.reachability.reachability_grid import RobotSweepModel


class PlacementScene:
    """The scenario's scene posed at instants of its task motion: the
    evaluator, and per instant the close range on the leaves. With
    ``meshcat``, the scene's illustration geometry is drawn there on
    ``diagram.ForcedPublish``."""

    def __init__(
        self, scenario, obstacle_shadow, camera_model="kinect", meshcat=None
    ):
        for f in ("octree", "robot_base_frame", "reachability", "cameras"):
            if not hasattr(scenario, f):
                raise ConfigError(
                    f"scenario diagram {scenario.diagram!r} has no {f!r}: "
                    "closerange place takes a close_range_monitor scenario"
                )
        self.scenario = scenario
        builder = DiagramBuilder()
        plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
        load_directives(plant, scenario.directives)
        plant.Finalize()
        renderers = {
            s.renderer_name for s in scenario.cameras + scenario.lasers
        }
        for name in renderers | {DepthCameraConfig().renderer_name}:
            ensure_renderer(scene_graph, name)
        if meshcat is not None:
            add_meshcat_visualizers(builder, scene_graph, meshcat)
        self.diagram = builder.Build()
        self.plant, self.scene_graph = plant, scene_graph
        self.context = self.diagram.CreateDefaultContext()
        self.plant_context = plant.GetMyMutableContextFromRoot(self.context)
        robot = plant.GetModelInstanceByName(scenario.robot_instance)
        self._motions = [
            (robot, keyframe_trajectory(plant, robot, scenario.robot_motion))
        ]
        if plant.HasModelInstanceNamed(scenario.human_instance):
            human = plant.GetModelInstanceByName(scenario.human_instance)
            self._motions.append(
                (
                    human,
                    keyframe_trajectory(plant, human, scenario.human_motion),
                )
            )
        reach = dataclasses.replace(
            scenario.reachability,
            time_horizon=scenario.reachability.time_horizon
            + scenario.reachability_period,
        )
        self._time_levels = reach.time_levels
        self._sweep = RobotSweepModel(plant, scene_graph, [robot], reach)
        self.evaluator = CoverageEvaluator(
            plant,
            scene_graph,
            [robot],
            scenario.robot_base_frame,
            CoverageConfig(
                obstacle_shadow=obstacle_shadow,
                camera_model=camera_model,
                octree=scenario.octree,
            ),
        )

    def set_instant(self, t):
        """Poses the robot and the person at time t of their motion."""
        self.context.SetTime(t)
        for instance, trajectory in self._motions:
            self.plant.SetPositions(
                self.plant_context, instance, trajectory.value(t)[:, 0]
            )

    def frame_at(self, t):
        """Poses the scene at time t; returns (C(t) on the leaves (n,)
        bool, each leaf's reach-time weight (n,), see reach_weights)."""
        self.set_instant(t)
        grid = self._sweep.compute(self.plant_context, time=t)
        C = self.evaluator.close_range_leaves(grid, self.plant_context)
        return C, self.reach_weights(grid)

    def reach_weights(self, grid):
        """(n_leaves,) 1 - t/T per leaf of C(t) (t: the soonest minimum
        time of the reachability cells meeting the leaf, T the grid's
        horizon), at least 1/time_levels; 0 outside C(t)."""
        g = self.evaluator.grid
        X_BW = self.evaluator.X_WB(self.plant_context).inverse()
        centres_W, times = grid.reachable_cells()
        leaf_time = np.full(g.n_leaves, np.inf)
        min_time_in_leaves(
            np.ascontiguousarray(centres_W, float).reshape(-1, 3),
            np.ascontiguousarray(times, float).reshape(-1),
            0.5 * float(grid.resolution),
            X_BW.rotation().matrix(),
            X_BW.translation(),
            g.lattice,
            leaf_time,
        )
        weight = np.zeros(g.n_leaves)
        inside = np.isfinite(leaf_time)
        weight[inside] = np.clip(
            1.0 - leaf_time[inside] / grid.time_horizon,
            1.0 / self._time_levels,
            1.0,
        )
        return weight

    def pose_at(self, t):
        """Poses the scene at time t; returns C(t) on the leaves."""
        return self.frame_at(t)[0]

    def observed(self, sensors):
        """(n_sensors, n_leaves) bool at the current pose."""
        query = self.scene_graph.get_query_output_port().Eval(
            self.scene_graph.GetMyContextFromRoot(self.context)
        )
        return self.evaluator.observed_sets(query, self.plant_context, sensors)


@dataclasses.dataclass(frozen=True)
class SceneSpec:
    """One scene of the search, as a worker rebuilds it (picklable):
    the scenario file, the ``randomize:`` sample (None: as given) and the
    coverage settings."""

    scenario_path: str
    sample: int | None
    obstacle_shadow: str
    camera_model: str

    def build(self, meshcat=None):
        from closerange.diagrams.scenario import load_scenario

        _, scenario = load_scenario(self.scenario_path, seed=self.sample)
        return PlacementScene(
            scenario, self.obstacle_shadow, self.camera_model, meshcat
        )


def frame_record(scene, candidates, t, job):
    """One frame: C(t), the reach-time weights and the observed leaves of
    every candidate and then of the scene's own sensors, bit-packed (a
    plain dict: it crosses process boundaries)."""
    C, weight = scene.frame_at(t)
    sensors = [c.sensor for c in candidates] + list(
        scene.scenario.cameras + scene.scenario.lasers
    )
    observed = scene.observed(sensors)
    return {
        "seed": int(job),
        "status": "ok",
        "pid": os.getpid(),
        "C": np.packbits(C),
        "weight": weight.astype(np.float32),
        "observed": np.packbits(observed, axis=1),
    }


@functools.lru_cache(maxsize=1)
def _worker_scene(spec):
    # A worker keeps its last scene: jobs come scene by scene.
    return spec.build()


@functools.lru_cache(maxsize=1)
def _worker_candidates(mounts_yaml):
    return sample_candidates(load_config(PlacementConfig, data=mounts_yaml))


def frame_task(spec, mounts_yaml, t, job):
    """A worker's task (validate's backends): one frame → a record; an
    error is the record's ``error`` (the search then stops: no frame is
    left out silently)."""
    from closerange.diagrams.validate import _one_line

    try:
        return frame_record(
            _worker_scene(spec), _worker_candidates(mounts_yaml), t, job
        )
    except Exception as error:  # reported by the parent, which stops
        return {"seed": int(job), "status": "error", "error": _one_line(error)}


def make_backend(name, workers, address=None):
    """validate's LocalBackend / RayBackend running :func:`frame_task`; a
    worker is never replaced mid-search (a placement scene holds no
    simulator, and rebuilding it costs seconds)."""
    from closerange.diagrams import validate

    if not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"workers = {workers!r}: must be an integer >= 1")
    if name == "local":
        return validate.LocalBackend(
            workers, task=frame_task, samples_per_worker=10**9
        )
    if name == "ray":
        return validate.RayBackend(
            workers, address=address, task=frame_task, samples_per_worker=10**9
        )
    raise ConfigError(f"backend = {name!r}: expected 'local' or 'ray'")


def _transform_yaml(transform):
    X = transform.GetDeterministicValue()
    rpy = np.degrees(X.rotation().ToRollPitchYaw().vector())
    return {
        "translation": [round(float(v), 6) for v in X.translation()],
        "rotation": _Rpy([round(float(v), 4) for v in rpy]),
    }


class _Rpy:
    def __init__(self, deg):
        self.deg = deg


class _Dumper(yaml.SafeDumper):
    pass


_Dumper.add_representer(
    _Rpy,
    lambda dumper, r: dumper.represent_mapping(
        "!Rpy", {"deg": r.deg}, flow_style=True
    ),
)


def _config_yaml(config, always=()):
    """The fields of a dataclass config that differ from its defaults (and
    those in ``always``), YAML-ready."""
    default = type(config)()
    out = {}
    for field in dataclasses.fields(config):
        value = getattr(config, field.name)
        if isinstance(value, Transform):
            if field.name in always or not _same_transform(
                value, getattr(default, field.name)
            ):
                out[field.name] = _transform_yaml(value)
        elif field.name in always or value != getattr(default, field.name):
            out[field.name] = (
                dataclasses.asdict(value)
                if dataclasses.is_dataclass(value)
                else value
            )
    return out


def _same_transform(a, b):
    return a.GetDeterministicValue().IsExactlyEqualTo(
        b.GetDeterministicValue()
    )


def _sensor_yaml(sensor):
    """The fields of a camera/laser config that differ from its defaults
    (name, parent_frame and X_PS always)."""
    return _config_yaml(sensor, always=("name", "parent_frame", "X_PS"))


def _fault_overlay(scenario, sensors):
    """The ``faults`` (and the ``randomize:`` fields drawing their
    targets) of the scenario with every fault on one of its own sensors
    moved to a placed sensor of the same kind (the k-th camera's to the
    k-th placed camera, cycling; to the first placed sensor when none is
    of that kind): the scenario's fault injection, on the new sensors."""
    faults = list(getattr(scenario, "faults", None) or [])
    own = {"camera": [s.name for s in scenario.cameras]}
    own["laser"] = [s.name for s in scenario.lasers]
    placed = {
        "camera": [
            s.name for s in sensors if isinstance(s, DepthCameraConfig)
        ],
        "laser": [
            s.name for s in sensors if isinstance(s, LaserScannerConfig)
        ],
    }
    moved = {}
    for kind, names in own.items():
        for k, name in enumerate(names):
            pool = placed[kind] or [s.name for s in sensors]
            moved[name] = pool[k % len(pool)]
    out = {}
    if faults:
        out["faults"] = [
            _config_yaml(
                dataclasses.replace(f, target=moved.get(f.target, f.target)),
                always=("target", "kind"),
            )
            for f in faults
        ]
    randomize = getattr(scenario, "randomize", None)
    fields = {}
    for path, distribution in (randomize.fields if randomize else {}).items():
        if re.fullmatch(r"faults\[\d+\]\.target", path) and (
            distribution.choice
        ):
            names = [moved.get(n, n) for n in distribution.choice]
            fields[path] = {"choice": list(dict.fromkeys(names))}
    if fields:
        out["randomize"] = {"fields": fields}
    return out


def overlay(scenario_path, sensors, scenario=None):
    """The scenario overlay (a dict) with ``sensors`` as its only ones
    (and the faults of ``scenario``, if given, on them)."""
    cams = [s for s in sensors if isinstance(s, DepthCameraConfig)]
    lasers = [s for s in sensors if isinstance(s, LaserScannerConfig)]
    out = {
        "base": str(Path(scenario_path).resolve()),
        "description": "sensor mounts chosen by closerange place",
        "cameras": [_sensor_yaml(s) for s in cams],
        "lasers": [_sensor_yaml(s) for s in lasers],
        "octree": {
            "sensors": [{"name": s.name, "kind": "camera"} for s in cams]
            + [{"name": s.name, "kind": "laser"} for s in lasers]
        },
    }
    if scenario is not None:
        out.update(_fault_overlay(scenario, sensors))
    return out


def _frames(config, scenario_path, scenario):
    """The search's scenes (SceneSpec) and frames [(scene index, t)]."""
    if config.random_scenes and scenario.randomize.is_empty():
        raise ConfigError(
            f"random_scenes = {config.random_scenes}: scenario "
            f"{str(scenario_path)!r} has no randomize: section"
        )
    samples = list(range(config.random_scenes)) or [None]
    specs = [
        SceneSpec(
            str(scenario_path),
            sample,
            config.obstacle_shadow,
            config.camera_model,
        )
        for sample in samples
    ]
    times = np.linspace(0.0, scenario.duration, config.instants)
    frames = [(k, float(t)) for k in range(len(specs)) for t in times]
    return specs, frames


def evaluate_frames(
    specs, frames, mounts_yaml, candidates, scenes, backend, bar=None
):
    """The frames' records in frame order: in this process (``backend``
    None, scenes built into the ``scenes`` dict) or on a backend's
    workers. Raises RuntimeError naming the first frame that failed."""
    records = [None] * len(frames)

    def keep(record):
        j = record["seed"]
        if record.get("status") != "ok":
            k, t = frames[j]
            raise RuntimeError(
                f"placement frame {j} (scene {specs[k].sample}, t = {t:g} "
                f"s) failed: {record.get('error')}"
            )
        records[j] = record
        if bar is not None:
            bar.update(1)
        return []  # no retries: a failure stops the search

    if backend is None:
        for j, (k, t) in enumerate(frames):
            if k not in scenes:
                scenes[k] = specs[k].build()
            keep(frame_record(scenes[k], candidates, t, j))
    else:
        jobs = [
            (j, (specs[k], mounts_yaml, t, j))
            for j, (k, t) in enumerate(frames)
        ]
        backend.run(jobs, keep)
    return records


def place(
    scenario_name,
    mounts_path,
    out_dir,
    progress=True,
    backend=None,
    replay=True,
):
    """Runs the search; returns a dict of the results (see the module).
    ``backend``: None (every frame in this process) or a backend of
    :func:`make_backend`."""
    from closerange.diagrams.scenario import (
        load_scenario,
        resolve_scenario_path,
    )

    scenario_path = resolve_scenario_path(scenario_name).resolve()
    _, scenario = load_scenario(str(scenario_path))
    if not Path(mounts_path).is_file():
        raise ConfigError(f"mounts file {str(mounts_path)!r}: no such file")
    mounts_yaml = Path(mounts_path).read_text()
    config = load_config(PlacementConfig, data=mounts_yaml)
    objective = Objective(config.objective, config.redundancy)
    candidates = sample_candidates(config)
    specs, frames = _frames(config, scenario_path, scenario)
    scenes = {}  # this process's scenes (refinement, replay)
    bar = None
    if progress:
        bar = tqdm(total=len(frames), desc="place", unit="frame")
    records = evaluate_frames(
        specs, frames, mounts_yaml, candidates, scenes, backend, bar
    )
    if bar is not None:
        bar.close()
    n_leaves = len(records[0]["weight"])
    C = np.stack(
        [np.unpackbits(r["C"], count=n_leaves).astype(bool) for r in records]
    )
    weight = np.stack([r["weight"] for r in records]).astype(float)
    W = C if config.weighting == "uniform" else weight
    sets = np.stack(
        [
            np.unpackbits(r["observed"], axis=1, count=n_leaves).astype(bool)
            for r in records
        ],
        axis=1,
    )  # (candidates + the scene's own sensors, frames, leaves)
    observed, seed_observed = sets[: len(candidates)], sets[len(candidates) :]
    seed_sensors = list(scenario.cameras) + list(scenario.lasers)
    counts = {}
    for slot in config.sensors:
        counts[slot.kind] = counts.get(slot.kind, 0) + slot.count
    picks = greedy_select(
        observed, W, [c.kind for c in candidates], counts, objective
    )
    chosen = [candidates[m].sensor for m, _, _ in picks]
    refined = None
    if config.refine_evals > 0:
        regions = {r.name: r for r in config.mounts}

        def observed_fn(sensor):
            out = np.empty((len(frames), n_leaves), bool)
            for j, (k, t) in enumerate(frames):
                if k not in scenes:
                    scenes[k] = specs[k].build()
                scenes[k].set_instant(t)
                out[j] = scenes[k].observed([sensor])[0]
            if bar is not None:
                bar.update(1)
            return out

        if progress:
            bar = tqdm(desc="refine", unit="pose")
        chosen, chosen_sets = refine(
            chosen,
            [candidates[m].params for m, _, _ in picks],
            [regions[candidates[m].mount] for m, _, _ in picks],
            observed[[m for m, _, _ in picks]],
            W,
            observed_fn,
            objective,
            config.refine_evals,
        )
        if bar is not None:
            bar.close()
        refined = (
            shares(chosen_sets.any(0), W),
            shares(chosen_sets.sum(0) >= 2, W),
        )
    chosen = [
        dataclasses.replace(s, name=f"placed_{k}_{s.name}")
        for k, s in enumerate(chosen)
    ]
    seed_once = shares(seed_observed.any(0), W)
    seed_twice = shares(seed_observed.sum(0) >= 2, W)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    overlay_path = out_dir / "placed.yaml"
    with open(overlay_path, "w") as f:
        f.write(f"# closerange place {scenario_name} --mounts {mounts_path}\n")
        yaml.dump(
            overlay(scenario_path, chosen, scenario),
            f,
            Dumper=_Dumper,
            sort_keys=False,
            default_flow_style=None,
        )

    def row(n, name, kind, once, twice):
        return {
            "n_sensors": n,
            "sensor": name,
            "kind": kind,
            "mean_coverage": float(objective_value(once, "mean")),
            "worst_coverage": float(objective_value(once, "worst")),
            "mean_coverage_2": float(objective_value(twice, "mean")),
            "objective": float(
                objective_value(
                    once if objective.redundancy == 1 else twice,
                    objective.aggregate,
                )
            ),
        }

    rows = [
        row(
            len(seed_sensors),
            "seed: " + " ".join(s.name for s in seed_sensors),
            "",
            seed_once,
            seed_twice,
        )
    ]
    for k, ((m, once, twice), sensor) in enumerate(zip(picks, chosen)):
        rows.append(row(k + 1, sensor.name, candidates[m].kind, once, twice))
    if refined is not None:
        rows.append(
            row(
                len(chosen),
                "refined: " + " ".join(s.name for s in chosen),
                "",
                *refined,
            )
        )
    csv_path = out_dir / "coverage_vs_sensor_count.csv"
    with open(csv_path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        for r in rows:
            writer.writerow(
                {
                    k: f"{v:.4f}" if isinstance(v, float) else v
                    for k, v in r.items()
                }
            )
    png_path = _plot_curve(rows, out_dir / "coverage_vs_sensor_count.png")
    result = {
        "overlay": overlay_path,
        "csv": csv_path,
        "png": png_path,
        "rows": rows,
        "times": np.array(sorted({t for _, t in frames})),
        "frames": frames,
        "chosen": chosen,
        "config": config,
    }
    if replay:
        result["replay"] = write_replay(
            specs[0],
            [t for k, t in frames if k == 0],
            chosen,
            out_dir / "replay.html",
        )
    return result


_REPLAY_LAYERS = (
    ("observed_twice", Rgba(0.1, 0.75, 0.2, 0.55)),
    ("observed_once", Rgba(0.95, 0.8, 0.1, 0.55)),
    ("unobserved", Rgba(0.9, 0.1, 0.1, 0.75)),
)


def write_replay(spec, times, sensors, path, meshcat=None):
    """A Meshcat replay (StaticHtml, offline) of scene ``spec`` at
    ``times`` with ``sensors``: per frame the leaves of C(t) observed by
    >= 2 sensors (green), by one (yellow) and by none (red), each shown
    from its time t on (see :func:`replay_layers`). Returns the path."""
    if meshcat is None:
        from closerange.diagrams.runner import make_meshcat

        meshcat = make_meshcat(live=False)
    scene = spec.build(meshcat)
    layers = {
        name: TimedMeshcatObject(meshcat, f"placement/{name}")
        for name, _ in _REPLAY_LAYERS
    }
    g = scene.evaluator.grid
    meshcat.StartRecording()
    for t in times:
        masks = replay_layers(scene, t, sensors)  # poses the scene at t
        scene.diagram.ForcedPublish(scene.context)
        X_WB = scene.evaluator.X_WB(scene.plant_context)
        for (name, rgba), mask in zip(_REPLAY_LAYERS, masks):
            child = layers[name].begin_frame(float(t))
            if mask.any():
                v, f = surface_mesh(
                    mask.reshape(g.shape), g.lo_B, g.leaf_size, X_WB
                )
                meshcat.SetTriangleMesh(child, v.T, f.T, rgba)
    meshcat.StopRecording()
    meshcat.PublishRecording()
    Path(path).write_text(meshcat.StaticHtml())
    return Path(path)


def replay_layers(scene, t, sensors):
    """(observed by >= 2, by exactly 1, unobserved) leaves of C(t) with
    ``sensors`` at time t: three disjoint (n_leaves,) bool masks whose
    union is C(t)."""
    C = scene.pose_at(t)
    count = scene.observed(sensors).sum(axis=0)
    return C & (count >= 2), C & (count == 1), C & (count == 0)


def _plot_curve(rows, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    seed = rows[0]
    placed = [r for r in rows[1:] if not r["sensor"].startswith("refined")]
    refined = [r for r in rows[1:] if r["sensor"].startswith("refined")]
    n = [r["n_sensors"] for r in placed]
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(n, [r["mean_coverage"] for r in placed], "o-", label=">= 1, mean")
    ax.plot(
        n, [r["worst_coverage"] for r in placed], "s--", label=">= 1, worst"
    )
    ax.plot(
        n, [r["mean_coverage_2"] for r in placed], "^-", label=">= 2, mean"
    )
    ax.plot(
        [seed["n_sensors"]],
        [seed["mean_coverage"]],
        "k*",
        markersize=12,
        label="scenario's sensors, mean",
    )
    for r in refined:
        ax.plot(
            [r["n_sensors"]],
            [r["mean_coverage"]],
            "rD",
            markersize=8,
            label="refined, mean",
        )
    ax.set_xlabel("sensors placed (greedy order)")
    ax.set_ylabel("share of C(t) observed")
    ax.set_ylim(0, 1)
    ax.set_xticks(range(1, max(n + [seed["n_sensors"]]) + 1))
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize="small")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def main(args):
    """Entry point from closerange.diagrams.cli (``args.scenario``,
    ``args.mounts``, ``args.out``, ``args.quiet``, ``args.backend``,
    ``args.workers``, ``args.address``, ``args.no_replay``)."""
    out_dir = args.out or str(Path("out") / "place" / Path(args.scenario).stem)
    workers = args.workers or os.cpu_count() or 1
    backend = make_backend(args.backend, workers, args.address)
    result = place(
        args.scenario,
        args.mounts,
        out_dir,
        progress=not args.quiet,
        backend=backend,
        replay=not args.no_replay,
    )
    seed, last = result["rows"][0], result["rows"][-1]
    print(
        f"scenario's sensors ({seed['n_sensors']}): mean coverage "
        f"{seed['mean_coverage']:.3f}; placed ({last['n_sensors']}): "
        f"{last['mean_coverage']:.3f} (>= 2 sensors: "
        f"{last['mean_coverage_2']:.3f})"
    )
    for key in ("overlay", "csv", "png", "replay"):
        if key in result:
            print(f"  {result[key]}")
    return 0
