"""Figure 6/7-style snapshot of the close-range monitor (matplotlib).

Builds the ``close_range_monitor`` scenario, simulates a few camera frames
around ``--time`` and draws, in the world frame: the reachability grid
(small points coloured by minimum time), occupied (red) and occluded
(orange) leaves, the robot and the person (surface samples of their
collision geometry, grey / blue) and the shortest robot–obstacle segment.

  python -m closerange.analysis.close_range_figure --time 3.5 \
      --out docs/images/close_range_monitor.png
"""

import argparse

import numpy as np


def main(argv=None):
    parser = argparse.ArgumentParser()
    parser.add_argument("--time", type=float, default=3.5)
    parser.add_argument("--out", default="docs/images/close_range_monitor.png")
    args = parser.parse_args(argv)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from pydrake.systems.analysis import Simulator

    from closerange.diagrams.runner import make_meshcat
    from closerange.diagrams.scenario import load_scenario
    from closerange.systems.common.surface_sampling import sample_body_surfaces
    from closerange.systems.mapping.obstacle_octree import OCCLUDED, OCCUPIED

    module, scenario = load_scenario("close_range_monitor")
    scenario.export_bt = "none"
    built = module.build(scenario, make_meshcat())
    systems = {s.get_name(): s for s in built.diagram.GetSystems()}
    simulator = Simulator(built.diagram)
    root = simulator.get_mutable_context()
    root.SetTime(args.time - 0.3)
    simulator.Initialize()
    simulator.AdvanceTo(args.time)
    fuser = systems["octree_fuser"]
    tree = fuser.GetOutputPort("octree").Eval(fuser.GetMyContextFromRoot(root))
    grid = (
        systems["reachability_hold"]
        .get_output_port()
        .Eval(systems["reachability_hold"].GetMyContextFromRoot(root))
    )
    distance = systems["obstacle_distance"]
    d_ctx = distance.GetMyContextFromRoot(root)
    segment = distance.GetOutputPort("closest_points_W").Eval(d_ctx)
    d_min = distance.GetOutputPort("min_distance").Eval(d_ctx)[0]

    plant = built.keep_alive[0]
    to_pose = systems["to_geometry_pose"]
    q = to_pose.get_input_port().Eval(to_pose.GetMyContextFromRoot(root))
    plant_context = plant.CreateDefaultContext()
    plant.SetPositions(plant_context, q)
    inspector = systems["scene_graph"].model_inspector()

    def surface_W(instance_name, spacing=0.04):
        instance = plant.GetModelInstanceByName(instance_name)
        pts = []
        for body in sample_body_surfaces(
            plant, inspector, [instance], spacing
        ):
            X = plant.EvalBodyPoseInWorld(
                plant_context, plant.get_body(body.body_index)
            )
            if len(body.p_BQ):
                pts.append(X.multiply(body.p_BQ.T).T)
        return np.concatenate(pts)

    fig = plt.figure(figsize=(11, 8))
    ax = fig.add_subplot(projection="3d")
    cells, times = grid.reachable_cells()
    ax.scatter(
        *cells.T,
        s=1.5,
        c=times,
        cmap="viridis_r",
        alpha=0.12,
        depthshade=False,
    )
    robot = surface_W(scenario.robot_instance)
    human = surface_W(scenario.human_instance)
    ax.scatter(*robot.T, s=1, c="0.35", alpha=0.5, depthshade=False)
    ax.scatter(*human.T, s=1, c="tab:blue", alpha=0.4, depthshade=False)
    h = tree.grid.leaf_size
    for label, colour in ((OCCLUDED, "orange"), (OCCUPIED, "red")):
        c = tree.centres_W(label)
        ax.scatter(
            *c.T,
            s=(h * 190) ** 2 / 4,
            marker="s",
            c=colour,
            alpha=0.55 if label == OCCLUDED else 0.8,
            edgecolors="none",
            depthshade=True,
        )
    if np.all(np.isfinite(segment)):
        p = segment.reshape(2, 3)
        ax.plot(*p.T, color="k", lw=3)
    ax.set_xlim(-1.4, 2.4)
    ax.set_ylim(-1.9, 1.9)
    ax.set_zlim(0, 2.2)
    ax.set_box_aspect((3.8, 3.8, 2.2))
    ax.view_init(elev=32, azim=-128)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title(
        f"close_range_monitor at t = {args.time:.2f} s: reachability grid "
        f"(dots), occupied (red) / occluded (orange) leaves of "
        f"{h:.2f} m,\nrobot (grey), person (blue), shortest robot–obstacle "
        f"segment (black, {d_min:.3f} m)",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(
        f"wrote {args.out}: {tree.n_occupied} occupied, {tree.n_occluded} "
        f"occluded, min distance {d_min:.3f} m"
    )


if __name__ == "__main__":
    main()
