"""Seed §3.3 evidence: arm-as-target calibration vs a plate target.

Runs the ``omnirob_calibration`` scenario once (two Kinects mounted off their
nominal mounts, Kinect noise on), then, on the captured clouds of each
camera, re-runs the joint registration from >= 20 random initial errors (up to
5 cm and 5 deg, uniform magnitudes, random directions), and the plate baseline
over several noise seeds. Prints a Markdown table, writes the plot
docs/images/calibration_errors.png (``_at_max``: every start error at its
maximum) and the raw numbers into out/calibration_study.npz.

  python -m closerange.analysis.calibration_study [--trials 20] [--plates 5]

``python -m closerange.analysis.evidence calibration_study`` (and
``calibration_study_at_max``) writes the table into docs/calibration.md.
"""

import argparse
import time
from pathlib import Path

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator

from closerange.diagrams import arm_calibration
from closerange.diagrams.runner import collect_log
from closerange.diagrams.scenario import load_scenario
from closerange.systems.calibration.arm_calibration import (
    CalibrationError,
    register_camera_to_arm,
)

ROOT = Path(__file__).resolve().parents[1]
IMAGE = ROOT / "docs" / "images" / "calibration_errors.png"


def random_initial(
    X_BS_true,
    rng,
    max_translation=0.05,
    max_angle=np.radians(5.0),
    at_max=False,
):
    """X_BS_true with a random error: |translation| uniform in [0, 5 cm],
    angle uniform in [0, 5 deg] (``at_max``: exactly 5 cm and 5 deg), both
    in random directions."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    angle = max_angle if at_max else rng.uniform(0, max_angle)
    translation = (
        max_translation if at_max else rng.uniform(0, max_translation)
    )
    R = RotationMatrix(AngleAxis(angle, axis)) @ X_BS_true.rotation()
    X = RigidTransform(R, X_BS_true.translation() + translation * direction)
    return X, translation, angle


def run_study(
    trials=20,
    plates=5,
    seed=0,
    scenario_name="omnirob_calibration",
    at_max=False,
):
    module, scenario = load_scenario(scenario_name)
    start = time.perf_counter()
    built = module.build(scenario, None)
    simulator = Simulator(built.diagram)
    simulator.AdvanceTo(scenario.duration)
    root = simulator.get_context()
    log = collect_log(built, root)
    out_dir = ROOT / "out" / "calibration_study"
    out_dir.mkdir(parents=True, exist_ok=True)
    log.update(built.finish(simulator, root, out_dir))
    sim_time = time.perf_counter() - start
    print(f"simulated the procedure in {sim_time:.0f} s", flush=True)

    calibrators = {s.get_name(): s for s in built.diagram.GetSystems()}
    rng = np.random.default_rng(seed)
    results = {"simulation_wall_s": sim_time}
    for cam in scenario.cameras:
        name = cam.camera.name
        calibrator = calibrators[f"calibrator_{name}"]
        X_BS_true = RigidTransform(log[f"X_BS_true_{name}"])
        context = calibrator.GetMyContextFromRoot(root)
        model_p, model_n, measured, labels = calibrator.registration_inputs(
            calibrator.captures(context)
        )
        workspace = np.vstack(model_p)
        rows = []
        for _ in range(trials):
            X0, dt0, angle0 = random_initial(X_BS_true, rng, at_max=at_max)
            t0 = time.perf_counter()
            try:
                result = register_camera_to_arm(
                    model_p,
                    model_n,
                    measured,
                    X0,
                    scenario.registration,
                    labels,
                )
                e = arm_calibration.pose_errors(
                    result.X_BS, X_BS_true, workspace
                )
                print(
                    f"{name} trial {len(rows)}: start {dt0 * 1e3:.0f} mm "
                    f"{np.degrees(angle0):.1f} deg -> "
                    f"{e['translation_m'] * 1e3:.2f} mm "
                    f"{np.degrees(e['rotation_rad']):.3f} deg "
                    f"({time.perf_counter() - t0:.1f} s)",
                    flush=True,
                )
                rows.append(
                    [
                        dt0,
                        np.degrees(angle0),
                        e["translation_m"],
                        np.degrees(e["rotation_rad"]),
                        e["workspace_rms_m"],
                        e["workspace_max_m"],
                        time.perf_counter() - t0,
                    ]
                )
            except CalibrationError as error:
                print(f"{name}: trial failed: {error}")
                rows.append(
                    [dt0, np.degrees(angle0)]
                    + [np.nan] * 4
                    + [time.perf_counter() - t0]
                )
        results[f"arm_{name}"] = np.array(rows)
        X_BS_nominal = (
            RigidTransform(log[f"X_BS_true_{name}"]) @ cam.X_error().inverse()
        )
        plate_rows = []
        for k in range(plates):
            try:
                X_plate, _ = arm_calibration.plate_baseline(
                    scenario, cam, X_BS_nominal, X_BS_true, 500 + k
                )
                e = arm_calibration.pose_errors(X_plate, X_BS_true, workspace)
                plate_rows.append(
                    [
                        e["translation_m"],
                        np.degrees(e["rotation_rad"]),
                        e["workspace_rms_m"],
                        e["workspace_max_m"],
                    ]
                )
            except ValueError as error:
                print(f"{name}: plate fit failed: {error}")
                plate_rows.append([np.nan] * 4)
        results[f"plate_{name}"] = np.array(plate_rows)
        after = log["t"] > float(log["validation_start"][0])
        for variant in arm_calibration.FILTER_VARIANTS:
            s = log[f"selffilter_{variant}_{name}"][after]
            results[f"selffilter_{variant}_{name}"] = s
        results[f"nominal_{name}"] = log[f"errors_{name}"][0]
    return scenario, results


def markdown(scenario, results, trials, plates, at_max=False):
    spread = (
        "|Δt| = 5 cm and angle = 5° exactly"
        if at_max
        else "|Δt| uniform in [0, 5] cm, angle uniform in [0, 5]°"
    )
    lines = [
        f"Arm-as-target registration from {trials} random initial errors per "
        f"camera ({spread}, random directions), Kinect noise on, 640 × 480, "
        f"{len(scenario.cameras)} cameras, K = "
        f"{scenario.pose_selection.num_poses} selected poses each. The plate "
        f"baseline: {plates} noise seeds, one depth image each. 'Workspace' "
        f"errors are the displacement of the arm's surface points over the "
        f"calibration poses when measured with the estimate instead of the "
        f"truth.",
        "",
        "| camera | method | Δt median [mm] | Δt max [mm] | angle median [°] "
        "| angle max [°] | workspace RMS median [mm] | workspace max [mm] "
        "| within 5 mm & 0.5° |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for cam in scenario.cameras:
        name = cam.camera.name
        n = results[f"nominal_{name}"]
        lines.append(
            f"| {name} | nominal mount (start) | {n[0] * 1e3:.1f} | "
            f"– | {n[1]:.2f} | – | {n[2] * 1e3:.1f} | "
            f"{n[3] * 1e3:.1f} | – |"
        )
        for method, key, cols in (
            ("arm ICP (ours)", f"arm_{name}", 2),
            ("plate target", f"plate_{name}", 0),
        ):
            a = results[key]
            dt, ang, ws, wmax = (
                a[:, cols] * 1e3,
                a[:, cols + 1],
                a[:, cols + 2] * 1e3,
                a[:, cols + 3] * 1e3,
            )
            ok = np.sum((dt < 5) & (ang < 0.5))
            lines.append(
                f"| {name} | {method} | {np.nanmedian(dt):.2f} | "
                f"{np.nanmax(dt):.2f} | {np.nanmedian(ang):.3f} | "
                f"{np.nanmax(ang):.3f} | {np.nanmedian(ws):.2f} | "
                f"{np.nanmax(wmax):.2f} | {ok}/{len(a)} |"
            )
    lines += [
        "",
        "Self-filter on the same validation frames (robot pixels "
        "by the label image; 'left as obstacle' = classified OBSTACLE; "
        "'true' = the filter given the simulated true mount, its own "
        "floor):",
        "",
        "| camera | filter's X_PS | robot pixels | left as obstacle "
        "| share | other pixels swallowed as robot |",
        "|---|---|---|---|---|---|",
    ]
    for cam in scenario.cameras:
        name = cam.camera.name
        for variant in arm_calibration.FILTER_VARIANTS:
            s = results[f"selffilter_{variant}_{name}"]
            total, left = s[:, 0].sum(), s[:, 1].sum()
            lines.append(
                f"| {name} | {variant} | {int(total)} | {int(left)} "
                f"| {left / max(total, 1):.2%} | {int(s[:, 2].sum())}"
                f" |"
            )
    t = np.concatenate(
        [results[f"arm_{c.camera.name}"][:, 6] for c in scenario.cameras]
    )
    lines += [
        "",
        f"Registration wall time per run (2 shared cores): median "
        f"{np.median(t):.1f} s.",
    ]
    return "\n".join(lines)


def plot(scenario, results, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for cam, marker in zip(scenario.cameras, "os"):
        name = cam.camera.name
        a = results[f"arm_{name}"]
        p = results[f"plate_{name}"]
        axes[0].scatter(
            a[:, 2] * 1e3,
            a[:, 3],
            marker=marker,
            label=f"{name}: arm ICP",
            color="tab:green",
        )
        axes[0].scatter(
            p[:, 0] * 1e3,
            p[:, 1],
            marker=marker,
            label=f"{name}: plate",
            color="tab:red",
        )
        axes[1].scatter(
            a[:, 0] * 1e3,
            a[:, 4] * 1e3,
            marker=marker,
            color="tab:green",
            label=f"{name}: arm ICP",
        )
    axes[0].axvline(5, color="k", lw=0.5)
    axes[0].axhline(0.5, color="k", lw=0.5)
    axes[0].set_xscale("log")
    axes[0].set_yscale("log")
    axes[0].set_xlabel("translation error [mm]")
    axes[0].set_ylabel("rotation error [°]")
    axes[0].set_title("final error (lines: 5 mm, 0.5°)")
    axes[0].legend(fontsize=7)
    axes[1].set_xlabel("initial translation error [mm]")
    axes[1].set_ylabel("final workspace RMS error [mm]")
    axes[1].set_title("arm ICP: start vs result")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def study(trials, plates, seed=0, at_max=False):
    """Runs the study; writes its plot and raw numbers; returns the table."""
    scenario, results = run_study(trials, plates, seed, at_max=at_max)
    table = markdown(scenario, results, trials, plates, at_max)
    suffix = "_at_max" if at_max else ""
    plot(scenario, results, IMAGE.with_name(IMAGE.stem + suffix + ".png"))
    out = ROOT / "out"
    out.mkdir(exist_ok=True)
    np.savez_compressed(
        out / f"calibration_study{suffix}.npz",
        **{k: v for k, v in results.items() if isinstance(v, np.ndarray)},
    )
    return table


def evidence(context, trials=20, plates=5, seed=0, at_max=False):
    """Evidence producer of blocks ``calibration_study`` and
    ``calibration_study_at_max`` (docs/calibration.md)."""
    command = (
        f"`python -m closerange.analysis.calibration_study --trials "
        f"{trials} --plates {plates} --seed {seed}"
        + (" --at-max`" if at_max else "`")
    )
    return f"From {command}:\n\n" + study(trials, plates, seed, at_max)


def main(argv=None):
    parser = argparse.ArgumentParser()
    parser.add_argument("--trials", type=int, default=20)
    parser.add_argument("--plates", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--at-max",
        action="store_true",
        help="initial errors exactly 5 cm and 5 deg",
    )
    args = parser.parse_args(argv)
    print(study(args.trials, args.plates, args.seed, args.at_max))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
