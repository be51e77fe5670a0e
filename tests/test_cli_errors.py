"""Bad command lines and bad scenario files end in one short message naming
the field, value or file, with exit code 2 (no traceback); ``--debug``
shows the traceback; ``closerange list | head`` stops quietly.

Each bad scenario is a shipped one with one thing broken (the edit is
checked to have happened, so a shipped file that drifts fails here rather
than testing nothing).
"""

import io
import subprocess
import sys
from pathlib import Path

import pytest

from closerange.diagrams.cli import main
from closerange.diagrams.scenario import SCENARIO_DIR

MAX_LINES = 2
MAX_CHARS = 300


def _shipped(name):
    return (SCENARIO_DIR / f"{name}.yaml").read_text()


def _edit(text, old, new):
    assert old in text, f"the shipped scenario no longer has {old!r}"
    return text.replace(old, new, 1)


WALKBY = _shipped("walkby_demo")
MONITOR = _shipped("close_range_monitor")
NSB = _shipped("nsb_case3")

# id: (argv, {file name: text} written to the working folder, the strings
# the message must hold: the field, the value or the file).
CASES = {
    # The command line.
    "duration_negative": (
        ["run", "walkby_demo", "--duration", "-1"],
        {},
        ["--duration", "'-1'"],
    ),
    "duration_nan": (
        ["run", "walkby_demo", "--duration", "nan"],
        {},
        ["--duration", "'nan'"],
    ),
    "duration_inf": (
        ["run", "walkby_demo", "--duration", "inf"],
        {},
        ["--duration", "'inf'"],
    ),
    "duration_not_a_number": (
        ["run", "walkby_demo", "--duration", "abc"],
        {},
        ["--duration", "'abc'"],
    ),
    "unknown_scenario_name": (
        ["run", "walkby_dmo"],
        {},
        ["'walkby_dmo'", "did you mean 'walkby_demo'"],
    ),
    "missing_scenario_file": (
        ["run", "no_such_file.yaml"],
        {},
        ["no_such_file.yaml", "no such file"],
    ),
    "unknown_command": (["frobnicate"], {}, ["'frobnicate'"]),
    "missing_argument": (["run"], {}, ["scenario"]),
    "unknown_option": (["run", "walkby_demo", "--bogus"], {}, ["--bogus"]),
    "out_is_not_a_folder": (
        ["run", "walkby_demo", "--out", "taken/sub", "--duration", "0.1"],
        {"taken": "a file"},
        ["out_dir", "taken/sub"],
    ),
    "calibrate_a_non_calibration_scenario": (
        ["calibrate", "walkby_demo"],
        {},
        ["'walkby_demo'", "arm_calibration"],
    ),
    # The scenario file.
    "unknown_key": (
        ["run", "s.yaml"],
        {"s.yaml": WALKBY + "robot_speed: 3\n"},
        ["s.yaml", "robot_speed"],
    ),
    "unknown_nested_key": (
        ["run", "s.yaml"],
        {
            "s.yaml": _edit(
                WALKBY, "human_motion:\n", "human_motion:\n  interp: linear\n"
            )
        },
        ["s.yaml", "human_motion", "interp"],
    ),
    "wrong_type": (
        ["run", "s.yaml"],
        {"s.yaml": _edit(WALKBY, "duration: 8.0", "duration: fast")},
        ["s.yaml", "duration", "fast"],
    ),
    "negative_duration_in_file": (
        ["run", "s.yaml"],
        {"s.yaml": _edit(WALKBY, "duration: 8.0", "duration: -2")},
        ["s.yaml", "duration", "-2"],
    ),
    "infinite_log_period": (
        ["run", "s.yaml"],
        {"s.yaml": _edit(WALKBY, "log_period: 0.02", "log_period: .inf")},
        ["s.yaml", "log_period", "inf"],
    ),
    "bad_option": (
        ["run", "s.yaml"],
        {
            "s.yaml": _edit(
                WALKBY,
                "human_motion:\n",
                "human_motion:\n  interpolation: quadratic\n",
            )
        },
        ["s.yaml", "interpolation", "'quadratic'", "human_motion"],
    ),
    "keyframe_times_not_increasing": (
        ["run", "s.yaml"],
        {"s.yaml": _edit(WALKBY, "{time: 3.0,", "{time: 0.0,")},
        ["s.yaml", "keyframes[1].time", "robot_motion"],
    ),
    "yaml_syntax_error": (
        ["run", "s.yaml"],
        {"s.yaml": _edit(WALKBY, "duration: 8.0", "duration: [8.0")},
        ["s.yaml:6:", "YAML syntax"],
    ),
    "not_a_mapping": (
        ["run", "s.yaml"],
        {"s.yaml": "- 1\n- 2\n"},
        ["s.yaml", "mapping"],
    ),
    "empty_file": (["run", "s.yaml"], {"s.yaml": ""}, ["s.yaml", "diagram"]),
    "unknown_diagram": (
        ["run", "s.yaml"],
        {"s.yaml": "diagram: no_such_diagram\n"},
        ["s.yaml", "no_such_diagram"],
    ),
    "bad_model_url": (
        ["run", "s.yaml"],
        {
            "s.yaml": _edit(
                WALKBY, "props/table.sdf", "props/no_such_table.sdf"
            )
        },
        ["s.yaml", "directives[6].add_model.file", "no_such_table.sdf"],
    ),
    "unknown_package": (
        ["run", "s.yaml"],
        {
            "s.yaml": _edit(
                WALKBY,
                "package://closerange_models/props/table.sdf",
                "package://no_such_package/table.sdf",
            )
        },
        ["s.yaml", "directives[6].add_model.file", "no_such_package"],
    ),
    "unknown_weld_frame": (
        ["run", "s.yaml"],
        {
            "s.yaml": _edit(
                WALKBY, "child: table::table", "child: table::tabel"
            )
        },
        ["s.yaml", "directives[7].add_weld.child", "'tabel'"],
    ),
    "unknown_keyframe_joint": (
        ["run", "s.yaml"],
        {"s.yaml": _edit(WALKBY, "lwr_joint_6: 0.8", "lwr_joint_9: 0.8")},
        ["s.yaml", "robot_motion.keyframes[0].positions", "'lwr_joint_9'"],
    ),
    "misspelled_human_instance": (
        ["run", "s.yaml"],
        {
            "s.yaml": _edit(
                WALKBY, "human_instance: human", "human_instance: humn"
            )
        },
        ["s.yaml", "human_instance", "'humn'"],
    ),
    "misspelled_ground_truth_obstacle": (
        ["run", "s.yaml"],
        {
            "s.yaml": _edit(
                MONITOR,
                "ground_truth_obstacles: [human, table",
                "ground_truth_obstacles: [human, tabel",
            )
        },
        ["s.yaml", "ground_truth_obstacles[1]", "'tabel'"],
    ),
    "camera_without_octree_sensor": (
        ["run", "s.yaml"],
        {
            "s.yaml": _edit(
                MONITOR,
                "- {name: kinect_right, kind: camera}",
                "- {name: kinect_rigth, kind: camera}",
            )
        },
        ["s.yaml", "cameras", "'kinect_right'"],
    ),
    "unknown_task_frame": (
        ["run", "s.yaml"],
        {
            "s.yaml": _edit(
                NSB, "task_frame: arm_link_5", "task_frame: arm_link_9"
            )
        },
        ["s.yaml", "controller.task_frame", "'arm_link_9'"],
    ),
    "unknown_lambda_type": (
        ["run", "s.yaml"],
        {"s.yaml": _edit(NSB, "lambda_type: sigmoid", "lambda_type: smooth")},
        ["s.yaml", "lambda_type", "'smooth'"],
    ),
    # base: chains.
    "unknown_base_name": (
        ["run", "s.yaml"],
        {"s.yaml": "base: nsb_cse3\n"},
        ["s.yaml", "base", "'nsb_cse3'", "did you mean 'nsb_case3'"],
    ),
    "missing_base_file": (
        ["run", "s.yaml"],
        {"s.yaml": "base: cells/absent.yaml\n"},
        ["s.yaml", "base", "absent.yaml"],
    ),
    "base_cycle": (
        ["run", "a.yaml"],
        {"a.yaml": "base: b.yaml\n", "b.yaml": "base: a.yaml\n"},
        ["a.yaml", "b.yaml", "cycle"],
    ),
    "base_with_another_diagram": (
        ["run", "s.yaml"],
        {"s.yaml": "base: nsb_case3\ndiagram: walkby_demo\n"},
        ["s.yaml", "diagram", "'walkby_demo'", "nsb_case3.yaml"],
    ),
    "error_in_the_base_file": (
        ["run", "s.yaml"],
        {
            "s.yaml": "base: b.yaml\n",
            "b.yaml": _edit(WALKBY, "duration: 8.0", "duration: fast"),
        },
        ["b.yaml", "duration", "fast"],
    ),
    "override_breaks_the_base": (
        ["run", "s.yaml"],
        {"s.yaml": "base: nsb_case3\ncontroller: {gamma_g: -1}\n"},
        ["s.yaml", "gamma_g", "-1"],
    ),
    # faults: sections.
    "fault_on_an_unknown_sensor": (
        ["run", "s.yaml"],
        {
            "s.yaml": "base: close_range_monitor\n"
            "faults: [{target: kinect_lft, kind: freeze}]\n"
        },
        ["s.yaml", "faults[0].target", "'kinect_lft'", "'kinect_left'"],
    ),
    "delay_fault_without_latency": (
        ["run", "s.yaml"],
        {
            "s.yaml": "base: close_range_monitor\n"
            "faults: [{target: kinect_left, kind: delay}]\n"
        },
        ["s.yaml", "FaultConfig.latency", "faults[0]"],
    ),
    "unknown_fault_kind": (
        ["run", "s.yaml"],
        {
            "s.yaml": "base: close_range_monitor\n"
            "faults: [{target: laser_front, kind: stuck}]\n"
        },
        ["s.yaml", "kind", "'stuck'"],
    ),
}


