"""Evidence for the robot self-filter: accuracy against Drake's
label image, as a function of padding and of the measured state's latency.

Scene: the OmniRob + LWR with its two mast Kinects (640 × 480, noise on),
floor, table, and the human with its right palm touching an arm link (a new
contact point in every configuration). For each of N random collision-free
arm configurations, each padding and each latency L, the filter is fed the
positions the robot had L seconds earlier (the arm moving at half its
maximum joint speeds in a random direction, the platform at 0.3 m/s), and
its classes are compared with the label image: a valid pixel is truly robot
iff its label is a body of ``omnirob_lwr``.

    python -m closerange.analysis.selffilter_evidence [--configs 20] [--quick]

(from the repository root: the scenes are the tests' fixtures) prints the
table and writes the figures docs/images/self_filter_errors_vs_latency.png
and docs/images/self_filter_example_classes.png;
``python -m closerange.analysis.evidence selffilter_accuracy`` also writes
the table into docs/perception.md.
"""

import argparse
import time
from pathlib import Path

import numpy as np

from closerange.systems.perception.self_filter import SelfFilterConfig
from tests.fixtures.self_filter_scenes import (
    OMNIROB as ROBOT,
)
from tests.fixtures.self_filter_scenes import (
    ROBOT_DIRECTIVES,
    SCENE_DIRECTIVES,
    FilterHarness,
    directives_from_yaml,
    omnirob_cameras,
    touching_configurations,
)

ROOT = Path(__file__).resolve().parents[1]
IMAGES = ROOT / "docs" / "images"


def joint_velocity(plant, rng):
    """Robot velocity [rad/s, m/s]: arm joints at half their maximum speed,
    random signs; platform 0.3 m/s in a random direction, yaw 0.3 rad/s."""
    robot = plant.GetModelInstanceByName(ROBOT)
    tags = np.arange(plant.num_positions(), dtype=float)
    order = list(plant.GetPositionsFromArray(robot, tags).astype(int))
    v = np.zeros(len(order))
    for j in plant.GetJointIndices(robot):
        joint = plant.get_joint(j)
        if joint.num_positions() != 1:
            continue
        k = order.index(joint.position_start())
        sign = rng.choice([-1.0, 1.0])
        if joint.name().startswith("lwr_joint"):
            v[k] = 0.5 * joint.velocity_upper_limits()[0] * sign
    heading = rng.uniform(0, 2 * np.pi)
    for name, value in (
        ("omnirob_x", 0.3 * np.cos(heading)),
        ("omnirob_y", 0.3 * np.sin(heading)),
        ("omnirob_yaw", 0.3 * rng.choice([-1.0, 1.0])),
    ):
        v[order.index(plant.GetJointByName(name, robot).position_start())] = (
            value
        )
    return v


def run(
    n_configs=20,
    paddings=(0.0, 0.01, 0.02, 0.03, 0.05),
    latencies_ms=(0, 10, 33, 67, 100, 200),
    seed=3,
    width=640,
    height=480,
    verbose=True,
):
    directives = directives_from_yaml(
        ROBOT_DIRECTIVES[ROBOT]
    ) + directives_from_yaml(SCENE_DIRECTIVES)
    cams = omnirob_cameras(width, height, noise=True, seed=seed)
    harnesses = {
        p: FilterHarness(
            directives,
            [ROBOT],
            cams,
            SelfFilterConfig(robot_model_instances=[ROBOT], padding=p),
        )
        for p in paddings
    }
    truth = harnesses[paddings[0]]
    rng = np.random.default_rng(seed)
    t0 = time.time()
    configs = touching_configurations(truth, n_configs, rng)
    if verbose:
        print(
            f"{len(configs)} touching configurations in "
            f"{time.time() - t0:.1f} s"
        )
    hand_label = int(
        truth.plant.GetBodyByName(
            "hand_r", truth.plant.GetModelInstanceByName("human")
        ).index()
    )
    # stats[p][L] = [valid, robot_as_obstacle, obstacle_as_robot,
    #                hand_pixels, hand_swallowed, robot_pixels]
    stats = {
        p: {L: np.zeros(6, np.int64) for L in latencies_ms} for p in paddings
    }
    example = None
    for c, (q, q_human, link) in enumerate(configs):
        v = joint_velocity(truth.plant, rng)
        truth.set_positions({ROBOT: q, "human": q_human})
        frames = []
        for k in range(len(cams)):
            depth, labels = truth.measure(k, time=c / 30.0, seed=seed)
            frames.append((depth, labels))
        for p, h in harnesses.items():
            for L in latencies_ms:
                q_measured = q - v * (L * 1e-3)
                for k, (depth, labels) in enumerate(frames):
                    classes, _ = h.classify(k, depth, q_measured)
                    valid = np.isfinite(depth)
                    is_robot = np.isin(labels, truth.robot_labels)
                    hand = labels == hand_label
                    stats[p][L] += [
                        np.count_nonzero(valid),
                        np.count_nonzero(valid & is_robot & (classes == 2)),
                        np.count_nonzero(valid & ~is_robot & (classes == 1)),
                        np.count_nonzero(valid & hand),
                        np.count_nonzero(valid & hand & (classes == 1)),
                        np.count_nonzero(valid & is_robot),
                    ]
                    if (
                        example is None
                        and p == 0.02
                        and L == 0
                        and np.count_nonzero(valid & hand) > 200
                    ):
                        example = (
                            depth,
                            labels,
                            classes,
                            is_robot,
                            hand,
                            cams[k].name,
                            link,
                        )
        if verbose:
            s = stats[0.02 if 0.02 in paddings else paddings[0]][0]
            print(
                f"config {c + 1}/{len(configs)} ({link}): accuracy so far "
                f"{1 - (s[1] + s[2]) / s[0]:.4%}  [{time.time() - t0:.0f}"
                f" s]"
            )
    return stats, configs, example


