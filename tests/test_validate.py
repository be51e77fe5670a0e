"""closerange validate: a local validation of 20 samples and a Ray one of 8
on a local Ray instance with 2 workers (started and stopped by the run),
the results file, the resume after an interrupted run, samples that raise,
workers that die or hang, and the report.

The 20- and 8-sample validations run the real monitor:
tests/fixtures/monitor_random_small.yaml (close_range_monitor_random with
small cameras, 0.2 s per sample, about 6 s each, one seed in five raising).
The mechanics that need many runs (interrupt and resume, dying and hanging
workers) use tests/fixtures/walkby_random.yaml (the walk-by demo: no
sensors, 0.3 s per sample). The references: a sample replayed on its own
with ``closerange run --seed`` (in this process), the seeds whose scenario
fails to load in this process, the local pool's results for the Ray run,
and the binomial distribution for the confidence bounds.
"""

import html
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pydrake.common.yaml import yaml_dump_typed
from scipy.stats import binom

from closerange.diagrams import cli
from closerange.diagrams.runner import run_scenario
from closerange.diagrams.scenario import load_scenario
from closerange.diagrams.validate import (
    RESULTS_FILE,
    ResultsFile,
    run_sample,
    run_validation,
)
from closerange.diagrams.validation_report import (
    clopper_pearson_upper,
    rate_sentence,
)
from closerange.systems.common.config import ConfigError

FIXTURES = Path(__file__).resolve().parent / "fixtures"
SCENARIO = FIXTURES / "walkby_random.yaml"
MONITOR = FIXTURES / "monitor_random_small.yaml"
#: Metrics that are wall or CPU times (differ between runs of a sample).
TIMING_METRICS = {"cycle_wall_ms", "cycle_cpu_ms"}


def failing_seeds(seeds, scenario=SCENARIO):
    """Seeds whose sample does not load here (the reference for which
    samples must be recorded as errors)."""
    bad = set()
    for seed in seeds:
        try:
            load_scenario(scenario, seed=seed)
        except ConfigError:
            bad.add(seed)
    return bad


def outcome(metrics):
    """A sample's metrics without its timings."""
    return {k: v for k, v in metrics.items() if k not in TIMING_METRICS}


def same_outcome(a, b):
    """Equal metrics (NaN equal to NaN), timings left out."""
    a, b = outcome(a), outcome(b)
    return a.keys() == b.keys() and all(
        a[k] == b[k] or (math.isnan(a[k]) and math.isnan(b[k])) for k in a
    )


def by_seed(records):
    out = {}
    for record in records:
        out.setdefault(record["seed"], []).append(record)
    return out


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("local") / "validation"
    result = run_validation(
        MONITOR, 20, out, workers=2, progress=False, samples_per_worker=6
    )
    return out, result


def test_local_validation_of_20_monitor_samples(local_run):
    out, result = local_run
    records = ResultsFile(out / RESULTS_FILE).read()
    seeds = by_seed(records)
    assert sorted(seeds) == list(range(20))
    bad = failing_seeds(range(20), MONITOR)
    assert 0 < len(bad) < 20  # the fixture makes some, not all, fail
    for seed, attempts in seeds.items():
        if seed in bad:
            # Raised on the first attempt, retried once, raised again.
            assert [r["attempt"] for r in attempts] == [1, 2]
            assert all(r["status"] == "error" for r in attempts)
            assert "leaf_size = -0.09" in attempts[-1]["error"]
        else:
            assert [(r["attempt"], r["status"]) for r in attempts] == [
                (1, "ok")
            ]
            metrics = attempts[0]["metrics"]
            # The monitor ran: it fused and audited (an audit at 0.1 s
            # and one at 0.2 s at most), and the event follows the excess
            # (its threshold: one leaf diagonal of 0.09 m leaves).
            assert 1 <= metrics["audits"] <= 3
            assert math.isfinite(metrics["min_true_distance_m"])
            assert metrics["event_distance_miss"] == float(
                not metrics["distance_excess_m"] <= math.sqrt(3) * 0.09
            )
            # The claim min(O(t), U(t) distance) is never farther than O(t)'s.
            assert metrics["covered_excess_m"] <= metrics["distance_excess_m"]
            assert metrics["event_uncovered_miss"] == float(
                not metrics["covered_excess_m"] <= math.sqrt(3) * 0.09
            )
    assert len(result.records) == 20
    assert result.report is not None and result.report.exists()
    # Workers are replaced after 6 samples (attempts) each.
    pids = [r["pid"] for r in records]
    assert max(pids.count(p) for p in set(pids)) <= 6
    assert len(set(pids)) >= len(records) / 6


