"""Judges a supervised run (``supervised_cell``'s log) against the ground
truth of the simulation, independently of the supervisor's own numbers:

1. **Separation.** At every sample where the robot's true speed towards
   the person (n · v at the true closest pair, from the logged robot state
   and the plant's kinematics) exceeds the PFL limit of the person's true
   nearest region (v_max = F / sqrt(μ k) of ISO/TS 15066 A.3 with the
   robot's effective mass at that pair, computed here), the true
   separation must be at least S_p − one leaf diagonal. Where the monitor
   reported no obstacle (S_p undefined) the smallest S_p of the run stands
   in: a person nearer than that, approached faster than PFL allows, was
   missed.
2. **Force.** Every true contact force stays below its region's transient
   limit.
3. **Restart.** The robot is never stopped longer than the restart delay
   (plus the monitor's largest latency, two supervisor periods and one log
   period) after the person has left the close range C(t).

  python -m closerange.analysis.supervision_judge LOG.npz SCENARIO
"""

import math
import sys

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import BodyIndex, JacobianWrtVariable

from closerange.diagrams.scene import load_directives

STOP_MODES = ("protective_stop", "fault_stop", "contact_reaction")


def robot_plant(scenario):
    """The scene's plant (no SceneGraph) and the robot instance."""
    plant = MultibodyPlant(0.0)
    load_directives(plant, scenario.directives)
    plant.Finalize()
    return plant, plant.GetModelInstanceByName(scenario.robot_instance)


def true_approach(plant, robot, log, locked_joints=()):
    """(speed towards the person [m/s] (T,), robot effective mass along the
    pair [kg] (T,)) at the true closest pair of each sample."""
    context = plant.CreateDefaultContext()
    nq = plant.num_positions(robot)
    world = plant.world_frame()
    locked = {
        plant.GetJointByName(name, robot).velocity_start()
        for name in locked_joints
    }
    robot_v = plant.GetVelocitiesFromArray(
        robot, np.arange(plant.num_velocities())
    ).astype(int)
    free = np.array([i for i in robot_v if i not in locked], dtype=int)
    n_samples = len(log["t"])
    speed = np.zeros(n_samples)
    mass = np.full(n_samples, np.inf)
    for k in range(n_samples):  # per log sample, offline
        x = log["robot_state"][k]
        pair = log["true_closest_points_W"][k]
        body_index = log["true_robot_body"][k, 0]
        if not (np.all(np.isfinite(pair)) and np.isfinite(body_index)):
            continue
        plant.SetPositions(context, robot, x[:nq])
        plant.SetVelocities(context, robot, x[nq:])
        p_WR, p_WP = pair[:3], pair[3:]
        offset = p_WP - p_WR
        norm = np.linalg.norm(offset)
        if norm < 1e-9:
            continue
        # Penetrating pairs' witness points point the other way.
        n = offset / norm * (1.0 if log["true_separation"][k, 0] >= 0 else -1)
        body = plant.get_body(BodyIndex(int(body_index)))
        p_BR = plant.CalcPointsPositions(
            context, world, p_WR, body.body_frame()
        ).ravel()
        v_WR = (
            plant.EvalBodySpatialVelocityInWorld(context, body)
            .Shift(
                p_WR - plant.EvalBodyPoseInWorld(context, body).translation()
            )
            .translational()
        )
        speed[k] = max(0.0, float(n @ v_WR))
        if free.size:
            J = plant.CalcJacobianTranslationalVelocity(
                context,
                JacobianWrtVariable.kV,
                body.body_frame(),
                p_BR,
                world,
                world,
            )[:, free]
            M = plant.CalcMassMatrix(context)[np.ix_(free, free)]
            inverse = float(n @ J @ np.linalg.solve(M, J.T @ n))
            mass[k] = 1.0 / inverse if inverse > 0 else np.inf
    return speed, mass


