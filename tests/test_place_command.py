"""closerange place on the monitor scenario, small: the overlay it writes
loads as a scenario, and its coverage, recomputed from the overlay alone,
is the one the search reports."""

import csv

import numpy as np
import pytest

from closerange.diagrams import cli
from closerange.diagrams.place import (
    PlacementScene,
    evaluate_frames,
    make_backend,
    place,
    replay_layers,
)
from closerange.diagrams.scenario import load_scenario, resolve_scenario_path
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
    result = place(
        "close_range_monitor", mounts, tmp_path, progress=False, replay=False
    )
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


def _tiny(tmp_path, extra=""):
    mounts = tmp_path / "mounts.yaml"
    mounts.write_text(
        MOUNTS.replace("samples_per_mount: 3", "samples_per_mount: 2") + extra
    )
    return mounts


def test_random_scenes_average_over_the_samples(tmp_path):
    """random_scenes: 2 → frames of samples 0 and 1 of the randomize:
    section; the reported mean, recomputed from the overlay on scenes
    loaded with closerange run's --seed, is the search's."""
    mounts = _tiny(tmp_path, "random_scenes: 2\n")
    result = place(
        "close_range_monitor_random",
        mounts,
        tmp_path,
        progress=False,
        replay=False,
    )
    assert len(result["frames"]) == 4
    assert sorted({k for k, _ in result["frames"]}) == [0, 1]
    once = []
    for seed in (0, 1):
        _, scenario = load_scenario(str(result["overlay"]), seed=seed)
        scene = PlacementScene(scenario, "observed")
        sensors = scenario.cameras + scenario.lasers
        # The scenario's fault injection moved to the placed sensors.
        assert {f.target for f in scenario.faults} <= {s.name for s in sensors}
        for k, t in result["frames"]:
            if k == seed:
                C = scene.pose_at(t)
                once.append(shares(scene.observed(sensors).any(0), C))
    with open(result["csv"]) as f:
        rows = list(csv.DictReader(f))
    assert float(rows[-1]["mean_coverage"]) == pytest.approx(
        np.mean(once), abs=1e-4
    )
    # The two samples are different scenes (the person stands elsewhere).
    assert once[0] != once[2] or once[1] != once[3]


def test_random_scenes_need_a_randomize_section(tmp_path):
    mounts = _tiny(tmp_path, "random_scenes: 2\n")
    with pytest.raises(ConfigError, match="random_scenes"):
        place("close_range_monitor", mounts, tmp_path, progress=False)


@pytest.mark.parametrize("backend", ["local", "ray"])
def test_workers_return_the_in_process_frames(backend):
    """The frames evaluated by validate's local process pool or by Ray
    tasks equal the ones evaluated here, bit for bit."""
    from closerange.diagrams.place import SceneSpec

    if backend == "ray":
        pytest.importorskip("ray")

    config = load_config(PlacementConfig, data=MOUNTS)
    candidates = sample_candidates(config)
    path = str(resolve_scenario_path("close_range_monitor").resolve())
    specs = [SceneSpec(path, None, "observed", "kinect")]
    frames = [(0, 0.0), (0, 3.0)]
    here = evaluate_frames(specs, frames, MOUNTS, candidates, {}, None)
    pool = evaluate_frames(
        specs, frames, MOUNTS, candidates, {}, make_backend(backend, 1)
    )
    for a, b in zip(here, pool):
        for key in ("C", "weight", "observed"):
            np.testing.assert_array_equal(a[key], b[key])
    assert pool[0]["pid"] != here[0]["pid"]
    with pytest.raises(ConfigError, match="backend"):
        make_backend("threads", 1)


def test_replay_shows_the_three_layers(tmp_path):
    _, scenario = load_scenario("close_range_monitor")
    scene = PlacementScene(scenario, "observed")
    sensors = scenario.cameras + scenario.lasers
    twice, once, none = replay_layers(scene, 3.0, sensors)
    C = scene.pose_at(3.0)
    count = scene.observed(sensors).sum(0)
    # Disjoint, their union is C(t), each by its count of sensors.
    assert not (twice & once).any() and not (once & none).any()
    np.testing.assert_array_equal(twice | once | none, C)
    np.testing.assert_array_equal(once, C & (count == 1))
    assert twice.any() and once.any() and none.any()
    # The replay draws each layer per frame, into one offline page.
    from closerange.diagrams.place import SceneSpec, write_replay
    from closerange.diagrams.runner import make_meshcat

    meshcat = make_meshcat(live=False)
    path = str(resolve_scenario_path("close_range_monitor").resolve())
    spec = SceneSpec(path, None, "observed", "kinect")
    html = write_replay(
        spec, [0.0, 3.0], sensors, tmp_path / "replay.html", meshcat
    )
    for layer in ("observed_twice", "observed_once", "unobserved"):
        assert meshcat.HasPath(f"placement/{layer}/frame_1")
    assert meshcat.HasPath("visual")  # the scene's geometry
    assert html.stat().st_size > 10000
