"""The report of a validation run: rates with confidence bounds, histograms,
the worst samples with the commands that replay them.

For every ``event_*`` metric, k events in n samples give the rate k/n and
its one-sided 95 % Clopper–Pearson upper bound: the p for which seeing at
most k events in n samples has probability 5 %,
``scipy.stats.beta.ppf(0.95, k + 1, n - k)`` (1 when k = n). With k = 0 it
is 1 − 0.05^(1/n) ≈ 3.0/n ("0 misses in 10 000 samples: rate < 3.0e-4").
It assumes independent samples from the scenario's distributions and says
nothing about scenes outside them. Samples that failed on every attempt
have no outcome; the report gives the bound both without them and counting
each as an event (the cautious reading).
"""

import html
import math
from pathlib import Path

import numpy as np

CONFIDENCE = 0.95
WORST_COUNT = 10


def clopper_pearson_upper(k, n, confidence=CONFIDENCE):
    """One-sided upper confidence bound of a binomial rate (k of n)."""
    from scipy.stats import beta

    if n <= 0:
        return 1.0
    if k >= n:
        return 1.0
    return float(beta.ppf(confidence, k + 1, n - k))


def event_rates(records):
    """{event key: (k, n, rate, upper)} over the ok records (NaN values,
    "not applicable", are left out of n)."""
    keys = sorted(
        {
            k
            for r in _ok(records)
            for k in r["metrics"]
            if k.startswith("event_")
        }
    )
    out = {}
    for key in keys:
        values = [r["metrics"].get(key, math.nan) for r in _ok(records)]
        values = [v for v in values if not math.isnan(v)]
        n = len(values)
        k = int(sum(v > 0.5 for v in values))
        out[key] = (
            k,
            n,
            k / n if n else math.nan,
            clopper_pearson_upper(k, n),
        )
    return out


def metric_summary(records):
    """{key: (n finite, min, median, max, n infinite, n NaN)} of every
    non-event metric and timing."""
    ok = _ok(records)
    keys = sorted(
        {k for r in ok for k in r["metrics"] if not k.startswith("event_")}
    ) + ["build_time_s", "wall_time_s", "cpu_time_s"]
    out = {}
    for key in keys:
        values = np.array([_value(r, key) for r in ok], dtype=float).reshape(
            -1
        )
        finite = values[np.isfinite(values)]
        out[key] = (
            len(finite),
            float(finite.min()) if len(finite) else math.nan,
            float(np.median(finite)) if len(finite) else math.nan,
            float(finite.max()) if len(finite) else math.nan,
            int(np.count_nonzero(np.isinf(values))),
            int(np.count_nonzero(np.isnan(values))),
        )
    return out


def _ok(records):
    return [r for r in records if r.get("status") == "ok"]


def _value(record, key):
    if key in record.get("metrics", {}):
        return record["metrics"][key]
    return record.get(key, math.nan)


def worst_samples(records, key, count=WORST_COUNT):
    """The ``count`` ok records with the largest ``key`` (NaN last)."""
    ok = [r for r in _ok(records) if key in r["metrics"]]

    def rank(r):
        v = r["metrics"][key]
        return -math.inf if math.isnan(v) else v

    return sorted(ok, key=rank, reverse=True)[:count]


def replay_command(setup, seed):
    return (
        f"closerange run {setup.scenario} --seed {seed} "
        f"--duration {setup.duration:g} --out out/replay_{seed}"
    )


