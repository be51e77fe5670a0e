"""Scenario loading, the runner's outputs and the ``closerange`` CLI."""

import numpy as np
import pytest

from closerange.diagrams.cli import main
from closerange.diagrams.keyframes import keyframe_trajectory
from closerange.diagrams.runner import run_scenario
from closerange.diagrams.scenario import load_scenario, scenario_names
from closerange.systems.common.config import ConfigError

WALKBY = "walkby_demo"


def test_every_shipped_scenario_loads():
    names = scenario_names()
    assert WALKBY in names
    for name in names:
        module, scenario = load_scenario(name)
        assert scenario.diagram == module.__name__.split(".")[-1]


def test_unknown_key_and_bad_value_name_the_field(tmp_path):
    from closerange.diagrams.scenario import resolve_scenario_path

    text = resolve_scenario_path(WALKBY).read_text()
    unknown = tmp_path / "unknown.yaml"
    unknown.write_text(text + "\nrobot_speed: 3\n")
    with pytest.raises(ConfigError, match="robot_speed"):
        load_scenario(str(unknown))
    negative = tmp_path / "negative.yaml"
    negative.write_text(text.replace("duration: 8.0", "duration: -1"))
    with pytest.raises(ConfigError, match=r"duration = -1\.0"):
        load_scenario(str(negative))
    no_module = tmp_path / "nomodule.yaml"
    no_module.write_text("diagram: no_such_diagram\n")
    with pytest.raises(ConfigError, match="no_such_diagram"):
        load_scenario(str(no_module))


def test_run_writes_replay_log_and_plots_that_match_the_script(tmp_path):
    result = run_scenario(WALKBY, tmp_path, duration=2.0, progress=False)
    names = {p.name for p in result.files}
    assert {"replay.html", "log.npz", "walkby_distance.png"} <= names
    log = np.load(tmp_path / "log.npz")
    t = log["t"]
    assert t[0] == 0.0 and t[-1] == pytest.approx(2.0)
    assert log["q_robot"].shape == (len(t), 10)

    # Independent reference: the keyframe trajectory evaluated directly.
    from pydrake.multibody.plant import MultibodyPlant

    from closerange.diagrams.scene import load_directives

    _, scenario = load_scenario(WALKBY)
    plant = MultibodyPlant(0.0)
    load_directives(plant, scenario.directives)
    plant.Finalize()
    trajectory = keyframe_trajectory(
        plant,
        plant.GetModelInstanceByName("omnirob_lwr"),
        scenario.robot_motion,
    )
    expected = np.column_stack([trajectory.value(ti) for ti in t]).T
    np.testing.assert_allclose(log["q_robot"], expected, atol=1e-12)
    # The person starts ~2 m away and walks towards the robot.
    d = log["robot_human_distance"][:, 0]
    assert d[0] > 1.0 and d[-1] < d[0]


def test_cli_list_and_errors(capsys, tmp_path):
    assert main(["list"]) == 0
    assert WALKBY in capsys.readouterr().out
    assert main(["run", "no_such_scenario", "--out", str(tmp_path)]) == 2
    assert "no_such_scenario" in capsys.readouterr().err


def test_warmup_runs_one_scenario_per_diagram_demo_first():
    from closerange.diagrams.warmup import SKIP, warmup_scenarios

    names = warmup_scenarios()
    modules = [load_scenario(n)[0].__name__.split(".")[-1] for n in names]
    assert modules[0] == "close_range_monitor"
    assert len(set(modules)) == len(modules)
    shipped = {
        load_scenario(n)[0].__name__.split(".")[-1] for n in scenario_names()
    }
    assert set(modules) == shipped - set(SKIP)


def test_first_run_notice_and_compile_timer(tmp_path, monkeypatch):
    import numba
    from numba.core import config

    from closerange.diagrams.warmup import (
        first_run_notice,
        kernel_cache_is_empty,
        numba_compile_time,
    )

    monkeypatch.setattr(config, "CACHE_DIR", str(tmp_path))
    assert kernel_cache_is_empty() and "warmup" in first_run_notice()
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "kernel.f-1.py312.nbi").write_bytes(b"")
    assert not kernel_cache_is_empty() and first_run_notice() is None

    @numba.njit
    def fresh(x):  # not cached: compiled in the block
        return x * 2.0 + 1.0

    with numba_compile_time() as compiled:
        assert fresh(1.5) == 4.0
    assert compiled.seconds > 0.0
    with numba_compile_time() as again:
        fresh(2.5)  # already compiled
    assert again.seconds == 0.0


def test_no_replay_records_nothing_and_logs_the_same(tmp_path):
    code = main(
        [
            "run",
            WALKBY,
            "--duration",
            "0.5",
            "--quiet",
            "--no-replay",
            "--out",
            str(tmp_path / "headless"),
        ]
    )
    assert code == 0
    assert not (tmp_path / "headless" / "replay.html").exists()
    replayed = run_scenario(
        WALKBY, tmp_path / "replayed", duration=0.5, progress=False
    )
    assert (tmp_path / "replayed" / "replay.html").exists()
    headless = np.load(tmp_path / "headless" / "log.npz")
    for key, value in replayed.log.items():
        np.testing.assert_array_equal(headless[key], value)