def table(stats, n_configs):
    paddings = sorted(stats)
    latencies = sorted(next(iter(stats.values())))
    lines = [
        f"Scene: OmniRob + LWR, two mast Kinects 640 × 480 with noise, "
        f"{n_configs} random arm configurations, each with the human's palm "
        f"touching an arm link; default tolerance τ(z) = 0.01 m + 0.0072 z². "
        f"Latency L: the filter gets the positions of L earlier (arm at half "
        f"its maximum joint speeds, platform 0.3 m/s, 0.3 rad/s). Percentages "
        f"of valid pixels (robot→obst.: robot pixels left as obstacle; "
        f"obst.→robot: obstacle pixels swallowed as robot; hand: share of the "
        f"hand's pixels swallowed).",
        "",
        "| padding [m] | latency [ms] | correct | robot→obst. | obst.→robot "
        "| hand swallowed |",
        "|---|---|---|---|---|---|",
    ]
    for p in paddings:
        for L in latencies:
            s = stats[p][L]
            valid = max(s[0], 1)
            lines.append(
                f"| {p:.2f} | {L} | {1 - (s[1] + s[2]) / valid:.3%} | "
                f"{s[1] / valid:.3%} | {s[2] / valid:.3%} | "
                f"{s[4] / max(s[3], 1):.1%} |"
            )
    s = stats[paddings[0]][latencies[0]]
    lines += [
        "",
        f"Valid pixels per padding/latency cell: {s[0]} "
        f"(robot {s[5]}, hand {s[3]}).",
    ]
    return "\n".join(lines)


def figures(stats, example):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    IMAGES.mkdir(parents=True, exist_ok=True)
    paddings = sorted(stats)
    latencies = sorted(next(iter(stats.values())))
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), sharex=True)
    for p in paddings:
        s = np.array([stats[p][L] for L in latencies], float)
        axes[0].plot(
            latencies,
            100 * s[:, 1] / s[:, 0],
            "o-",
            label=f"padding {p * 100:.0f} cm",
        )
        axes[1].plot(latencies, 100 * s[:, 2] / s[:, 0], "o-")
    axes[0].set_title("robot pixels left as obstacle")
    axes[1].set_title("obstacle pixels swallowed as robot")
    for ax in axes:
        ax.set_xlabel("latency of the measured joint state [ms]")
        ax.set_ylabel("% of valid pixels")
        ax.grid(alpha=0.3)
    axes[0].legend()
    fig.tight_layout()
    fig.savefig(IMAGES / "self_filter_errors_vs_latency.png", dpi=110)
    plt.close(fig)
    if example is None:
        return
    depth, labels, classes, is_robot, hand, cam, link = example
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    axes[0].imshow(np.where(np.isfinite(depth), depth, np.nan), cmap="viridis")
    axes[0].set_title(f"{cam}: measured depth (NaN white)")
    truth_img = np.where(np.isfinite(depth), np.where(is_robot, 1, 2), 0)
    truth_img[hand & np.isfinite(depth)] = 3
    cmap = matplotlib.colors.ListedColormap(
        ["white", "tab:blue", "tab:red", "gold"]
    )
    axes[1].imshow(truth_img, cmap=cmap, vmin=0, vmax=3)
    axes[1].set_title(f"label truth (blue robot, gold hand on {link})")
    axes[2].imshow(classes, cmap=cmap, vmin=0, vmax=3)
    axes[2].set_title("filter: robot (blue) / obstacle (red) / invalid")
    for ax in axes:
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(IMAGES / "self_filter_example_classes.png", dpi=100)
    plt.close(fig)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--configs", type=int, default=20)
    parser.add_argument(
        "--quick",
        action="store_true",
        help="3 configurations, 2 paddings, 3 latencies",
    )
    args = parser.parse_args()
    if args.quick:
        stats, configs, example = run(
            3, paddings=(0.0, 0.02), latencies_ms=(0, 33, 100)
        )
    else:
        stats, configs, example = run(args.configs)
    print(table(stats, len(configs)))
    if not args.quick:
        figures(stats, example)


def evidence(context, configs=20):
    """Evidence producer of block ``selffilter_accuracy``
    (docs/perception.md); writes the two figures."""
    stats, chosen, example = run(configs)
    figures(stats, example)
    return (
        f"From `python -m closerange.analysis.selffilter_evidence --configs "
        f"{configs}`:\n\n" + table(stats, len(chosen))
    )


if __name__ == "__main__":
    main()