def test_a_sample_replays_exactly(local_run, tmp_path):
    """(scenario, seed) fixes a sample: ``closerange run --seed`` in this
    process reproduces what a worker measured, and the worker's distance
    excess is the logged monitored minus true distance."""
    from closerange.diagrams.close_range_monitor import metrics as judge

    _, result = local_run
    record = next(r for r in result.records if r["status"] == "ok")
    seed = record["seed"]
    run = run_scenario(
        MONITOR, tmp_path / "replay", progress=False, plots=False, seed=seed
    )
    log = run.log
    timing = {k: record[k] for k in ("wall_time_s", "cpu_time_s")}
    timing["sim_time_s"] = record["sim_time_s"]
    _, sample = load_scenario(MONITOR, seed=seed)
    assert same_outcome(judge(log, sample, timing), record["metrics"])
    # The excess from the log by hand: over the instants whose true
    # closest point is in C(t) and no sensor is faulted.
    claimed = log["true_closest_in_close_range"][:, 0] > 0.5
    clear = claimed & ~np.any(log["sensor_fault"] > 0, axis=1)
    excess = log["min_distance"][clear, 0] - log["true_distance"][clear, 0]
    expected = float(excess.max()) if clear.any() else math.nan
    assert record["metrics"]["distance_excess_m"] == pytest.approx(
        expected, rel=0, abs=0, nan_ok=True
    )
    # And with the unobserved space: the smaller of the two distances.
    claim = np.fmin(
        log["min_distance"][clear, 0], log["unobserved_distance"][clear, 0]
    )
    covered = claim - log["true_distance"][clear, 0]
    expected = float(covered.max()) if clear.any() else math.nan
    assert record["metrics"]["covered_excess_m"] == pytest.approx(
        expected, rel=0, abs=0, nan_ok=True
    )
    # The sample's own scenario file reloads to the same scenario.
    _, again = load_scenario(tmp_path / "replay" / "scenario.yaml")
    assert again.randomize.is_empty()
    # (standalone: the base chain it came from is applied already)
    assert again.base == ""
    sample.base = ""
    assert yaml_dump_typed(again) == yaml_dump_typed(sample)


def test_report_rates_and_worst_samples(local_run):
    out, result = local_run
    ok = [r for r in result.records if r["status"] == "ok"]
    text = (out / "report.html").read_text()
    for key in ("event_distance_miss", "event_leaf_miss"):
        k = sum(r["metrics"][key] > 0.5 for r in ok)
        upper = clopper_pearson_upper(k, len(ok))
        sentence = rate_sentence(key, k, len(ok), upper)
        assert html.escape(sentence) in text
    # The worst sample by distance excess is listed with the command that
    # replays it.
    worst = max(ok, key=lambda r: r["metrics"]["distance_excess_m"])
    assert f"--seed {worst['seed']} " in text
    assert "Failed samples" in text and "leaf_size" in text
    assert (out / "histogram_distance_excess_m.png").exists()


def test_clopper_pearson_upper_bound_against_the_binomial():
    # The bound u is the rate at which k or fewer events in n samples have
    # probability 5 %: binom.cdf(k, n, u) = 0.05.
    for k, n in [(0, 20), (0, 10_000), (3, 100), (19, 20)]:
        u = clopper_pearson_upper(k, n)
        assert binom.cdf(k, n, u) == pytest.approx(0.05, abs=1e-9)
    # "0 misses in 10 000 samples: rate < 3.0e-4": 1 - 0.05 ** (1 / n).
    assert clopper_pearson_upper(0, 10_000) == pytest.approx(
        1 - 0.05 ** (1 / 10_000), rel=1e-9
    )
    assert f"{clopper_pearson_upper(0, 10_000):.2g}" == "0.0003"
    assert clopper_pearson_upper(5, 5) == 1.0


def test_rerun_skips_what_is_done_and_other_arguments_are_refused(
    local_run,
):
    out, _ = local_run
    before = (out / RESULTS_FILE).read_text()
    again = run_validation(MONITOR, 20, out, workers=2, progress=False)
    assert again.ran == 0
    assert (out / RESULTS_FILE).read_text() == before
    with pytest.raises(ConfigError, match="another scenario or duration"):
        run_validation(MONITOR, 20, out, duration=0.1, progress=False)


def _command(out, samples, *extra, scenario=SCENARIO):
    return [
        sys.executable,
        "-m",
        "closerange.diagrams.cli",
        "validate",
        str(scenario),
        "--samples",
        str(samples),
        "--out",
        str(out),
        *extra,
    ]


