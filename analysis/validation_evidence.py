"""The validation numbers of docs/validation.md, from a validation's results
folder (``closerange validate ... --out DIR``) and ``out/bench.json``.

Evidence producers (analysis/evidence_index.py):

* ``monitor_block`` writes block ``validation-monitor``: the run's
  arguments and how far it got, each event's rate with its 95 %
  Clopper–Pearson upper bound, the distance excess and the audit's shares,
  the worst samples with their replay commands, the run's own throughput;
  it also (re)writes the run's report.html from the samples finished so
  far, and the distance-excess histogram in docs/images/. It reads the
  results folder (the run takes hours: make evidence does not start it);
* ``throughput_block`` writes ``validation-throughput`` from ``make
  bench`` (bench_validate).

  python -m closerange.analysis.evidence validation-monitor
  python -m closerange.analysis.evidence validation-throughput
"""

import json
import math
import os
import statistics
import time
from pathlib import Path

import numpy as np

RESULTS = "out/validate_1000"
HISTOGRAM = "validation_monitor_distance_excess.png"


def _load(results_dir):
    from closerange.diagrams.validate import (
        RESULTS_FILE,
        RUN_FILE,
        ResultsFile,
        ValidationSetup,
        final_records,
    )

    results_dir = Path(results_dir)
    run = json.loads((results_dir / RUN_FILE).read_text())
    setup = ValidationSetup(
        **{k: run[k] for k in ValidationSetup.__dataclass_fields__}
    )
    records = ResultsFile(results_dir / RESULTS_FILE).read()
    seeds = sorted({int(r["seed"]) for r in records})
    return run, setup, records, final_records(records, seeds)


def _f(value, digits=3):
    if isinstance(value, float) and math.isinf(value):
        return "inf"
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    return f"{value:.{digits}g}"


