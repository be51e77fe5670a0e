"""Core safety assertion of the obstacle octree on randomized scenes with the
real robot, sensor layout and reachability grid (the study:
``tests/fixtures/safety_study.py``; with noise and false alarms on ≥ 50
scenes for the docs: ``analysis/safety_monitor.py``).

Reference: Drake's rendered depth and label images (which body each pixel
sees). Noise off, every reachable leaf holding a visible obstacle point must
be in O(t) — exact, no tolerance: P_i bins the very points.
"""

from tests.fixtures.safety_study import StudyConfig, run_study, summarize


def test_zero_misses_without_noise_on_random_scenes():
    rows = run_study(
        3, seed=11, study=StudyConfig(width=160, height=120), verbose=False
    )
    s = summarize(rows)
    assert s["obstacle_leaves"] > 20  # the scenes do hold obstacles
    assert s["misses_noise_free"] == 0
    # Noise off: every O(t) leaf either holds an obstacle or is hidden from
    # every sensor, except at voxel boundaries and laser columns; bounded.
    assert s["false_alarm_share"] < 0.25
    assert all(0 < r["coverage"] <= 1 for r in rows)