def _write(folder, files):
    for name, text in files.items():
        path = folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_input_gives_one_short_message_and_exit_code_2(
    case, tmp_path, monkeypatch, capsys
):
    argv, files, expected = CASES[case]
    _write(tmp_path, files)
    monkeypatch.chdir(tmp_path)  # file names as a user types them
    code = main([*argv, "--quiet"] if argv[0] == "run" else argv)
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert code == 2, (code, err)
    assert 1 <= len(lines) <= MAX_LINES, err
    assert all(len(line) <= MAX_CHARS for line in lines), err
    assert "Traceback" not in err
    for text in expected:
        assert text in lines[0], (text, lines[0])
    assert "simulated" not in out  # nothing ran


def test_debug_shows_the_traceback_of_the_builder(tmp_path, monkeypatch):
    from closerange.diagrams.runner import ScenarioBuildError

    _write(
        tmp_path,
        {"s.yaml": _edit(WALKBY, "child: table::table", "child: table::x")},
    )
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ScenarioBuildError) as error:
        main(["run", "s.yaml", "--quiet", "--debug"])
    # The builder's own exception is kept as the cause.
    assert isinstance(error.value.__cause__, RuntimeError)
    assert "GetFrameByName" in str(error.value.__cause__)


def test_a_bug_is_not_dressed_up_as_a_scenario_error(monkeypatch):
    """An exception that is not about the scenario (here a TypeError from
    a broken builder) passes through with its traceback."""
    from closerange.diagrams import walkby_demo

    def broken_build(scenario, meshcat):
        raise TypeError("a bug")

    monkeypatch.setattr(walkby_demo, "build", broken_build)
    with pytest.raises(TypeError, match="a bug"):
        main(["run", "walkby_demo", "--quiet"])