def monitor_block(
    context,
    results=RESULTS,
    planned=1000,
    workers=2,
    priority="nice 0",
    shared_with="the same session's helpers editing and running targeted "
    "tests at nice 10",
):
    """Evidence producer of block ``validation-monitor``. ``results``: the
    run's folder (relative to the repository); ``planned``, ``workers``,
    ``priority``, ``shared_with``: how the run was started and what else
    ran (run.json does not hold them: a resumed run may use other
    workers)."""
    from closerange.analysis.evidence import EvidenceError
    from closerange.diagrams.validation_report import (
        clopper_pearson_upper,
        event_rates,
        replay_command,
        worst_samples,
        write_report,
    )

    results_dir = Path(context.root) / results
    if not (results_dir / "run.json").exists():
        raise EvidenceError(
            f"{results_dir} holds no validation: run `closerange validate "
            f"close_range_monitor_random --samples {planned} --duration 2 "
            f"--workers {workers} --out {results}` first (hours; stop it "
            "with Ctrl-C at any time, the same command resumes)"
        )
    run, setup, records, final = _load(results_dir)
    ok = [r for r in final if r["status"] == "ok"]
    failed = [r for r in final if r["status"] != "ok"]
    rates = event_rates(final)
    write_report(results_dir, setup, final, "distance_excess_m")
    # The run's wall time: from the first attempt's start (its finish
    # less its build and simulation) to the last finish.
    first = min(records, key=lambda r: r["finished_at"])
    started = first["finished_at"] - first.get("build_time_s", 0.0)
    started -= first.get("wall_time_s", 0.0)
    last = max(r["finished_at"] for r in records)
    hours = (last - started) / 3600.0
    load = os.getloadavg()[1]
    lines = [
        f"Run: `closerange validate {setup.scenario} "
        f"--samples {planned or '?'} --seed 0 --duration "
        f"{setup.duration:g} --workers {workers} --out "
        f"{results}` in the background ({priority}) on "
        f"this 2-core machine, shared with {shared_with} "
        f"(load average {load:.1f} over the last 5 min when "
        f"this block was written), started at code "
        f"{run.get('code_version', '?')}. "
        f"State "
        f"at {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}: "
        f"**{len(final)} samples done** ({len(ok)} ok, {len(failed)} "
        f"failed on every attempt)"
        + (f" of the {planned} planned" if planned else "")
        + ".",
        "",
        "| event | k | n | rate | 95 % upper bound | failed as events |",
        "|---|---|---|---|---|---|",
    ]
    for key, (k, n, rate, upper) in rates.items():
        cautious = clopper_pearson_upper(k + len(failed), n + len(failed))
        lines.append(
            f"| `{key}` | {k} | {n} | {_f(rate)} | < {upper:.2g} | "
            f"< {cautious:.2g} |"
        )
    excess = np.array(
        [r["metrics"]["distance_excess_m"] for r in ok], dtype=float
    )
    finite = excess[np.isfinite(excess)]
    shares = {
        key: [
            r["metrics"][key]
            for r in ok
            if key in r["metrics"] and not math.isnan(r["metrics"][key])
        ]
        for key in ("false_alarm_share", "missed_leaf_share")
    }
    lines += [
        "",
        "| metric | median | 95th percentile | max |",
        "|---|---|---|---|",
    ]
    if len(finite):
        lines.append(
            f"| `distance_excess_m` [m] (monitored − true, worst instant) | "
            f"{_f(float(np.median(finite)))} | "
            f"{_f(float(np.percentile(finite, 95)))} | "
            f"{_f(float(excess.max()))} |"
        )
    for key, values in shares.items():
        if values:
            lines.append(
                f"| `{key}` | {_f(statistics.median(values))} | "
                f"{_f(float(np.percentile(values, 95)))} | "
                f"{_f(max(values))} |"
            )
    cpu = [r["cpu_time_s"] + r["build_time_s"] for r in ok]
    wall = [r["wall_time_s"] + r["build_time_s"] for r in ok]
    if cpu:
        lines.append(
            f"| CPU per sample [s] (build + simulation, wall larger: "
            f"shared cores) | {_f(statistics.median(cpu))} | "
            f"{_f(float(np.percentile(cpu, 95)))} | {_f(max(cpu))} |"
        )
    if hours > 0:
        lines += [
            "",
            f"The run finished {len(records)} attempts in {hours:.2f} h "
            f"of wall time: {len(records) / hours:.0f} per hour with "
            f"{workers} worker{'s' if workers > 1 else ''} on the shared "
            "machine; "
            f"wall per sample (build + simulation) median "
            f"{_f(statistics.median(wall))} s, for a median "
            f"{_f(statistics.median(cpu))} s of CPU.",
        ]
    lines += [
        "",
        *_miss_by_object(ok),
        "",
        *_fault_table(ok, run.get("code_version", "?")),
    ]
    lines += [
        "",
        "Worst samples by `distance_excess_m` (replay each with the command):",
        "",
        "| seed | distance excess [m] | shadow object | events | replay |",
        "|---|---|---|---|---|",
    ]
    for r in worst_samples(final, "distance_excess_m", 10):
        events = ", ".join(
            k.removeprefix("event_")
            for k, v in r["metrics"].items()
            if k.startswith("event_") and v > 0.5
        )
        shadow = r.get("values", {}).get("objects.shadow_object.count", "?")
        lines.append(
            f"| {r['seed']} | {_f(r['metrics']['distance_excess_m'])} | "
            f"{_f(shadow)} | {events or '–'} | "
            f"`{replay_command(setup, r['seed'])}` |"
        )
    if failed:
        lines += ["", "Failed samples:", ""]
        for r in failed:
            lines.append(f"- seed {r['seed']}: {r.get('error', '')}")
    _excess_histogram(excess, context.images / HISTOGRAM)
    lines += [
        "",
        context.image_link(
            HISTOGRAM, f"distance excess over {len(ok)} samples"
        ),
        "",
        f"The full report (every metric, histograms, failed samples): "
        f"`{results}/report.html`.",
    ]
    return "\n".join(lines)


def _miss_by_object(ok):
    """Distance misses split by the added objects each sample drew (which
    kind of scene the misses come from)."""
    from closerange.diagrams.validation_report import clopper_pearson_upper

    lines = [
        "Distance misses by the objects a sample drew:",
        "",
        "| samples | n | distance misses | rate | 95 % upper bound |",
        "|---|---|---|---|---|",
    ]
    groups = {
        "with an object in the robot's shadow": lambda c: c["shadow"] > 0,
        "without one": lambda c: c["shadow"] == 0,
        "with an object above the laser plane": lambda c: c["hanging"] > 0,
        "with neither": lambda c: c["shadow"] == 0 and c["hanging"] == 0,
    }
    counts = [
        {
            "shadow": r["values"].get("objects.shadow_object.count", 0),
            "hanging": r["values"].get("objects.hanging_object.count", 0),
            "miss": r["metrics"]["event_distance_miss"] > 0.5,
        }
        for r in ok
    ]
    for label, member in groups.items():
        group = [c for c in counts if member(c)]
        k, n = sum(c["miss"] for c in group), len(group)
        lines.append(
            f"| {label} | {n} | {k} | {_f(k / n if n else math.nan)} | "
            f"< {clopper_pearson_upper(k, n):.2g} |"
        )
    return lines


