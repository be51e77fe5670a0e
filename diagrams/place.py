"""``closerange place SCENARIO --mounts MOUNTS.yaml --out DIR``: where to
mount the depth sensors so that the close range is watched (issue 21).

For a close-range monitor scenario (``diagram: close_range_monitor`` or a
scenario built on it): samples candidate sensor poses from the mount
regions of MOUNTS.yaml (:class:`~closerange.systems.placement.mounts.
PlacementConfig`), evaluates which leaves of C(t) each candidate observes
at a few instants of the scenario's task motion (the robot and the person
posed by their keyframes, C(t) from the reachability grid the monitor
uses), and picks the sensors greedily. Writes to DIR:

* ``placed.yaml``: a scenario overlay (``base:`` the scenario, with its
  ``cameras``, ``lasers`` and ``octree.sensors`` replaced) that
  ``closerange run`` accepts;
* ``coverage_vs_sensor_count.csv`` / ``.png``: the mean and worst share of
  C(t) observed by >= 1 and >= 2 sensors after each pick, and the
  scenario's own sensors for comparison.
"""

import csv
import dataclasses
from pathlib import Path

import numpy as np
import yaml
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import DiagramBuilder
from tqdm import tqdm

from closerange.diagrams.keyframes import keyframe_trajectory
from closerange.diagrams.scene import load_directives
from closerange.systems.common.config import ConfigError, load_config
from closerange.systems.perception.depth_camera import (
    DepthCameraConfig,
    ensure_vtk_renderer,
)
from closerange.systems.perception.laser_scanner import LaserScannerConfig
from closerange.systems.placement.coverage import (
    CoverageConfig,
    CoverageEvaluator,
)
from closerange.systems.placement.greedy import (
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
    evaluator, and per instant the close range on the leaves."""

    def __init__(self, scenario, obstacle_shadow, camera_model="kinect"):
        for f in ("octree", "robot_base_frame", "reachability", "cameras"):
            if not hasattr(scenario, f):
                raise ConfigError(
                    f"scenario diagram {scenario.diagram!r} has no {f!r}: "
                    "closerange place takes a close_range_monitor scenario"
                )
        builder = DiagramBuilder()
        plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
        load_directives(plant, scenario.directives)
        plant.Finalize()
        renderers = {
            s.renderer_name for s in scenario.cameras + scenario.lasers
        }
        for name in renderers | {DepthCameraConfig().renderer_name}:
            ensure_vtk_renderer(scene_graph, name)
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
        for instance, trajectory in self._motions:
            self.plant.SetPositions(
                self.plant_context, instance, trajectory.value(t)[:, 0]
            )

    def pose_at(self, t):
        """Poses the scene at time t; returns C(t) on the leaves."""
        self.set_instant(t)
        grid = self._sweep.compute(self.plant_context, time=t)
        return self.evaluator.close_range_leaves(grid, self.plant_context)

    def observed(self, sensors):
        """(n_sensors, n_leaves) bool at the current pose."""
        query = self.scene_graph.get_query_output_port().Eval(
            self.scene_graph.GetMyContextFromRoot(self.context)
        )
        return self.evaluator.observed_sets(query, self.plant_context, sensors)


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


def _sensor_yaml(sensor):
    """The fields of a camera/laser config that differ from its defaults
    (name, parent_frame and X_PS always)."""
    default = dataclasses.asdict(type(sensor)())
    out = {}
    for key, value in dataclasses.asdict(sensor).items():
        if key in ("name", "parent_frame"):
            out[key] = value
        elif key == "X_PS":
            out[key] = _transform_yaml(sensor.X_PS)
        elif value != default[key]:
            out[key] = value
    return out


def overlay(scenario_path, sensors):
    """The scenario overlay (a dict) with ``sensors`` as its only ones."""
    cams = [s for s in sensors if isinstance(s, DepthCameraConfig)]
    lasers = [s for s in sensors if isinstance(s, LaserScannerConfig)]
    return {
        "base": str(Path(scenario_path).resolve()),
        "description": "sensor mounts chosen by closerange place",
        "cameras": [_sensor_yaml(s) for s in cams],
        "lasers": [_sensor_yaml(s) for s in lasers],
        "octree": {
            "sensors": [{"name": s.name, "kind": "camera"} for s in cams]
            + [{"name": s.name, "kind": "laser"} for s in lasers]
        },
    }


def place(scenario_name, mounts_path, out_dir, progress=True):
    """Runs the search; returns a dict of the results (see the module)."""
    from closerange.diagrams.scenario import (
        load_scenario,
        resolve_scenario_path,
    )

    scenario_path = resolve_scenario_path(scenario_name)
    _, scenario = load_scenario(scenario_name)
    if not Path(mounts_path).is_file():
        raise ConfigError(f"mounts file {str(mounts_path)!r}: no such file")
    config = load_config(PlacementConfig, filename=str(mounts_path))
    candidates = sample_candidates(config)
    scene = PlacementScene(
        scenario, config.obstacle_shadow, config.camera_model
    )
    seed_sensors = list(scenario.cameras) + list(scenario.lasers)
    times = np.linspace(0.0, scenario.duration, config.instants)
    n_leaves = scene.evaluator.grid.n_leaves
    observed = np.zeros((len(candidates), len(times), n_leaves), bool)
    seed_observed = np.zeros((len(seed_sensors), len(times), n_leaves), bool)
    C = np.zeros((len(times), n_leaves), bool)
    total = len(times) * (len(candidates) + len(seed_sensors))
    bar = None
    if progress:
        bar = tqdm(total=total, desc="place", unit="sensor pose")
    for j, t in enumerate(times):
        C[j] = scene.pose_at(t)
        sensors = [c.sensor for c in candidates] + seed_sensors
        # One sensor at a time, for the progress bar (each is one render
        # and one numba trace of its rays).
        for i, sensor in enumerate(sensors):
            sets = scene.observed([sensor])[0]
            if i < len(candidates):
                observed[i, j] = sets
            else:
                seed_observed[i - len(candidates), j] = sets
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    counts = {}
    for slot in config.sensors:
        counts[slot.kind] = counts.get(slot.kind, 0) + slot.count
    picks = greedy_select(
        observed,
        C,
        [c.kind for c in candidates],
        counts,
        config.objective,
    )
    chosen = [candidates[m].sensor for m, _, _ in picks]
    refined = None
    if config.refine_evals > 0:
        regions = {r.name: r for r in config.mounts}

        def observed_fn(sensor):
            sets = np.empty((len(times), n_leaves), bool)
            for j, t in enumerate(times):
                scene.set_instant(t)
                sets[j] = scene.observed([sensor])[0]
            if bar is not None:
                bar.update(1)
            return sets

        if progress:
            bar = tqdm(desc="refine", unit="pose")
        chosen, sets = refine(
            chosen,
            [candidates[m].params for m, _, _ in picks],
            [regions[candidates[m].mount] for m, _, _ in picks],
            observed[[m for m, _, _ in picks]],
            C,
            observed_fn,
            config.objective,
            config.refine_evals,
        )
        if bar is not None:
            bar.close()
        refined = (shares(sets.any(0), C), shares(sets.sum(0) >= 2, C))
    chosen = [
        dataclasses.replace(s, name=f"placed_{k}_{s.name}")
        for k, s in enumerate(chosen)
    ]
    seed_once = shares(seed_observed.any(0), C)
    seed_twice = shares(seed_observed.sum(0) >= 2, C)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    overlay_path = out_dir / "placed.yaml"
    with open(overlay_path, "w") as f:
        f.write(f"# closerange place {scenario_name} --mounts {mounts_path}\n")
        yaml.dump(
            overlay(scenario_path, chosen),
            f,
            Dumper=_Dumper,
            sort_keys=False,
            default_flow_style=None,
        )
    rows = [
        {
            "n_sensors": len(seed_sensors),
            "sensor": "seed: " + " ".join(s.name for s in seed_sensors),
            "kind": "",
            "mean_coverage": objective_value(seed_once, "mean"),
            "worst_coverage": objective_value(seed_once, "worst"),
            "mean_coverage_2": objective_value(seed_twice, "mean"),
        }
    ]
    for k, ((m, once, twice), sensor) in enumerate(zip(picks, chosen)):
        rows.append(
            {
                "n_sensors": k + 1,
                "sensor": sensor.name,
                "kind": candidates[m].kind,
                "mean_coverage": objective_value(once, "mean"),
                "worst_coverage": objective_value(once, "worst"),
                "mean_coverage_2": objective_value(twice, "mean"),
            }
        )
    if refined is not None:
        rows.append(
            {
                "n_sensors": len(chosen),
                "sensor": "refined: " + " ".join(s.name for s in chosen),
                "kind": "",
                "mean_coverage": objective_value(refined[0], "mean"),
                "worst_coverage": objective_value(refined[0], "worst"),
                "mean_coverage_2": objective_value(refined[1], "mean"),
            }
        )
    csv_path = out_dir / "coverage_vs_sensor_count.csv"
    with open(csv_path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        for row in rows:
            writer.writerow(
                {
                    k: f"{v:.4f}" if isinstance(v, float) else v
                    for k, v in row.items()
                }
            )
    png_path = _plot_curve(rows, out_dir / "coverage_vs_sensor_count.png")
    return {
        "overlay": overlay_path,
        "csv": csv_path,
        "png": png_path,
        "rows": rows,
        "times": times,
    }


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
    ``args.mounts``, ``args.out``, ``args.quiet``)."""
    out_dir = args.out or str(Path("out") / "place" / Path(args.scenario).stem)
    result = place(
        args.scenario, args.mounts, out_dir, progress=not args.quiet
    )
    seed, last = result["rows"][0], result["rows"][-1]
    print(
        f"scenario's sensors ({seed['n_sensors']}): mean coverage "
        f"{seed['mean_coverage']:.3f}; placed ({last['n_sensors']}): "
        f"{last['mean_coverage']:.3f} (>= 2 sensors: "
        f"{last['mean_coverage_2']:.3f})"
    )
    for key in ("overlay", "csv", "png"):
        print(f"  {result[key]}")
    return 0
