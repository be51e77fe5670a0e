"""closerange place on the monitor scenario, small: the overlay it writes
loads as a scenario, and its coverage, recomputed from the overlay alone,
is the one the search reports."""

import csv

import numpy as np
import pytest

from closerange.diagrams import cli
from closerange.diagrams.place import PlacementScene, place
from closerange.diagrams.scenario import load_scenario
from closerange.systems.common.config import ConfigError, load_config
from closerange.systems.placement.greedy import shares
from closerange.systems.placement.mounts import (
    PlacementConfig,
    sample_candidates,
)

MOUNTS = """
mounts:
- name: mast
  parent_frame: omnirob_lwr::omnirob_base
  position_min: [-0.58, -0.32, 1.2]
  position_max: [-0.46, 0.32, 1.9]
  rpy_min_deg: [-160, 0, -120]
  rpy_max_deg: [-110, 0, -60]
  kinds: [camera]
- name: corner
  parent_frame: omnirob_lwr::omnirob_base
  position_min: [0.614, -0.314, 0.15]
  position_max: [0.614, -0.314, 0.15]
  rpy_min_deg: [0, 0, -90]
  rpy_max_deg: [0, 0, 0]
  kinds: [laser]
sensors:
- {kind: camera, count: 1, camera: {width: 64, height: 48}}
- {kind: laser, count: 1, laser: {max_range: 10.0, resolution_deg: 2.0}}
samples_per_mount: 3
instants: 2
"""


def test_place_overlay_round_trip(tmp_path):
    mounts = tmp_path / "mounts.yaml"
    mounts.write_text(MOUNTS)
    result = place("close_range_monitor", mounts, tmp_path, progress=False)
    _, scenario = load_scenario(str(result["overlay"]))
    assert [c.width for c in scenario.cameras] == [64]
    assert len(scenario.lasers) == 1
    assert {s.name for s in scenario.octree.sensors} == {
        s.name for s in scenario.cameras + scenario.lasers
    }
    scene = PlacementScene(scenario, "observed")
    sensors = scenario.cameras + scenario.lasers
    once = []
    for t in result["times"]:
        C = scene.pose_at(t)
        once.append(shares(scene.observed(sensors).any(0), C))
    with open(result["csv"]) as f:
        rows = list(csv.DictReader(f))
    assert [r["kind"] for r in rows[1:]] in (
        ["camera", "laser"],
        ["laser", "camera"],
    )
    assert float(rows[-1]["mean_coverage"]) == pytest.approx(
        np.mean(once), abs=1e-4
    )
    assert 0 < np.mean(once) < 1
    assert result["png"].stat().st_size > 0


def test_mounts_config_errors_name_the_field():
    with pytest.raises(ConfigError, match="position_max"):
        load_config(
            PlacementConfig,
            data=MOUNTS.replace("[-0.46, 0.32, 1.9]", "[-0.7, 0.32, 1.9]"),
        )
    with pytest.raises(ConfigError, match="count"):
        load_config(
            PlacementConfig, data=MOUNTS.replace("count: 1", "count: 0")
        )
    with pytest.raises(ConfigError, match="laser"):
        load_config(
            PlacementConfig,
            data=MOUNTS.replace("kinds: [laser]", "kinds: [camera]"),
        )


def test_candidates_stay_in_their_boxes():
    config = load_config(PlacementConfig, data=MOUNTS)
    candidates = sample_candidates(config)
    assert len(candidates) == 6
    for c in candidates:
        X = c.sensor.X_PS.GetDeterministicValue()
        p = X.translation()
        rpy = np.degrees(X.rotation().ToRollPitchYaw().vector())
        if c.kind == "camera":
            assert np.all(p >= [-0.58, -0.32, 1.2]) and np.all(
                p <= [-0.46, 0.32, 1.9]
            )
            assert -160 - 1e-6 <= rpy[0] <= -110 + 1e-6
            assert -120 - 1e-6 <= rpy[2] <= -60 + 1e-6
        else:
            np.testing.assert_allclose(p, [0.614, -0.314, 0.15])


def test_cli_errors_are_one_line(tmp_path, capsys):
    assert cli.main(["place", "close_range_monitor"]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    missing = str(tmp_path / "nope.yaml")
    assert cli.main(["place", "close_range_monitor", "--mounts", missing]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nope.yaml" in err[0]
    bad = tmp_path / "bad.yaml"
    bad.write_text(MOUNTS.replace("count: 1", "count: 0"))
    assert (
        cli.main(["place", "close_range_monitor", "--mounts", str(bad)]) == 2
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "count" in err[0]