def _ms(seconds):
    return f"{1e3 * seconds:.1f}"


def _fault_table(ok, code):
    """False fault alarms without a fault; injected faults by sensor type
    and kind: how many, how many flagged within one frame, the detection
    delays, and the worst distance excess while flagged."""
    from closerange.diagrams.validation_report import clopper_pearson_upper

    rows = {}
    for r in ok:
        values, m = r["values"], r["metrics"]
        if values.get("faults[0].start", math.inf) >= r["sim_time_s"]:
            continue
        sensor = values["faults[0].target"]
        kind = "camera" if sensor.startswith("kinect") else "laser"
        rows.setdefault((kind, values["faults[0].kind"]), []).append(m)
    clean = [
        r["metrics"]["event_fault_flag"]
        for r in ok
        if r["values"].get("faults[0].start", math.inf) >= r["sim_time_s"]
    ]
    k, n = int(sum(clean)), len(clean)
    lines = [
        f"False fault alarms in the samples with no injected fault: {k} of "
        f"{n} (rate {_f(k / n if n else math.nan)}, 95 % upper bound "
        f"{clopper_pearson_upper(k, n):.2g}); `event_fault_flag` above also "
        "counts, in samples with a fault, flags of rows logged at or after "
        "its start whose tree was fused from older frames (the run's code "
        f"{code}; main now counts only rows logged before the start).",
        "",
        "Injected faults (one per sample, to the end of the run) and their "
        "detection, from the first frame the fault touches to the first "
        "logged row (every 0.05 s in this run) flagging the sensor, less "
        "one fusion period: within −17 / +50 ms of the delay at fusion "
        "resolution, which docs/close_range_monitor.md's fault table "
        "measures (main's `close_range_monitor_random` now logs at the "
        "fusion period):",
        "",
        "| sensor | fault | n | flagged | late (> 1 frame) | delay median "
        "[ms] | delay max [ms] | worst excess while flagged [m] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for (kind, fault), group in sorted(rows.items()):
        delays = [
            m["fault_detection_delay_s"]
            for m in group
            if math.isfinite(m["fault_detection_delay_s"])
        ]
        late = [m["event_fault_late"] for m in group]
        claimed = [v for v in late if not math.isnan(v)]
        flagged = [
            m["distance_excess_flagged_m"]
            for m in group
            if math.isfinite(m["distance_excess_flagged_m"])
        ]
        lines.append(
            f"| {kind} | {fault} | {len(group)} | {len(delays)} | "
            + (f"{int(sum(claimed))}" if claimed else "not claimed")
            + f" | {_ms(statistics.median(delays)) if delays else '–'}"
            f" | {_ms(max(delays)) if delays else '–'} | "
            f"{_f(max(flagged)) if flagged else '–'} |"
        )
    return lines


def _excess_histogram(excess, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    finite = excess[np.isfinite(excess)]
    fig, ax = plt.subplots(figsize=(6.5, 3.0))
    if len(finite):
        ax.hist(finite, bins=min(40, max(8, len(finite) // 3)), color="C0")
    ax.axvline(
        math.sqrt(3) * 0.09, color="C3", ls="--", label="one leaf diagonal"
    )
    n_inf = int(np.count_nonzero(np.isinf(excess)))
    ax.set_xlabel("worst monitored − true distance in the sample [m]")
    ax.set_ylabel("samples")
    ax.set_title(
        f"{len(excess)} samples"
        + (f" ({n_inf} at +inf not shown)" if n_inf else ""),
        fontsize=10,
    )
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def throughput_block(context):
    """Evidence producer of block ``validation-throughput``
    (out/bench.json's bench_validate)."""
    r = context.bench("bench_validate")
    return "\n".join(
        [
            "| | local pool | serial peer (same process) |",
            "|---|---|---|",
            f"| workers | {r['workers']:.0f} | 1 |",
            f"| samples per hour (6 s each) | "
            f"{r['validate_samples_per_hour']:.0f} | "
            f"{r['serial_samples_per_hour']:.0f} |",
            f"| pool efficiency | {r['pool_efficiency']:.2f} | |",
            f"| per sample: build / simulation wall / CPU [s] | "
            f"{r['sample_build_s']:.1f} / {r['sample_sim_wall_s']:.1f} / "
            f"{r['sample_cpu_s']:.1f} | |",
        ]
    )
