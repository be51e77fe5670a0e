"""supervised_cell against the ground truth of the simulation
(closerange.analysis.supervision_judge) on three seeded random visits
(the person's path and side, walking speed up to 1.6 m/s, reach target
near the wrist, either arm), kept short: the person starts 0.5-0.8 m
from where it stands, holds 0.2-0.4 s, and each run ends 0.8 s after the
visit; samples every 20 ms. The shipped run and 20 visits
of the full length are analysis/supervised_cell_study's (docs/
supervisor.md); both use the same cheaper sensors and generator.
"""

import pytest

from closerange.analysis.supervised_cell_study import (
    build_cheap_cell,
    random_visits,
)

VARIANTS = 3
SEED = 1518
#: [s] half the shipped log rate (the ground truth is computed per sample).
LOG_PERIOD = 0.02


@pytest.fixture(scope="module")
def results():
    return random_visits(
        build_cheap_cell(log_period=LOG_PERIOD),
        VARIANTS,
        seed=SEED,
        tail=0.3,
        approach=(0.5, 0.8),
        hold=(0.2, 0.4),
    )


def test_random_visits_keep_separation_force_and_restart(results):
    summary = {
        key: [r[key] for _, r in results]
        for key in (
            "visited_close_range",
            "samples_faster_than_pfl",
            "separation_violations",
            "contact_samples",
            "force_violations",
            "stopped_samples",
            "stuck_stops",
        )
    }
    # Every visit brings the person into the close range (else it would
    # test nothing).
    assert all(summary["visited_close_range"]), summary
    assert sum(summary["separation_violations"]) == 0, summary
    assert sum(summary["force_violations"]) == 0, summary
    assert sum(summary["stuck_stops"]) == 0, summary
    # The supervisor did stop the robot for the person.
    assert all(n > 0 for n in summary["stopped_samples"]), summary


def test_cycle_time_lost_covers_the_time_stopped(results):
    # Independent of the path's bookkeeping: a stopped path loses path
    # time one for one, and the start-up ramps of the supervised and the
    # unsupervised run cancel, so the time lost is at least the time the
    # robot stood after its first start (to one log sample) and at most
    # the run's duration.
    for _, r in results:
        stopped = r["stopped_samples"] * LOG_PERIOD
        assert (
            stopped - LOG_PERIOD <= r["cycle_time_lost_s"] <= r["duration_s"]
        )
