"""Contact evidence: runs contact_soft, contact_stiff, contact_soft under
the noise model and contact_iiwa (Drake's iiwa 14), computes the metrics
of tests/fixtures/contact_metrics.py, and copies the figures to
docs/images/<run>.png.

  python -m closerange.analysis.contact_evidence [--out out/contact_evidence]

``python -m closerange.analysis.evidence contact_estimation`` writes the
metrics table into docs/contact.md.

Noise model of the noisy run: the Kinect depth noise and quantisation of
systems/depth_camera.py (on in every camera run), plus joint measurement
noise on the observer's inputs: σ_q = 1e-4 rad (encoder), σ_q̇ = 0.01 rad/s
(differentiated encoder), σ_τ = 0.2 N m (unmodelled torque ripple).
"""

import argparse
import json
import shutil
from pathlib import Path

from closerange.analysis.contact_false_detection import _run_loaded
from closerange.diagrams import scenario as scenario_module
from tests.fixtures.contact_metrics import contact_metrics

DOCS_IMAGES = Path(__file__).resolve().parents[1] / "docs" / "images"

NOISE = {"position_std": 1e-4, "velocity_std": 0.01, "torque_std": 0.2}


def run(
    out="out/contact_evidence",
    names=(
        "contact_soft",
        "contact_stiff",
        "contact_soft_noisy",
        "contact_iiwa",
    ),
):
    from closerange.diagrams.contact_estimation import plot_contact
    from closerange.systems.common.joint_measurement_noise import (
        JointMeasurementNoiseConfig,
    )

    results = {}
    for name in names:
        base = name.replace("_noisy", "")
        module, scenario = scenario_module.load_scenario(base)
        if name.endswith("_noisy"):
            scenario.noise = JointMeasurementNoiseConfig(**NOISE)
        # The residual's filter reference needs the observer's time base.
        scenario.log_period = scenario.observer.period
        out_dir = Path(out) / name
        log = _run_loaded(module, scenario, out_dir)
        push = scenario.push
        metrics = contact_metrics(
            log,
            scenario.observer.gain,
            scenario.observer.period,
            push.t_start,
            push.t_end,
            push.ramp_time,
        )
        results[name] = metrics
        for path in plot_contact(log, out_dir, scenario):
            DOCS_IMAGES.mkdir(parents=True, exist_ok=True)
            shutil.copy(path, DOCS_IMAGES / f"{name}.png")
        print(name, json.dumps(metrics, indent=2), flush=True)
    Path(out).mkdir(parents=True, exist_ok=True)
    (Path(out) / "metrics.json").write_text(json.dumps(results, indent=2))
    return results


RUN_LABELS = {
    "contact_soft": "contact_soft",
    "contact_stiff": "contact_stiff (sliding)",
    "contact_soft_noisy": "contact_soft + noise",
    "contact_iiwa": "contact_iiwa (Drake's iiwa 14, true contact point)",
}


def markdown(results):
    """One row per run: residual, force and contact point errors."""
    lines = [
        "| run | residual − filtered τ_ext, max (of peak τ_ext) "
        "| force error median / max | error of the mean force "
        "| contact point error median / p95 / max [mm] | contact located "
        "| max ‖r‖ before the push [N m] |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, m in results.items():

        def pct(key, m=m):
            if key not in m:
                return "–"
            # Two significant digits below 1 %, one decimal above.
            value = 100 * m[key]
            return f"{value:.2g} %" if value < 1 else f"{value:.1f} %"

        def mm(key, m=m):
            return f"{1e3 * m[key]:.1f}" if key in m else "–"

        lines.append(
            f"| {RUN_LABELS.get(name, name)} "
            f"| {pct('residual_filter_error_rel')} "
            f"| {pct('force_error_rel_median')} / {pct('force_error_rel_max')}"
            f" | {pct('force_error_rel_mean_force')} "
            f"| {mm('contact_point_error_median_m')} / "
            f"{mm('contact_point_error_p95_m')} / "
            f"{mm('contact_point_error_max_m')} "
            f"| {pct('contact_located_fraction')} "
            f"| {m['residual_norm_max_before_push_Nm']:.2f} |"
        )
    return "\n".join(lines)


def evidence(context):
    """Evidence producer of block ``contact_estimation`` (docs/contact.md);
    writes the three figures."""
    results = run(context.out_dir / "contact_evidence")
    return (
        "From `python -m closerange.analysis.contact_evidence`. Force error: "
        "|F̂ − (I − P_N)F| / |(I − P_N)F| over the steady part of the push "
        "(from 5/K_I after the ramp to the ramp-down); contact point: "
        "‖ĉ − c‖ while the hand touches.\n\n" + markdown(results)
    )


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", default="out/contact_evidence")
    parser.add_argument("--only", nargs="*", default=None)
    args = parser.parse_args(argv)
    run(
        args.out,
        args.only
        or (
            "contact_soft",
            "contact_stiff",
            "contact_soft_noisy",
            "contact_iiwa",
        ),
    )


if __name__ == "__main__":
    main()
