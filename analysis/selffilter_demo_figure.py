"""The README picture of the self_filter_demo scenario: at one instant, both
Kinects' obstacle points (red) and robot points (blue) in the world frame,
and the left camera's class image.

    python -m closerange.analysis.selffilter_demo_figure [--time 3.8]

(from the repository root: the harness is the tests' fixture).

(A headless-Chromium screenshot of the 13 MB replay did not finish within
minutes on this machine, so the picture is drawn with matplotlib from the
same scenario, sensors and filter.)
"""

import argparse
from pathlib import Path

import numpy as np

from closerange.diagrams.keyframes import keyframe_trajectory
from closerange.diagrams.scenario import load_scenario
from closerange.systems.perception.depth_camera import resolve_frame
from tests.fixtures.self_filter_scenes import FilterHarness

OUT = (
    Path(__file__).resolve().parents[1]
    / "docs"
    / "images"
    / "self_filter_demo.png"
)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--time", type=float, default=4.0)
    parser.add_argument("--out", default=str(OUT))
    args = parser.parse_args(argv)
    _, scenario = load_scenario("self_filter_demo")
    h = FilterHarness(
        scenario.directives,
        [scenario.robot_instance],
        scenario.cameras,
        scenario.self_filter,
    )
    plant = h.plant
    q = {}
    for name, motion in (
        (scenario.robot_instance, scenario.robot_motion),
        (scenario.human_instance, scenario.human_motion),
    ):
        traj = keyframe_trajectory(
            plant, plant.GetModelInstanceByName(name), motion
        )
        q[name] = traj.value(args.time).ravel()
    results = h.evaluate(q, time=args.time, seed=scenario.random_seed)
    context = plant.CreateDefaultContext()
    for name, value in q.items():
        plant.SetPositions(context, plant.GetModelInstanceByName(name), value)
    clouds = {"obstacle": [], "robot": []}
    for k, cam in enumerate(h.cameras):
        f = h.filters[k]
        fc = f.GetMyContextFromRoot(h.context)
        X_WS = (
            resolve_frame(plant, cam.parent_frame).CalcPoseInWorld(context)
            @ cam.X_PS.GetDeterministicValue()
        )
        # classify() left camera k's inputs fixed: re-fix them to read its
        # clouds.
        depth, _ = h.measure(k, args.time, scenario.random_seed)
        h.classify(k, depth, h.robot_positions(q))
        for key, port in (
            ("obstacle", "obstacle_cloud_S"),
            ("robot", "robot_cloud_S"),
        ):
            p_S = f.GetOutputPort(port).Eval(fc).xyzs()
            clouds[key].append((X_WS @ p_S.astype(float)).T)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(12, 5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    rng = np.random.default_rng(0)
    lo, hi = np.array([-0.6, -1.3, 0.0]), np.array([1.8, 0.9, 1.8])
    for key, color, size in (
        ("obstacle", "tab:red", 0.3),
        ("robot", "tab:blue", 0.8),
    ):
        p = np.vstack(clouds[key])
        p = p[np.all((p >= lo) & (p <= hi), axis=1)]
        p = p[rng.permutation(len(p))[:30000]]
        ax.scatter(
            p[:, 0],
            p[:, 1],
            p[:, 2],
            s=size,
            c=color,
            label=f"{key} points",
            depthshade=False,
        )
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(hi - lo)
    ax.view_init(elev=30, azim=200)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.legend(markerscale=20, loc="upper left")
    ax.set_title(f"both Kinects, world frame, t = {args.time} s")
    ax2 = fig.add_subplot(1, 2, 2)
    cmap = matplotlib.colors.ListedColormap(["white", "tab:blue", "tab:red"])
    ax2.imshow(results[0].classes, cmap=cmap, vmin=0, vmax=2)
    ax2.set_title(
        f"{h.cameras[0].name}: robot (blue) / obstacle (red) / invalid (white)"
    )
    ax2.axis("off")
    fig.tight_layout()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=100)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