def region_speed_limit(regions, region_index, robot_mass):
    """v_max [m/s] = F_transient / sqrt(μ k) per sample."""
    force = np.array([r.transient_force for r in regions])
    k = np.array([r.spring_constant for r in regions])
    m_h = np.array([r.effective_mass for r in regions])
    r = region_index.astype(int)
    inverse_mu = 1.0 / m_h[r] + np.where(
        np.isfinite(robot_mass), 1.0 / robot_mass, 0.0
    )
    return force[r] * np.sqrt(inverse_mu / k[r])


def judge(log, scenario):
    """The three checks of the module docstring on one run. Returns a dict
    of counts (violations, samples checked) and the worst margins."""
    plant, robot = robot_plant(scenario)
    config = scenario.supervisor
    regions = config.body_regions
    t = log["t"]
    speed, mass = true_approach(plant, robot, log, config.locked_joints)
    region = log["true_region"][:, 0]
    known = np.isfinite(region)
    v_max = np.full(len(t), np.inf)
    v_max[known] = region_speed_limit(regions, region[known], mass[known])
    leaf_diagonal = scenario.octree.leaf_size * math.sqrt(3.0)
    s_p = log["s_p"][:, 0]
    finite_s_p = s_p[np.isfinite(s_p)]
    s_p_floor = finite_s_p.min() if finite_s_p.size else 0.0
    s_p_used = np.where(np.isfinite(s_p), s_p, s_p_floor)
    separation = log["true_separation"][:, 0]
    fast = speed > v_max + 1e-9
    margin = separation - (s_p_used - leaf_diagonal)
    separation_violations = fast & (margin < 0)

    force = log["contact_force_true"][:, 0]
    limit = log["contact_force_limit"][:, 0]
    pressing = force > 0
    force_violations = pressing & ~(force <= limit)
    region_max = log["max_region_force"]
    region_limits = log["region_transient_limit"]

    names = [str(n) for n in log["mode_names"]]
    stop_indices = [names.index(m) for m in STOP_MODES]
    stopped = np.isin(log["mode"][:, 0].astype(int), stop_indices)
    in_close_range = log["person_in_close_range"][:, 0] > 0.5
    last_in = np.where(in_close_range, t, -np.inf)
    last_in = np.maximum.accumulate(last_in)
    latency = log["monitor_latency"][:, 0]
    slack = (
        float(np.nanmax(latency[np.isfinite(latency)], initial=0.0))
        + 2 * config.period
        + scenario.log_period
    )
    started = t >= t[np.argmax(log["speed_scale"][:, 0] > 0)]
    stuck = (
        stopped
        & started
        & (t - last_in > config.restart_delay + slack)
        & np.isfinite(last_in)
    )
    return {
        "samples": int(len(t)),
        "samples_faster_than_pfl": int(np.sum(fast)),
        "separation_violations": int(np.sum(separation_violations)),
        "worst_separation_margin_m": float(
            margin[fast].min() if np.any(fast) else math.inf
        ),
        "contact_samples": int(np.sum(pressing)),
        "force_violations": int(np.sum(force_violations))
        + int(np.sum(region_max > region_limits)),
        "peak_force_N": float(force.max(initial=0.0)),
        "peak_force_ratio": float(
            np.max(
                np.where(
                    pressing, force / np.where(limit > 0, limit, 1e-300), 0
                ),
                initial=0.0,
            )
        ),
        "stopped_samples": int(np.sum(stopped & started)),
        "stuck_stops": int(np.sum(stuck)),
        "restart_slack_s": slack,
        "max_true_approach_speed": float(speed.max(initial=0.0)),
    }


def cycle_time_lost(log):
    """[s] the supervised task's path time behind the unsupervised one's at
    the end of the run."""
    progress = float(
        log["cycles"][-1, 0] * log["task_duration"][0]
        + log["path_time"][-1, 0]
    )
    return float(log["unsupervised_progress"][0]) - progress


def main(argv):
    from closerange.diagrams.scenario import load_scenario

    log = dict(np.load(argv[0]))
    _, scenario = load_scenario(argv[1])
    result = judge(log, scenario)
    result["cycle_time_lost_s"] = cycle_time_lost(log)
    for key, value in result.items():
        print(f"{key}: {value}")


if __name__ == "__main__":
    main(sys.argv[1:])
