"""The observer's torque timing on Drake's iiwa 14 with Drake's default
MultibodyPlantConfig, a PD controller tracking a sinusoid and a push of
known profile on link 4 (the scene of tests/test_momentum_observer_iiwa.py):
the residual's error against its own first-order response to the true
J_cᵀF, the force error where J_c is well conditioned and the free-motion
residual, wired by connect_momentum_observer and wired the old way (the
controller's command, read one sample late).

  CLOSERANGE_DRAKE_MODELS=../shared/data/drake_models \\
      python -m closerange.analysis.contact_observer_timing
"""

import os

import numpy as np

from closerange.systems.common.model_paths import DRAKE_MODELS_ENV

WIRINGS = {
    "connect_momentum_observer (applied actuation)": False,
    "the controller's command, one sample late (before)": True,
}


def run():
    from tests import test_momentum_observer_iiwa as scene

    results = {}
    for label, old in WIRINGS.items():
        log, model, h = scene.simulate(old_wiring=old)
        tau_ext, J, F = scene.ground_truth(log, model, h)
        response = scene.first_order_response(tau_ext, h)
        peak = np.abs(tau_ext).max()
        t = log["t"]
        s = np.linalg.svd(J, compute_uv=False)
        steady = (
            (t - h > scene.T_ON + scene.RAMP + 5 / scene.GAIN)
            & (t - h < scene.T_OFF - scene.RAMP)
            & (s[:, -1] / s[:, 0] > 0.1)
        )
        force = np.linalg.norm(
            log["F_hat"][steady] - F[steady], axis=1
        ) / np.linalg.norm(scene.FORCE_W)
        results[label] = {
            "residual_error_rel": float(
                np.abs(log["r"] - response).max() / peak
            ),
            "peak_tau_ext_Nm": float(peak),
            "force_error_median": float(np.median(force)),
            "force_error_max": float(force.max()),
            "free_motion_residual_Nm": float(
                np.abs(log["r"][t < scene.T_ON]).max()
            ),
            "peak_speed_rad_s": float(np.abs(log["x"][:, 7:]).max()),
        }
    return results


def markdown(results):
    lines = [
        "| torque read by the observer | residual − first-order response "
        "(of peak τ_ext) | force error median / max | free-motion max |r| "
        "[N m] |",
        "|---|---|---|---|",
    ]
    for label, m in results.items():
        lines.append(
            f"| {label} | {100 * m['residual_error_rel']:.2f} % "
            f"| {100 * m['force_error_median']:.1f} % / "
            f"{100 * m['force_error_max']:.1f} % "
            f"| {m['free_motion_residual_Nm']:.3f} |"
        )
    first = next(iter(results.values()))
    lines += [
        "",
        f"Peak |τ_ext| {first['peak_tau_ext_Nm']:.2f} N m, joint speeds up "
        f"to {first['peak_speed_rad_s']:.2f} rad/s.",
    ]
    return "\n".join(lines)


def evidence(context):
    """Evidence producer of block ``contact_observer_timing``
    (docs/contact.md)."""
    return (
        "From `python -m closerange.analysis.contact_observer_timing`:\n\n"
        + markdown(run())
    )


def main():
    if not os.environ.get(DRAKE_MODELS_ENV):
        print(
            f"note: {DRAKE_MODELS_ENV} is not set; package://drake_models "
            "is fetched by Drake (needs the network)"
        )
    print(markdown(run()))


if __name__ == "__main__":
    main()
