"""Body regions and the power and force limiting speed (ISO/TS 15066 Annex A).

Sources of the numbers (every value of :data:`ISO_TS_15066_BODY_REGIONS`):

* ``quasi_static_force`` [N]: ISO/TS 15066:2016, Annex A, Table A.2,
  "maximum permissible force, quasi-static contact" per body region.
* ``transient_force`` [N]: Table A.2's transient force multiplier (2 for
  every region but the skull/forehead and the face, for which Table A.2
  gives no transient value: transient contact with the head is not
  permitted, so 0 N here) times the quasi-static force.
* ``spring_constant`` [N/m]: Table A.3, "effective spring constant" K
  [N/mm] per region, times 1000.
* ``effective_mass`` [kg]: Table A.3, "effective mass" m_H per region.

The standard is not public; the values were checked against published
reproductions of Tables A.2/A.3 (the lists in ``docs/supervisor.md``
name them). Force is the only limit applied here: the pressure limits of
Table A.2 need the contact area, which the supervisor does not know.

The energy transfer model (ISO/TS 15066 A.3.2 and A.3.3): a transient
contact transfers E = ½ μ v_rel² into the region's spring, whose energy at
force F is F² / (2 k), so the largest relative speed is

    v_max = F_max / sqrt(μ k),   μ = (1/m_H + 1/m_R)⁻¹,

with m_R the robot's effective mass along the contact direction.
"""

import dataclasses
import math

import numpy as np

from closerange.systems.common.config import (
    ConfigError,
    require,
    require_non_negative,
)


@dataclasses.dataclass
class BodyRegion:
    """One body region's biomechanical limits (SI units).

    name: identifier (``hand_finger``, ...).
    quasi_static_force: [N] largest force of a quasi-static (clamping)
      contact.
    transient_force: [N] largest force of a transient contact (0: no
      transient contact permitted).
    spring_constant: [N/m] effective spring constant k.
    effective_mass: [kg] effective mass m_H.
    """

    name: str = "hand_finger"
    quasi_static_force: float = 140.0
    transient_force: float = 280.0
    spring_constant: float = 75e3
    effective_mass: float = 0.6

    def validate(self):
        require(
            isinstance(self.name, str) and self.name.isidentifier(),
            self,
            "name",
            "must be a non-empty identifier",
        )
        require_non_negative(self, "quasi_static_force", "transient_force")
        for name in ("spring_constant", "effective_mass"):
            value = getattr(self, name)
            require(
                isinstance(value, (int, float))
                and math.isfinite(value)
                and value > 0,
                self,
                name,
                "must be a finite number > 0",
            )


def _region(name, quasi_static_n, transient_multiplier, k_n_per_mm, m_kg):
    return BodyRegion(
        name=name,
        quasi_static_force=float(quasi_static_n),
        transient_force=float(quasi_static_n * transient_multiplier),
        spring_constant=k_n_per_mm * 1e3,
        effective_mass=float(m_kg),
    )


#: ISO/TS 15066:2016 Tables A.2 (force F, transient multiplier) and A.3
#: (spring constant K [N/mm], effective mass m_H [kg]).
ISO_TS_15066_BODY_REGIONS = (
    _region("skull_forehead", 130, 0, 150, 4.4),
    _region("face", 65, 0, 75, 4.4),
    _region("neck", 150, 2, 50, 1.2),
    _region("back_shoulders", 210, 2, 35, 40),
    _region("chest", 140, 2, 25, 40),
    _region("abdomen", 110, 2, 10, 40),
    _region("pelvis", 180, 2, 25, 40),
    _region("upper_arm_elbow", 150, 2, 30, 3),
    _region("lower_arm_wrist", 160, 2, 40, 2),
    _region("hand_finger", 140, 2, 75, 0.6),
    _region("thigh_knee", 220, 2, 50, 75),
    _region("lower_leg", 130, 2, 60, 75),
)


def default_body_regions():
    """A fresh copy of the ISO/TS 15066 table (a config default)."""
    return [dataclasses.replace(r) for r in ISO_TS_15066_BODY_REGIONS]


class RegionTable:
    """The regions as arrays (the supervisor's kernel evaluates v_max of
    every region at each step)."""

    def __init__(self, regions):
        self.names = tuple(r.name for r in regions)
        self.transient_force = np.array([r.transient_force for r in regions])
        self.quasi_static_force = np.array(
            [r.quasi_static_force for r in regions]
        )
        self.spring_constant = np.array([r.spring_constant for r in regions])
        self.inverse_mass = 1.0 / np.array([r.effective_mass for r in regions])

    def index(self, name):
        return self.names.index(name)


#: The ISO/TS 15066 region of each collision geometry of closerange's human
#: model (``models/human``). Where one geometry spans several regions it
#: takes the most restrictive (lowest v_max) of them: the head sphere is
#: the face, a leg capsule (hip to floor) the lower leg.
HUMAN_MODEL_GEOMETRY_REGIONS = {
    "head": "face",
    "neck": "neck",
    "chest": "chest",
    "pelvis": "pelvis",
    "leg_left": "lower_leg",
    "leg_right": "lower_leg",
    "shoulder": "back_shoulders",
    "upper_arm": "upper_arm_elbow",
    "lower_arm": "lower_arm_wrist",
    "hand": "hand_finger",
}


@dataclasses.dataclass
class HumanRegionMap:
    """Which body region each collision geometry of a person is.

    human_instance: the person's model instance.
    geometry_regions: collision geometry name (the SDFormat ``<collision>``
      name, without the model scope) → region name of the region table.
      Every collision geometry of the person must be named: a geometry
      without a region would be a contact nobody judges.
    """

    human_instance: str = "human"
    geometry_regions: dict[str, str] = dataclasses.field(
        default_factory=lambda: dict(HUMAN_MODEL_GEOMETRY_REGIONS)
    )

    def validate(self):
        require(
            bool(self.human_instance),
            self,
            "human_instance",
            "must name a model instance",
        )


def geometry_regions(plant, inspector, region_map, region_names):
    """{GeometryId: region index} of every collision geometry of the
    person (``region_map.human_instance``), by ``region_names`` (the region
    table's order). Raises ConfigError naming a geometry without a region
    or a region that is not in the table."""
    if not plant.HasModelInstanceNamed(region_map.human_instance):
        raise ConfigError(
            f"HumanRegionMap.human_instance = "
            f"{region_map.human_instance!r}: no such model instance"
        )
    instance = plant.GetModelInstanceByName(region_map.human_instance)
    regions = {}
    for body_index in plant.GetBodyIndices(instance):
        body = plant.get_body(body_index)
        for gid in plant.GetCollisionGeometriesForBody(body):
            name = inspector.GetName(gid).split("::")[-1]
            region = region_map.geometry_regions.get(name)
            if region is None:
                raise ConfigError(
                    f"HumanRegionMap.geometry_regions: no region for the "
                    f"collision geometry {name!r} of body {body.name()!r}"
                )
            if region not in region_names:
                raise ConfigError(
                    f"HumanRegionMap.geometry_regions[{name!r}] = "
                    f"{region!r}: not a region of the table "
                    f"({', '.join(region_names)})"
                )
            regions[gid] = region_names.index(region)
    if not regions:
        raise ConfigError(
            f"HumanRegionMap.human_instance = "
            f"{region_map.human_instance!r}: has no collision geometry"
        )
    return regions
