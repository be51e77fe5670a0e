"""Scenarios: YAML files that say which diagram to build and how.

Every diagram module ``diagrams/<name>.py`` defines ``Scenario``, a dataclass
deriving from :class:`ScenarioBase`, and ``build(scenario, meshcat)``. A YAML
scenario names its module with ``diagram: <name>``; the rest of the file is
loaded into that module's ``Scenario`` with Drake's ``yaml_load_typed`` (the
pattern of Drake's hardware_sim), so unknown keys fail naming the key. Scene
objects are standard Drake ``ModelDirective`` entries under ``directives``.

A scenario can build on another: ``base: nsb_case3`` (a shipped name) or
``base: ../cells/my_cell.yaml`` (a path relative to this file) loads the
base first and lays this file over it, the way hardware_sim layers
overrides on ``defaults=``: nested mappings merge key by key, lists (the
directives, keyframes, sensors) are replaced whole. Bases can have bases;
every file of the chain names the same ``diagram`` (or leaves it out).
The merged result is validated as one scenario.

A ``randomize:`` section (``closerange.diagrams.randomize``) gives
distributions over the scenario's fields; ``load_scenario(path, seed=N)``
returns sample N of them (``closerange run SCENARIO --seed N``).
"""

import dataclasses
import difflib
import importlib
import math
from pathlib import Path

import yaml
from pydrake.common.yaml import yaml_load
from pydrake.multibody.parsing import ModelDirective

from closerange.diagrams.keyframes import KeyframeMotion
from closerange.diagrams.randomize import (
    Randomization,
    check_randomization,
    sample_scenario,
)
from closerange.systems.common.config import (
    ConfigError,
    choice,
    load_config,
    require,
    require_positive,
    validate_config,
    yaml_syntax_message,
)
from closerange.systems.perception.fault_injection import FaultConfig

SCENARIO_DIR = Path(__file__).resolve().parent / "scenarios"


@dataclasses.dataclass
class ScenarioBase:
    """Fields every scenario has.

    Attributes:
      diagram: name of the module in ``diagrams/`` that builds it.
      base: the scenario this file builds on: a shipped name or a YAML
        path relative to this file ("" = none); see the module docstring.
      description: one line for ``closerange list``.
      duration: simulated time [s].
      log_period: sampling period [s] of the signals written to log.npz.
      random_seed: seed of every random source (sensor noise), so runs
        are reproducible.
      directives: Drake model directives adding scene objects (props, extra
        robots); add your own with ``add_model`` + ``add_weld``.
      camera_position, camera_target: the Meshcat viewpoint [m, world frame]
        of the replay and the live view.
      randomize: distributions over this scenario's fields and added
        objects (``closerange.diagrams.randomize``); empty: one fixed scene.
      faults: scheduled sensor and robot-signal faults
        (``closerange.systems.perception.fault_injection.FaultConfig``:
        target, kind, start, duration, ...); a diagram applies those whose
        target is one of its ``fault_targets()`` and refuses the others.
      renderer: the render engine ``closerange run`` uses for the sensors:
        ``vtk`` (headless) or ``gl`` (RenderEngineGl on the X display, an
        Xvfb started where DISPLAY is unset; VTK with a one-line note
        where GL cannot start). One engine per process
        (``closerange.systems.perception.render_engine``): library callers
        choose with ``use_render_engine`` before building.
    """

    diagram: str = ""
    base: str = ""
    description: str = ""
    duration: float = 10.0
    log_period: float = 0.01
    random_seed: int = 0
    directives: list[ModelDirective] = dataclasses.field(default_factory=list)
    camera_position: list[float] = dataclasses.field(
        default_factory=lambda: [-2.2, -2.6, 2.0]
    )
    camera_target: list[float] = dataclasses.field(
        default_factory=lambda: [0.5, 0.2, 0.8]
    )
    randomize: Randomization = dataclasses.field(default_factory=Randomization)
    faults: list[FaultConfig] = dataclasses.field(default_factory=list)
    renderer: str = choice("vtk", "gl")

    def fault_targets(self):
        """The sensors and robot signals this diagram can fault (none)."""
        return ()

    def validate(self):
        require(
            bool(self.diagram),
            self,
            "diagram",
            "must name a module in diagrams/",
        )
        require_positive(self, "duration", "log_period")
        for name in ("camera_position", "camera_target"):
            require(
                len(getattr(self, name)) == 3,
                self,
                name,
                "must be [x, y, z] in metres",
            )
        targets = tuple(self.fault_targets())
        for k, fault in enumerate(self.faults):
            if fault.target not in targets:
                raise ConfigError(
                    f"faults[{k}].target = {fault.target!r}: diagram "
                    f"{self.diagram!r} can fault "
                    + (", ".join(map(repr, targets)) or "nothing")
                )