def _histogram(values, title, xlabel, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    values = np.asarray(values, float)
    finite = values[np.isfinite(values)]
    n_inf = int(np.count_nonzero(np.isinf(values)))
    fig, ax = plt.subplots(figsize=(6, 3.2))
    if len(finite):
        ax.hist(finite, bins=min(50, max(5, len(finite) // 4)), color="C0")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("samples")
    note = f" ({n_inf} samples at +inf not shown)" if n_inf else ""
    ax.set_title(title + note, fontsize=10)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _format(value):
    if isinstance(value, str):
        return value
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    if isinstance(value, float) and math.isinf(value):
        return "inf" if value > 0 else "-inf"
    if isinstance(value, (int, np.integer)):
        return str(value)
    return f"{value:.3g}"


def rate_sentence(key, k, n, upper):
    name = key.removeprefix("event_").replace("_", " ")
    return (
        f"{k} × {name} in {n} samples: rate {k / n:.3g}, < {upper:.2g} "
        f"(95 % upper bound)"
        if n
        else f"{name}: no applicable sample"
    )


def write_report(out_dir, setup, records, worst_key=None):
    """Writes ``report.html`` (and its PNGs) into ``out_dir``; returns its
    path. ``records``: the final record of each sample."""
    from closerange.diagrams.scenario import diagram_module

    out_dir = Path(out_dir)
    notes = getattr(diagram_module(setup.diagram), "METRIC_NOTES", {})
    ok = _ok(records)
    failed = [r for r in records if r.get("status") != "ok"]
    rates = event_rates(records)
    summary = metric_summary(records)
    if worst_key is None and ok:
        worst_key = next(iter(ok[0]["metrics"]))
    images = []
    for key in summary:
        if key == worst_key or key.endswith("_delay_s"):
            values = [_value(r, key) for r in ok]
            if not np.any(np.isfinite(values)):
                continue
            images.append(
                _histogram(
                    values,
                    f"{key} over {len(ok)} samples",
                    key,
                    out_dir / f"histogram_{key}.png",
                )
            )

    h = html.escape
    rows = []
    for key, (k, n, rate, upper) in rates.items():
        with_failed = clopper_pearson_upper(k + len(failed), n + len(failed))
        rows.append(
            f"<tr><td>{h(key)}</td><td>{k}</td><td>{n}</td>"
            f"<td>{_format(rate)}</td><td>&lt; {upper:.2g}</td>"
            f"<td>&lt; {with_failed:.2g}</td>"
            f"<td>{h(notes.get(key, ''))}</td></tr>"
        )
    metric_rows = []
    for key, (n, lo, med, hi, n_inf, n_nan) in summary.items():
        note = notes.get(key, "")
        metric_rows.append(
            f"<tr><td>{h(key)}</td><td>{n}</td><td>{_format(lo)}</td>"
            f"<td>{_format(med)}</td><td>{_format(hi)}</td><td>{n_inf}</td>"
            f"<td>{n_nan}</td><td>{h(note)}</td></tr>"
        )
    worst_rows = []
    if worst_key:
        for r in worst_samples(records, worst_key):
            shown = ", ".join(
                f"{k} {_format(v)}"
                for k, v in r["metrics"].items()
                if k.startswith("event_") and v > 0.5
            )
            worst_rows.append(
                f"<tr><td>{r['seed']}</td>"
                f"<td>{_format(r['metrics'][worst_key])}</td>"
                f"<td>{h(shown or '–')}</td>"
                f"<td><code>{h(replay_command(setup, r['seed']))}</code></td>"
                "</tr>"
            )
    failed_rows = [
        f"<tr><td>{r['seed']}</td><td>{r.get('attempt', '')}</td>"
        f"<td>{h(r.get('error', ''))}</td>"
        f"<td><code>{h(replay_command(setup, r['seed']))}</code></td></tr>"
        for r in failed
    ]
    sentences = [
        f"<li>{h(rate_sentence(key, k, n, upper))}</li>"
        for key, (k, n, rate, upper) in rates.items()
    ]
    body = f"""<!DOCTYPE html>
<html><head><meta charset="utf-8">
<title>Validation of {h(setup.scenario)}</title>
<style>
body {{ font-family: sans-serif; max-width: 70em; margin: 1em auto; }}
table {{ border-collapse: collapse; margin: 0.5em 0 1.5em; }}
td, th {{ border: 1px solid #bbb; padding: 0.2em 0.5em; font-size: 90%; }}
th {{ background: #eee; }}
code {{ font-size: 85%; }}
</style></head><body>
<h1>Validation of {h(setup.scenario)}</h1>
<p>{len(records)} samples ({len(ok)} ok, {len(failed)} failed on every
attempt), {setup.duration:g} s simulated each, diagram
<code>{h(setup.diagram)}</code>, scenario hash
<code>{setup.scenario_sha256[:12]}</code>.</p>
<ul>{"".join(sentences)}</ul>
<h2>Rates</h2>
<p>One-sided 95 % Clopper–Pearson upper bounds of each event's rate per
sample; the last bound counts every failed sample as an event.</p>
<table><tr><th>event</th><th>k</th><th>n</th><th>rate</th>
<th>upper (ok samples)</th><th>upper (failed as events)</th>
<th>meaning</th></tr>{"".join(rows)}</table>
<h2>Metrics</h2>
<table><tr><th>metric</th><th>n finite</th><th>min</th><th>median</th>
<th>max</th><th>+inf</th><th>NaN</th><th>meaning</th></tr>
{"".join(metric_rows)}</table>
{"".join(f'<p><img src="{p.name}"></p>' for p in images)}
<h2>Worst {WORST_COUNT} samples by {h(worst_key or "")}</h2>
<table><tr><th>seed</th><th>{h(worst_key or "")}</th><th>events</th>
<th>replay</th></tr>{"".join(worst_rows)}</table>
<h2>Failed samples</h2>
<table><tr><th>seed</th><th>attempts</th><th>error</th><th>replay</th>
</tr>{"".join(failed_rows) or "<tr><td colspan=4>none</td></tr>"}</table>
</body></html>
"""
    path = out_dir / "report.html"
    path.write_text(body)
    return path