def test_interrupted_run_keeps_finished_samples_and_resumes(tmp_path):
    out = tmp_path / "validation"
    results = out / RESULTS_FILE
    process = subprocess.Popen(
        _command(out, 8, "--workers", "1"),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and process.poll() is None:
        if results.exists() and len(results.read_text().splitlines()) >= 2:
            break
        time.sleep(0.2)
    assert process.poll() is None, "the run ended before it was interrupted"
    process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 130, stderr
    assert "interrupted" in stderr
    kept = results.read_text().splitlines()
    assert len(kept) >= 2
    assert all(json.loads(line) for line in kept)  # no line cut short

    resumed = subprocess.run(
        _command(out, 8, "--workers", "1", "--quiet"),
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert resumed.returncode == 0, resumed.stderr
    lines = results.read_text().splitlines()
    assert lines[: len(kept)] == kept  # finished samples untouched
    seeds = by_seed([json.loads(line) for line in lines])
    assert sorted(seeds) == list(range(8))
    bad = failing_seeds(range(8))
    for seed, attempts in seeds.items():
        statuses = [r["status"] for r in attempts]
        # None ran twice: an ok sample once, a failing one on two attempts.
        assert statuses == (["error", "error"] if seed in bad else ["ok"])


def test_ray_validation_of_8_monitor_samples_on_2_workers(local_run, tmp_path):
    """A local Ray instance with 2 CPUs, started and stopped by the run;
    every sample measures what the local pool measured for its seed."""
    pytest.importorskip("ray")
    out = tmp_path / "ray"
    env = dict(os.environ)
    env.pop("RAY_ADDRESS", None)  # start our own instance, join none
    done = subprocess.run(
        _command(
            out,
            8,
            "--backend",
            "ray",
            "--workers",
            "2",
            "--quiet",
            scenario=MONITOR,
        ),
        capture_output=True,
        text=True,
        timeout=600,
        env=env,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    ray_records = {
        r["seed"]: r
        for r in ResultsFile(out / RESULTS_FILE).read()
        if r["status"] == "ok"
    }
    local = {r["seed"]: r for r in local_run[1].records}
    assert set(ray_records) == {
        s for s in range(8) if local[s]["status"] == "ok"
    }
    for seed, record in ray_records.items():
        assert same_outcome(record["metrics"], local[seed]["metrics"]), seed
    # A sample that raises in a Ray task: recorded twice (retried once).
    bad = failing_seeds(range(8), MONITOR)
    assert bad
    attempts = by_seed(ResultsFile(out / RESULTS_FILE).read())
    for seed in bad:
        assert [(r["attempt"], r["status"]) for r in attempts[seed]] == [
            (1, "error"),
            (2, "error"),
        ]
        assert "leaf_size = -0.09" in attempts[seed][-1]["error"]
    assert (out / "report.html").exists()


def flaky_task(diagram, scenario_yaml, seed, duration):
    """A task whose worker dies (seed 1) or hangs (seed 2) on the first
    attempt; markers in $FLAKY_MARKERS tell the attempts apart."""
    marker = Path(os.environ["FLAKY_MARKERS"]) / str(seed)
    if seed in (1, 2) and not marker.exists():
        marker.touch()
        if seed == 1:
            os._exit(7)
        time.sleep(600)
    return run_sample(diagram, scenario_yaml, seed, duration)


def test_a_dying_or_hanging_worker_is_recorded_and_retried(
    tmp_path, monkeypatch
):
    monkeypatch.setenv("FLAKY_MARKERS", str(tmp_path))
    out = tmp_path / "validation"
    run_validation(
        SCENARIO,
        3,
        out,
        workers=2,
        sample_timeout=8.0,
        progress=False,
        report=False,
        task=flaky_task,
    )
    seeds = by_seed(ResultsFile(out / RESULTS_FILE).read())
    assert sorted(seeds) == [0, 1, 2]
    died, hung = seeds[1], seeds[2]
    assert died[0]["status"] == "error" and "exit code 7" in died[0]["error"]
    assert hung[0]["status"] == "error" and "Timeout" in hung[0]["error"]
    bad = failing_seeds([1, 2])
    for seed, attempts in ((1, died), (2, hung)):
        assert [r["attempt"] for r in attempts] == [1, 2]
        # The retry runs the sample: ok unless the sample itself fails.
        assert attempts[1]["status"] == ("error" if seed in bad else "ok")


def test_validate_command_errors_are_one_line(tmp_path, capsys):
    cases = [
        (["validate", "walkby_demo", "--samples", "2"], "--out"),
        (
            [
                "validate",
                "walkby_demo",
                "--samples",
                "2",
                "--out",
                str(tmp_path),
            ],
            "no randomize: section",
        ),
        (
            [
                "validate",
                str(SCENARIO),
                "--samples",
                "0",
                "--out",
                str(tmp_path),
            ],
            "must be >= 1",
        ),
        (["run", "walkby_demo", "--seed", "3"], "no randomize: section"),
        (["run", str(SCENARIO), "--seed", "-1"], "must be >= 0"),
    ]
    for argv, expected in cases:
        assert cli.main(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert expected in err, (argv, err)
        assert len(err.splitlines()) <= 2, err


def test_timing_fields_are_plain_numbers(local_run):
    _, result = local_run
    for record in result.records:
        if record["status"] != "ok":
            continue
        for key in ("build_time_s", "wall_time_s", "cpu_time_s"):
            assert math.isfinite(record[key]) and record[key] >= 0
        assert record["sim_time_s"] == pytest.approx(0.2)
        assert "values" in record and "speed" in record["values"]


def test_an_unreachable_ray_address_is_one_line(tmp_path, capsys):
    """ray.init retries an unreachable head for minutes (measured: still
    waiting after 5 min); the command checks it first."""
    pytest.importorskip("ray")
    argv = [
        "validate",
        str(SCENARIO),
        "--samples",
        "2",
        "--backend",
        "ray",
        "--address",
        "127.0.0.1:1",
        "--out",
        str(tmp_path),
    ]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "cannot reach a Ray head" in err and len(err.splitlines()) == 1
