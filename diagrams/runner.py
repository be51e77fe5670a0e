"""Runs a scenario: build, simulate with a progress bar, record, write outputs.

Outputs in ``out_dir``:
  - ``replay.html``: the Meshcat recording as a self-contained page (Drake's
    ``Meshcat.StaticHtml()`` inlines its JavaScript: it opens offline).
  - ``log.npz``: ``t`` and every logged signal, shape ``(len(t), n)``, plus
    what the scenario's ``finish`` adds. Keys are documented in the README.
  - the scenario's plots as PNG.
"""

import dataclasses
import logging
import re
import time
from pathlib import Path
from typing import Callable

import numpy as np
from pydrake.geometry import Meshcat, MeshcatParams
from pydrake.systems.analysis import Simulator
from pydrake.systems.primitives import LogVectorOutput

from closerange.diagrams.scenario import (
    field_paths_holding,
    load_scenario,
    resolve_scenario_path,
    set_duration,
)
from closerange.systems.common.config import ConfigError
from closerange.systems.perception import render_engine


class ScenarioBuildError(ConfigError):
    """Building a scenario's diagram failed on something the scenario
    names (a model file, a frame, a model instance, a joint). The message
    names the file, the field holding the name and the builder's first
    line; the original error is the ``__cause__``."""

    #: The CLI adds a line pointing at ``--debug`` for the traceback.
    debug_hint = True


@dataclasses.dataclass
class BuiltScenario:
    """What a diagram module's ``build(scenario, meshcat)`` returns.

    Create it with :meth:`from_builder`, which adds a ``VectorLogSink`` per
    signal (all sampled at ``scenario.log_period``, so they share ``t``) and
    builds the diagram.

    Attributes:
      diagram: the built Diagram.
      log_sinks: signal key → VectorLogSink.
      plot: ``plot(log, out_dir) -> list[Path]``, writes PNG figures.
      finish: ``finish(simulator, root_context, out_dir) -> dict`` of extra
        arrays for log.npz (or files written), called after simulating.
      keep_alive: objects that must outlive the diagram (plants posed by
        MultibodyPositionToGeometryPose, for instance).
    """

    diagram: object
    log_sinks: dict = dataclasses.field(default_factory=dict)
    plot: Callable | None = None
    finish: Callable | None = None
    keep_alive: list = dataclasses.field(default_factory=list)

    @classmethod
    def from_builder(
        cls, builder, scenario, signals, plot=None, finish=None, keep_alive=()
    ):
        """Logs each ``signals[key]`` (a vector OutputPort) and builds."""
        log_sinks = {}
        for key, port in signals.items():
            sink = LogVectorOutput(port, builder, scenario.log_period)
            sink.set_name(f"log_{key}")
            log_sinks[key] = sink
        diagram = builder.Build()
        diagram.set_name(scenario.diagram)
        return cls(
            diagram=diagram,
            log_sinks=log_sinks,
            plot=plot,
            finish=finish,
            keep_alive=list(keep_alive),
        )


@dataclasses.dataclass
class RunResult:
    out_dir: Path
    log: dict
    files: list
    wall_time: float
    scenario: object
    meshcat: object = None


def collect_log(built, root_context):
    """``{"t": (T,), key: (T, n)}`` from the built scenario's log sinks."""
    log = {}
    times = None
    for key, sink in built.log_sinks.items():
        sink_log = sink.FindLog(root_context)
        t = sink_log.sample_times()
        data = sink_log.data().T
        if times is None or len(t) < len(times):
            times = t
        log[key] = data
    if times is None:
        return {"t": np.zeros(0)}
    n = len(times)
    log = {key: value[:n] for key, value in log.items()}
    log["t"] = np.asarray(times)
    return log


