"""Contact evidence from a contact_estimation run's log.npz.

  python -m closerange.analysis.contact_metrics OUT_DIR [--gain K_I] [--period
  H]

Prints and returns:
  * residual_filter_error_max: max |r − F(τ_ext)| [N m], F the discrete
    first-order filter r_{k+1} = (1 − hK) r_k + hK τ_ext,k of the true
    external torque (what r should be), relative to max |τ_ext|;
  * force_error_rel_*: |F̂ − (I − P_N) F| / |(I − P_N) F| during the steady
    part of the push (from 5/K_I after the ramp to the ramp-down);
  * contact_point_error_*: ‖ĉ − c‖ [m] while the hand is in contact, and
    the fraction of contact time with a located contact.
"""

import argparse
import json
from pathlib import Path

import numpy as np


def first_order_reference(t, tau_ext, gain, period):
    """The discrete filter driven by τ_ext sampled on the log's time base
    (the log period must equal the observer's period)."""
    hk = gain * period
    ref = np.zeros_like(tau_ext)
    for k in range(1, len(t)):
        ref[k] = (1 - hk) * ref[k - 1] + hk * tau_ext[k - 1]
    return ref


def contact_metrics(log, gain, period, t_start, t_end, ramp_time):
    t = log["t"]
    r, tau = log["residual"], log["tau_ext_true"]
    metrics = {}
    if np.allclose(np.diff(t), period, atol=1e-9):
        ref = first_order_reference(t, tau, gain, period)
        scale = max(np.abs(tau).max(), 1e-12)
        metrics["residual_filter_error_max_Nm"] = float(np.abs(r - ref).max())
        metrics["residual_filter_error_rel"] = float(
            np.abs(r - ref).max() / scale
        )
    steady = (t >= t_start + ramp_time + 5.0 / gain) & (t <= t_end - ramp_time)
    if np.any(steady):
        F_hat = log["force_estimate"][steady, :3]
        F_obs = log["force_observable_true"][steady]
        err = np.linalg.norm(F_hat - F_obs, axis=1) / np.maximum(
            np.linalg.norm(F_obs, axis=1), 1e-9
        )
        metrics["force_error_rel_median"] = float(np.median(err))
        metrics["force_error_rel_max"] = float(err.max())
        metrics["force_error_rel_mean_force"] = float(
            np.linalg.norm(F_hat.mean(0) - F_obs.mean(0))
            / np.linalg.norm(F_obs.mean(0))
        )
    touching = np.all(np.isfinite(log["contact_point_true"]), axis=1)
    if np.any(touching) and "contact_valid" in log:
        located = touching & (log["contact_valid"][:, 0] > 0.5)
        err = np.linalg.norm(
            log["contact_point_estimate"][located]
            - log["contact_point_true"][located],
            axis=1,
        )
        metrics["contact_located_fraction"] = float(
            located.sum() / touching.sum()
        )
        if len(err):
            metrics["contact_point_error_max_m"] = float(err.max())
            metrics["contact_point_error_median_m"] = float(np.median(err))
            metrics["contact_point_error_p95_m"] = float(
                np.percentile(err, 95)
            )
    before = t < t_start
    metrics["false_detections_before_push"] = int(
        np.count_nonzero(log["contact_detected"][before, 0] > 0.5)
    )
    metrics["residual_norm_max_before_push_Nm"] = float(
        np.max(np.linalg.norm(r[before], axis=1), initial=0.0)
    )
    return metrics


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("out_dir")
    parser.add_argument(
        "--scenario",
        default=None,
        help="scenario name/YAML (for gains and times)",
    )
    args = parser.parse_args(argv)
    from closerange.diagrams.scenario import load_scenario

    log = dict(np.load(Path(args.out_dir) / "log.npz"))
    _, scenario = load_scenario(args.scenario or "contact_soft")
    metrics = contact_metrics(
        log,
        scenario.observer.gain,
        scenario.observer.period,
        scenario.push.t_start,
        scenario.push.t_end,
        scenario.push.ramp_time,
    )
    print(json.dumps(metrics, indent=2))
    return metrics


if __name__ == "__main__":
    main()