@dataclasses.dataclass
class ScriptedScenario(ScenarioBase):
    """A scenario whose robot and person follow keyframed joint paths.

    Attributes:
      robot_instance: the robot model instance (moves along robot_motion).
      human_instance: the person's model instance (moves along
        human_motion).
      robot_motion, human_motion: keyframed joint trajectories (SI units),
        see ``closerange.diagrams.keyframes``.
    """

    robot_instance: str = "omnirob_lwr"
    human_instance: str = "human"
    robot_motion: KeyframeMotion = dataclasses.field(
        default_factory=KeyframeMotion
    )
    human_motion: KeyframeMotion = dataclasses.field(
        default_factory=KeyframeMotion
    )

    def validate(self):
        super().validate()
        require(
            bool(self.robot_instance),
            self,
            "robot_instance",
            "must name a model instance",
        )


def set_duration(scenario, duration):
    """Overrides ``scenario.duration`` [s] (a command line's --duration);
    ConfigError unless a finite number > 0."""
    if not (
        isinstance(duration, (int, float))
        and math.isfinite(duration)
        and duration > 0
    ):
        raise ConfigError(
            f"duration = {duration!r}: must be a finite number of seconds > 0"
        )
    scenario.duration = float(duration)


def scenario_names():
    """Names of the scenarios shipped in ``diagrams/scenarios``."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml"))


def _unknown_name_message(name):
    close = difflib.get_close_matches(str(name), scenario_names(), n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    return (
        f"not a shipped scenario (`closerange list` shows them) nor a YAML "
        f"file{hint}"
    )


def resolve_scenario_path(name_or_path):
    """A shipped scenario name or a path to a YAML file → Path."""
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml"):
        if path.is_file():
            return path
        raise ConfigError(f"scenario file {str(path)!r}: no such file")
    shipped = SCENARIO_DIR / f"{name_or_path}.yaml"
    if shipped.exists():
        return shipped
    raise ConfigError(
        f"scenario {name_or_path!r}: {_unknown_name_message(name_or_path)}"
    )


def _resolve_base(path, base):
    """The file ``base:`` in ``path`` names (relative to ``path``'s
    folder if it is a YAML path, else a shipped name)."""
    if not isinstance(base, str) or not base:
        raise ConfigError(
            f"{path}: base = {base!r}: must name a shipped scenario or a "
            "YAML file"
        )
    if Path(base).suffix in (".yaml", ".yml"):
        resolved = path.parent / base
        if not resolved.is_file():
            raise ConfigError(
                f"{path}: base = {base!r}: no such file ({resolved})"
            )
        return resolved
    shipped = SCENARIO_DIR / f"{base}.yaml"
    if not shipped.exists():
        raise ConfigError(
            f"{path}: base = {base!r}: {_unknown_name_message(base)}"
        )
    return shipped


def read_scenario_yaml(path):
    """The raw mapping of one scenario file (no schema, no base applied)."""
    try:
        raw = yaml_load(filename=str(path))
    except yaml.YAMLError as e:
        raise ConfigError(yaml_syntax_message(path, e)) from e
    except OSError as e:
        raise ConfigError(f"{path}: cannot read: {e.strerror}") from e
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise ConfigError(
            f"{path}: a scenario is a YAML mapping (key: value), not a "
            f"{type(raw).__name__}"
        )
    return raw


def scenario_chain(path):
    """[(path, raw mapping)] of a scenario file and its bases, the root
    base first."""
    chain = []
    path = Path(path)
    while True:
        if path.resolve() in [p.resolve() for p, _ in chain]:
            cycle = " -> ".join(str(p) for p, _ in [*chain, (path, None)])
            raise ConfigError(
                f"{chain[0][0]}: base: the bases form a cycle: {cycle}"
            )
        raw = read_scenario_yaml(path)
        chain.append((path, raw))
        if raw.get("base", "") == "":  # "" = none, as a dumped Scenario
            break
        path = _resolve_base(path, raw["base"])
    return chain[::-1]


def _chain_diagram(chain):
    """The ``diagram`` the files of a chain name (they must agree)."""
    diagram, named_in = None, None
    for path, raw in chain:
        if "diagram" not in raw:
            continue
        if diagram is not None and raw["diagram"] != diagram:
            raise ConfigError(
                f"{path}: diagram = {raw['diagram']!r} differs from "
                f"{diagram!r} of its base {named_in}"
            )
        diagram, named_in = raw["diagram"], path
    if diagram is None:
        raise ConfigError(
            f"{chain[-1][0]}: a scenario needs a 'diagram:' key (or a "
            "'base:' that has one)"
        )
    return diagram


def diagram_module(name):
    """Imports ``diagrams.<name>``, which must define Scenario and build."""
    if not isinstance(name, str) or not name.isidentifier():
        raise ConfigError(f"diagram = {name!r}: must name a module")
    try:
        module = importlib.import_module(f"closerange.diagrams.{name}")
    except ModuleNotFoundError as e:
        if e.name != f"closerange.diagrams.{name}":
            raise  # the module exists but imports something missing: a bug
        raise ConfigError(
            f"diagram = {name!r}: no module diagrams/{name}.py"
        ) from e
    for attribute in ("Scenario", "build"):
        if not hasattr(module, attribute):
            raise ConfigError(f"diagrams/{name}.py has no {attribute}")
    return module


def load_scenario(name_or_path, seed=None):
    """Loads a scenario by shipped name or YAML path, its ``base:`` chain
    applied; with ``seed``, sample ``seed`` of its ``randomize:`` section.

    Returns (module, scenario): the diagram module and its validated
    Scenario dataclass. Errors are ConfigError naming the file and field."""
    path = resolve_scenario_path(name_or_path)
    chain = scenario_chain(path)
    diagram = _chain_diagram(chain)
    try:
        module = diagram_module(diagram)
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from e
    scenario = module.Scenario()
    for layer_path, _ in chain:
        scenario = load_config(
            module.Scenario,
            filename=str(layer_path),
            defaults=scenario,
            validate=False,
        )
    try:
        validate_config(scenario)
        if not scenario.randomize.is_empty():
            check_randomization(scenario)
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from e
    if seed is None:
        return module, scenario
    if scenario.randomize.is_empty():
        raise ConfigError(
            f"{path}: seed = {seed!r}: the scenario has no randomize: "
            "section to draw from"
        )
    try:
        sample = validate_config(sample_scenario(scenario, seed))
    except ConfigError as e:
        raise ConfigError(f"{path}: sample {seed}: {e}") from e
    return module, sample


def scenario_description(name):
    """The description line of a shipped scenario (without building)."""
    for _, raw in reversed(scenario_chain(resolve_scenario_path(name))):
        if "description" in raw:
            return str(raw["description"])
    return ""


def field_paths_holding(scenario, value, limit=2):
    """Paths (``directives[7].add_weld.child``) of the scenario's fields
    whose value is ``value``, holds it as a ``::`` scoped-name part, or has
    it as a mapping key: to name the field behind a name that failed while
    building. At most ``limit`` paths."""
    found = []

    def matches(item):
        if isinstance(item, str):
            return item == value or value in item.split("::")
        return False

    def walk(item, path):
        if len(found) >= limit:
            return
        if matches(item):
            found.append(path)
        elif dataclasses.is_dataclass(item) and not isinstance(item, type):
            for f in dataclasses.fields(item):
                walk(getattr(item, f.name), f"{path}.{f.name}")
        elif hasattr(type(item), "__fields__"):  # pydrake schema structs
            for f in type(item).__fields__:
                walk(getattr(item, f.name), f"{path}.{f.name}")
        elif isinstance(item, (list, tuple)):
            for i, element in enumerate(item):
                walk(element, f"{path}[{i}]")
        elif isinstance(item, dict):
            for key, element in item.items():
                if key == value:
                    found.append(f"{path}.{key}")
                else:
                    walk(element, f"{path}.{key}")

    walk(scenario, "")
    return [p.lstrip(".") for p in found[:limit]]