def test_broken_pipe_in_process_is_quiet(monkeypatch, capsys):
    class ClosedPipe(io.StringIO):
        def write(self, text):
            raise BrokenPipeError(32, "Broken pipe")

    monkeypatch.setattr(sys, "stdout", ClosedPipe())
    assert main(["list"]) == 141
    assert capsys.readouterr().err == ""


def _entry_point():
    script = Path(sys.executable).with_name("closerange")
    if not script.exists():
        pytest.skip(f"no closerange entry point next to {sys.executable}")
    return str(script)


def test_entry_point_bad_input_and_closed_pipe(tmp_path):
    """The installed ``closerange`` script: a bad duration is one line and
    exit code 2; a reader that closes the pipe early (``| head``) gets no
    traceback."""
    bad = subprocess.run(
        [_entry_point(), "run", "walkby_demo", "--duration", "nan"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=300,
    )
    assert bad.returncode == 2
    assert bad.stderr.strip().splitlines() == [
        "closerange run: argument --duration: 'nan': must be a finite "
        "number of seconds > 0 (see closerange run --help)"
    ]
    listing = subprocess.Popen(
        [_entry_point(), "list"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        cwd=tmp_path,
    )
    listing.stdout.close()  # the reader is gone before anything is written
    _, err = listing.communicate(timeout=300)
    assert b"Traceback" not in err and b"BrokenPipe" not in err, err
    assert listing.returncode == 141
