"""Scenarios: YAML files that say which diagram to build and how.

Every diagram module ``diagrams/<name>.py`` defines ``Scenario``, a dataclass
deriving from :class:`ScenarioBase`, and ``build(scenario, meshcat)``. A YAML
scenario names its module with ``diagram: <name>``; the rest of the file is
loaded into that module's ``Scenario`` with Drake's ``yaml_load_typed`` (the
pattern of Drake's hardware_sim), so unknown keys fail naming the key. Scene
objects are standard Drake ``ModelDirective`` entries under ``directives``.
"""

import dataclasses
import importlib
from pathlib import Path

from pydrake.common.yaml import yaml_load
from pydrake.multibody.parsing import ModelDirective

from closerange.diagrams.keyframes import KeyframeMotion
from closerange.systems.common.config import ConfigError, load_config, require
from closerange.systems.perception.fault_injection import FaultConfig

SCENARIO_DIR = Path(__file__).resolve().parent / "scenarios"


@dataclasses.dataclass
class ScenarioBase:
    """Fields every scenario has.

    Attributes:
      diagram: name of the module in ``diagrams/`` that builds it.
      description: one line for ``closerange list``.
      duration: simulated time [s].
      log_period: sampling period [s] of the signals written to log.npz.
      random_seed: seed of every random source (sensor noise), so runs
        are reproducible.
      directives: Drake model directives adding scene objects (props, extra
        robots); add your own with ``add_model`` + ``add_weld``.
      camera_position, camera_target: the Meshcat viewpoint [m, world frame]
        of the replay and the live view.
      faults: scheduled sensor and robot-signal faults
        (``closerange.systems.perception.fault_injection.FaultConfig``:
        target, kind, start, duration, ...); a diagram applies those whose
        target is one of its ``fault_targets()`` and refuses the others.
    """

    diagram: str = ""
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
    faults: list[FaultConfig] = dataclasses.field(default_factory=list)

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
        require(self.duration > 0, self, "duration", "must be > 0 s")
        require(self.log_period > 0, self, "log_period", "must be > 0 s")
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


def scenario_names():
    """Names of the scenarios shipped in ``diagrams/scenarios``."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml"))


def resolve_scenario_path(name_or_path):
    """A shipped scenario name or a path to a YAML file → Path."""
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml") and path.exists():
        return path
    shipped = SCENARIO_DIR / f"{name_or_path}.yaml"
    if shipped.exists():
        return shipped
    raise ConfigError(
        f"scenario {name_or_path!r}: neither a YAML file nor one of "
        f"{scenario_names()}"
    )


def diagram_module(name):
    """Imports ``diagrams.<name>``, which must define Scenario and build."""
    try:
        module = importlib.import_module(f"closerange.diagrams.{name}")
    except ModuleNotFoundError as e:
        raise ConfigError(
            f"diagram = {name!r}: no module diagrams/{name}.py"
        ) from e
    for attribute in ("Scenario", "build"):
        if not hasattr(module, attribute):
            raise ConfigError(f"diagrams/{name}.py has no {attribute}")
    return module


def load_scenario(name_or_path):
    """Loads a scenario by shipped name or YAML path.

    Returns (module, scenario): the diagram module and its validated
    Scenario dataclass."""
    path = resolve_scenario_path(name_or_path)
    raw = yaml_load(filename=str(path))
    if not isinstance(raw, dict) or "diagram" not in raw:
        raise ConfigError(f"{path}: a scenario needs a 'diagram:' key")
    module = diagram_module(raw["diagram"])
    scenario = load_config(module.Scenario, filename=str(path))
    return module, scenario


def scenario_description(name):
    """The description line of a shipped scenario (without building)."""
    raw = yaml_load(filename=str(resolve_scenario_path(name)))
    return raw.get("description", "") if isinstance(raw, dict) else ""
