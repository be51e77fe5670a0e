"""Figure like the seed's Figure 1 (LWR reachability map, 0.5 s horizon,
colour = minimum time) and Figure 6 left (OmniRob + LWR at 0.09 m):
docs/images/reachability.png.

  python -m closerange.analysis.reachability_figure [--out
  docs/images/reachability.png]
"""

import argparse
from pathlib import Path

import numpy as np

from closerange.systems.reachability.reachability_grid import (
    ReachabilityGridConfig,
    ReachabilityGridSystem,
)
from tests.fixtures.reachability_robots import make_robot

LWR_STATE = np.array([0.0, 0.6, 0.0, -1.2, 0.0, 0.9, 0.0])


def _grid_and_skeleton(robot, q, config):
    system = ReachabilityGridSystem(
        robot.plant, robot.scene_graph, [robot.instance], config
    )
    context = system.CreateDefaultContext()
    system.GetInputPort("positions").FixValue(context, q)
    grid = system.GetOutputPort("reachability_grid").Eval(context)
    plant = robot.plant
    plant_context = plant.CreateDefaultContext()
    plant.SetPositions(plant_context, q)
    names = [f"lwr_link_{i}" for i in range(8)]
    skeleton = np.array(
        [
            plant.EvalBodyPoseInWorld(
                plant_context, plant.GetBodyByName(n)
            ).translation()
            for n in names
        ]
    )
    return grid, skeleton


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", default="docs/images/reachability.png")
    args = parser.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    config = ReachabilityGridConfig()
    lwr = make_robot("lwr")
    grid, skeleton = _grid_and_skeleton(lwr, LWR_STATE, config)
    omnirob = make_robot("omnirob_lwr")
    q = np.zeros(omnirob.plant.num_positions())
    for name, value in zip([f"lwr_joint_{i}" for i in range(1, 8)], LWR_STATE):
        q[omnirob.plant.GetJointByName(name).position_start()] = value
    grid_o, skeleton_o = _grid_and_skeleton(omnirob, q, config)

    fig = plt.figure(figsize=(15, 5.2))
    cmap = "jet"
    # (a) LWR cells, the half y > 0 cut away to show the inside.
    ax = fig.add_subplot(1, 3, 1, projection="3d")
    centres, times = grid.reachable_cells()
    keep = centres[:, 1] <= 0.0
    sc = ax.scatter(
        *centres[keep].T,
        c=times[keep],
        cmap=cmap,
        vmin=0,
        vmax=config.time_horizon,
        marker="s",
        s=9,
        alpha=0.5,
        depthshade=False,
    )
    ax.plot(*skeleton.T, "k-o", lw=3, ms=4)
    ax.set_title("LWR, 0.5 s, 0.09 m (cut at y = 0)")
    for axis in "xyz":
        getattr(ax, f"set_{axis}label")(f"{axis} [m]")
    ax.set_box_aspect((1, 1, 1))
    # (b) LWR slice y = 0: the min-time map.
    ax = fig.add_subplot(1, 3, 2)
    j = int(np.floor(0.0 / grid.resolution)) - grid.lower_index[1]
    lower, upper = grid.bounds
    image = grid.min_time[:, j, :].T
    im = ax.imshow(
        np.where(np.isfinite(image), image, np.nan),
        origin="lower",
        cmap=cmap,
        vmin=0,
        vmax=config.time_horizon,
        extent=(lower[0], upper[0], lower[2], upper[2]),
    )
    ax.plot(skeleton[:, 0], skeleton[:, 2], "k-o", lw=2, ms=3)
    ax.set_title("LWR, slice y = 0: minimum time to reach")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("z [m]")
    fig.colorbar(im, ax=ax, label="minimum time [s]", shrink=0.8)
    # (c) OmniRob + LWR.
    ax = fig.add_subplot(1, 3, 3, projection="3d")
    centres, times = grid_o.reachable_cells()
    keep = centres[:, 1] <= 0.0
    ax.scatter(
        *centres[keep].T,
        c=times[keep],
        cmap=cmap,
        vmin=0,
        vmax=config.time_horizon,
        marker="s",
        s=5,
        alpha=0.4,
        depthshade=False,
    )
    ax.plot(*skeleton_o.T, "k-o", lw=3, ms=4)
    ax.set_title("OmniRob + LWR, 0.5 s, 0.09 m (cut at y = 0)")
    for axis in "xyz":
        getattr(ax, f"set_{axis}label")(f"{axis} [m]")
    ax.set_box_aspect((1, 1, 0.6))
    fig.colorbar(
        sc,
        ax=fig.axes,
        shrink=0.6,
        label="minimum time [s]",
        location="bottom",
        fraction=0.04,
        pad=0.08,
    )
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100, bbox_inches="tight")
    print(
        out,
        f"LWR {grid.num_reachable_cells()} cells "
        f"({grid.reachable_volume():.2f} m^3), OmniRob+LWR "
        f"{grid_o.num_reachable_cells()} cells",
    )


if __name__ == "__main__":
    main()