def make_meshcat(live=False):
    """One Meshcat bound to localhost only (Drake binds every interface by
    default). ``live`` prints the URL for a browser; otherwise Drake's
    "Meshcat listening" line is held back (the run records a replay)."""
    drake_log = logging.getLogger("drake")
    level = drake_log.level
    if not live:
        drake_log.setLevel(max(level, logging.WARNING))
    try:
        meshcat = Meshcat(MeshcatParams(host="localhost"))
    finally:
        drake_log.setLevel(level)
    if live:
        print(f"Meshcat (localhost only): {meshcat.web_url()}", flush=True)
    return meshcat


def run_scenario(
    name_or_path,
    out_dir,
    duration=None,
    meshcat=None,
    progress=True,
    plots=True,
    record=None,
    sources=None,
    live_meshcat=False,
    seed=None,
    replay=True,
    renderer=None,
):
    """Loads, builds and simulates a scenario; writes replay.html (unless
    ``replay`` is False: nothing is recorded), log.npz and plots into
    ``out_dir``. Returns a RunResult.

    ``seed`` runs sample ``seed`` of the scenario's ``randomize:`` section
    (the scene a validation ran) and writes it as ``scenario.yaml``.

    ``renderer``: the render engine this process takes before the build
    (``"vtk"``, ``"gl"``, or ``"scenario"``: the scenario's ``renderer``
    unless ``CLOSERANGE_RENDERER`` is set); None keeps the process's
    (``closerange run`` passes one; one kind per process: see
    ``closerange.systems.perception.render_engine``).

    ``record``: a bag path the run's sensor streams are written to (ROS 2,
    MCAP); ``sources``: where the diagram's motion and sensor frames come
    from (``closerange.diagrams.recording.ReplaySources`` replays a bag).
    Both need a diagram whose ``build`` takes them.

    The scenario is loaded and checked, and ``out_dir`` created, before a
    Meshcat is made (``live_meshcat`` prints its URL) and the diagram built.
    Errors in the scenario, in ``duration`` or ``out_dir``, and names the
    builder cannot find raise ConfigError (ScenarioBuildError for the
    latter) naming the file and field."""
    path = resolve_scenario_path(name_or_path)
    module, scenario = load_scenario(path, seed=seed)
    if duration is not None:
        set_duration(scenario, duration)
    out_dir = Path(out_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ConfigError(
            f"out_dir = {str(out_dir)!r}: cannot create it: {e.strerror or e}"
        ) from e
    files = []
    if seed is not None:
        from pydrake.common.yaml import yaml_dump_typed

        # The sample stands alone: its base chain is applied already, and
        # a base named relative to the original file would not resolve
        # from out_dir (nor should the base's randomize: merge back in).
        text = re.sub(r"(?m)^base: .*\n", "", yaml_dump_typed(scenario))
        sample_path = out_dir / "scenario.yaml"
        sample_path.write_text(f"# Sample {seed} of {path}\n" + text)
        files.append(sample_path)
    if meshcat is None:
        meshcat = make_meshcat(live=live_meshcat)
    meshcat.Delete()
    meshcat.DeleteRecording()

    meshcat.SetCameraPose(
        np.array(scenario.camera_position, dtype=float),
        np.array(scenario.camera_target, dtype=float),
    )
    if renderer is not None:
        if renderer == "scenario":
            render_engine.use_scenario_render_engine(scenario.renderer)
        else:
            render_engine.use_render_engine(renderer)
    build_args = recording_arguments(module, scenario, record, sources)
    built = build_scenario(module, scenario, meshcat, path, **build_args)
    simulator = Simulator(built.diagram)
    root_context = simulator.get_mutable_context()
    if replay:
        meshcat.StartRecording(frames_per_second=30.0)
    simulator.Initialize()

    start = time.perf_counter()
    _advance_with_progress(
        simulator, scenario.duration, progress, label=scenario.diagram
    )
    wall_time = time.perf_counter() - start
    if replay:
        meshcat.StopRecording()
        meshcat.PublishRecording()
        replay_path = out_dir / "replay.html"
        replay_path.write_text(meshcat.StaticHtml())
        files.append(replay_path)

    log = collect_log(built, root_context)
    if built.finish is not None:
        extra = built.finish(simulator, root_context, out_dir) or {}
        log.update(extra)
    log_path = out_dir / "log.npz"
    np.savez_compressed(log_path, **log)
    files.append(log_path)
    if plots and built.plot is not None:
        files.extend(built.plot(log, out_dir) or [])
    if "recording" in build_args:
        build_args["recording"].write_held_frames(root_context)
        build_args["recording"].close()
        files.append(build_args["recording"].path)
    return RunResult(
        out_dir=out_dir,
        log=log,
        files=files,
        wall_time=wall_time,
        scenario=scenario,
        meshcat=meshcat,
    )


def recording_arguments(module, scenario, record, sources):
    """build()'s ``recording`` (a BagWriter opened at ``record``, closed at
    exit at the latest) and ``sources`` arguments, where asked for."""
    import atexit
    import inspect

    wanted = {"sources": sources} if sources is not None else {}
    if record is not None:
        wanted["recording"] = record
    accepted = inspect.signature(module.build).parameters
    for name in wanted:
        if name not in accepted:
            raise ConfigError(
                f"diagram {scenario.diagram!r} cannot "
                f"{'record' if name == 'recording' else 'replay'} a bag "
                f"(its build takes no {name!r})"
            )
    if record is not None:
        from closerange.systems.recording.bag_file import BagWriter

        try:
            wanted["recording"] = BagWriter(record, "mcap")
        except FileExistsError as error:
            raise ConfigError(f"--record {record}: {error}") from None
        atexit.register(wanted["recording"].close)
    return wanted


def build_scenario(module, scenario, meshcat, path="<scenario>", **extra):
    """``module.build(scenario, meshcat, **extra)``. A ConfigError, or a Drake
    RuntimeError / ValueError while building (a model file that does not
    exist, a frame, instance or joint name that is not in the scene), is
    raised as ScenarioBuildError naming ``path`` and the scenario field
    that holds the name. A RecordingError (the bag a replay reads) and
    other exceptions pass unchanged."""
    from closerange.systems.recording.ros_messages import RecordingError

    try:
        return module.build(scenario, meshcat, **extra)
    except RecordingError:
        raise  # a bad bag, not the scenario: names the bag, topic and time
    except (RuntimeError, ValueError) as error:
        raise ScenarioBuildError(
            describe_build_error(path, scenario, error)
        ) from error


def describe_build_error(path, scenario, error):
    """One line: ``file: field = value: first sentence of the error``."""
    message = _first_sentences(str(error))
    for quoted in re.findall(r"'([^']+)'", str(error)):
        fields = field_paths_holding(scenario, quoted)
        if fields:
            where = ", ".join(fields)
            return f"{path}: {where} ({quoted!r}): {message}"
    return f"{path}: building diagram {scenario.diagram!r}: {message}"


def _first_sentences(text, limit=160):
    """The first line of ``text``; past ``limit`` characters, cut at the
    last sentence or clause break before it (Drake's messages go on to
    list every valid name)."""
    line = (text.strip().splitlines() or [""])[0]
    if len(line) <= limit:
        return line
    head = line[:limit]
    cut = max(head.rfind(". "), head.rfind("; "), head.rfind(" ("))
    return (head[:cut] if cut > limit // 3 else head).rstrip(" .") + " ..."


def _advance_with_progress(simulator, duration, progress, label):
    steps = 100
    t0 = simulator.get_context().get_time()
    if not progress:
        simulator.AdvanceTo(t0 + duration)
        return
    from tqdm import tqdm

    with tqdm(
        total=steps,
        desc=label,
        unit="%",
        leave=True,
        bar_format="{desc}: {percentage:3.0f}%|{bar}| {elapsed}<{remaining}",
    ) as bar:
        for k in range(1, steps + 1):
            simulator.AdvanceTo(t0 + duration * k / steps)
            bar.update(1)
