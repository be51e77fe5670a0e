import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import DiagramBuilder

from closerange.systems.common.config import ConfigError, load_config
from closerange.systems.skin.proximity_skin import (
    ROLE_DETECTOR,
    ROLE_EMITTER,
    ROLE_FORCE,
    ProximitySkin,
    ProximitySkinConfig,
    force_from_penetration,
    proximity_voltage,
)
from tests.reference.skin_point_queries import SkinByPointQueries

R_SUPPORT = 0.06  # cylinder radius [m]
R_HAND = 0.04  # the "hand" sphere radius [m]


def taxel_angle(element):
    return 2 * np.pi * element / 7


def taxel_height(module):
    return -0.15 + 0.05 * module


def skinbot_sdf():
    frames = []
    for m in range(7):
        for e in range(7):
            phi = taxel_angle(e)
            frames.append(
                f'<frame name="taxel_{m}_{e}" attached_to="support">'
                f"<pose>{R_SUPPORT * np.cos(phi)} {R_SUPPORT * np.sin(phi)} "
                f"{taxel_height(m)} 0 {np.pi / 2} {phi}</pose></frame>"
            )
    return f"""<?xml version="1.0"?>
<sdf version="1.9"><model name="skinbot">
  <link name="support">
    <collision name="c"><geometry><cylinder><radius>{R_SUPPORT}</radius>
      <length>0.35</length></cylinder></geometry></collision>
  </link>
  {"".join(frames)}
</model></sdf>"""


HAND_SDF = f"""<?xml version="1.0"?>
<sdf version="1.9"><model name="hand">
  <link name="palm">
    <collision name="c"><geometry><sphere><radius>{R_HAND}</radius>
    </sphere></geometry></collision>
  </link>
</model></sdf>"""


BLOCK_SDF = """<?xml version="1.0"?>
<sdf version="1.9"><model name="block">
  <link name="block">
    <collision name="c"><geometry><box><size>0.09 0.03 0.18</size></box>
    </geometry></collision>
  </link>
</model></sdf>"""


def make_scene(config, with_block=False):
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    parser = Parser(plant)
    (robot,) = parser.AddModelsFromString(skinbot_sdf(), "sdf")
    parser.AddModelsFromString(HAND_SDF, "sdf")
    if with_block:
        parser.AddModelsFromString(BLOCK_SDF, "sdf")
    plant.WeldFrames(
        plant.world_frame(),
        plant.GetFrameByName("support", robot),
        RigidTransform([0.3, -0.2, 0.8]),
    )
    plant.Finalize()
    skin = builder.AddSystem(ProximitySkin(plant, config, robot))
    builder.Connect(
        scene_graph.get_query_output_port(), skin.GetInputPort("query_object")
    )
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    return diagram, plant, skin, context


def place_hand(plant, context, p_W):
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.SetFreeBodyPose(
        plant_context, plant.GetBodyByName("palm"), RigidTransform(p_W)
    )


def sample(skin, context, step=0):
    context.SetTime(step * skin._config.period)
    skin_context = skin.GetMyMutableContextFromRoot(context)
    state = skin.AllocateDiscreteVariables()
    skin.CalcForcedDiscreteVariableUpdate(skin_context, state)
    skin_context.SetDiscreteState(state.get_vector().value().copy())
    return {
        name: skin.GetOutputPort(name).Eval(skin_context).copy()
        for name in (
            "adc_counts",
            "element_voltages",
            "element_distance",
            "contact_force",
        )
    }


def taxel_W(m, e):
    phi = taxel_angle(e)
    p = np.array([0.3, -0.2, 0.8]) + [
        R_SUPPORT * np.cos(phi),
        R_SUPPORT * np.sin(phi),
        taxel_height(m),
    ]
    return p, np.array([np.cos(phi), np.sin(phi), 0.0])


def proximity_point_W(emitter, detector):
    pe, ne = taxel_W(*divmod(emitter, 7))
    pd, nd = taxel_W(*divmod(detector, 7))
    n = ne + nd
    return 0.5 * (pe + pd), n / np.linalg.norm(n)


def test_layout_is_the_seeds_example():
    config = ProximitySkinConfig(noise_std=0.0)
    _, _, skin, _ = make_scene(config)
    roles = skin.element_roles
    assert np.sum(roles == ROLE_FORCE) == 39
    assert np.sum(roles == ROLE_EMITTER) == 5
    assert np.sum(roles == ROLE_DETECTOR) == 5
    assert len(skin.detector_indices) + len(skin.force_indices) == 44


def test_nothing_near_reads_dark_and_rest():
    config = ProximitySkinConfig(noise_std=0.0)
    diagram, plant, skin, context = make_scene(config)
    place_hand(plant, context, [5.0, 5.0, 5.0])
    out = sample(skin, context)
    # The support cylinder itself (distance 0 to every taxel) is ignored.
    assert np.all(out["adc_counts"][skin.detector_indices] == 0)
    rest_counts = round(config.force_rest_voltage / 5.0 * 1023)
    assert np.all(out["adc_counts"][skin.force_indices] == rest_counts)
    assert np.all(out["contact_force"] == 0)


@pytest.mark.parametrize("distance", [0.01, 0.02, 0.035, 0.05, 0.08])
@pytest.mark.parametrize("off_axis_deg", [0.0, 30.0, 70.0])
def test_proximity_signal_inverse_square_and_field_of_view(
    distance, off_axis_deg
):
    config = ProximitySkinConfig(noise_std=0.0)
    diagram, plant, skin, context = make_scene(config)
    emitter, detector = config.proximity_pairs[2]
    p_Q, n = proximity_point_W(emitter, detector)
    # Tilt the direction about the cylinder axis (z): stays off the support.
    a = np.radians(off_axis_deg)
    c, s = np.cos(a), np.sin(a)
    u = np.array([c * n[0] - s * n[1], s * n[0] + c * n[1], 0.0])
    place_hand(plant, context, p_Q + u * (distance + R_HAND))
    out = sample(skin, context)
    # Analytic: sphere's nearest point is along u, at `distance`.
    k = config.detection_voltage * 0.05**2
    expected_v = k * np.cos(a) / distance**2 if off_axis_deg <= 60 else 0.0
    expected_v = min(expected_v, 5.0)
    assert out["element_voltages"][detector] == pytest.approx(
        expected_v, rel=1e-9, abs=1e-12
    )
    # Quantisation: within half an LSB (plus rounding slack at x.5).
    assert (
        abs(out["adc_counts"][detector] - expected_v / 5.0 * 1023)
        <= 0.5 + 1e-6
    )
    if off_axis_deg <= 60:
        assert out["element_distance"][detector] == pytest.approx(
            distance, abs=1e-9
        )
    # Detection range: 5 cm on-axis gives the detection voltage.
    if distance == 0.05 and off_axis_deg == 0:
        assert out["element_voltages"][detector] == pytest.approx(0.10)


def test_reflectivity_scales_the_signal():
    base = ProximitySkinConfig(noise_std=0.0)
    dark = ProximitySkinConfig(noise_std=0.0, reflectivity={"palm": 0.3})
    emitter, detector = base.proximity_pairs[0]
    p_Q, n = proximity_point_W(emitter, detector)
    voltages = []
    for config in (base, dark):
        diagram, plant, skin, context = make_scene(config)
        place_hand(plant, context, p_Q + n * (0.03 + R_HAND))
        voltages.append(sample(skin, context)["element_voltages"][detector])
    assert voltages[1] == pytest.approx(0.3 * voltages[0], rel=1e-12)


@pytest.mark.parametrize("penetration_mm", [0.5, 1.5, 2.9, 5.0])
def test_force_from_penetration_of_the_silicone(penetration_mm):
    config = ProximitySkinConfig(noise_std=0.0)
    diagram, plant, skin, context = make_scene(config)
    element = int(skin.force_indices[20])
    p_T, n = taxel_W(*divmod(element, 7))
    delta = penetration_mm * 1e-3
    place_hand(plant, context, p_T + n * (R_HAND - delta))
    out = sample(skin, context)
    # Linear pad, compression saturating at the 3 mm layer thickness.
    expected_force = 2000.0 * min(delta, 3e-3)
    assert out["contact_force"][element] == pytest.approx(
        expected_force, rel=1e-6
    )
    assert out["element_voltages"][element] == pytest.approx(
        0.5 + 0.5 * expected_force, rel=1e-6
    )
    # Only that element is pressed (neighbours are ≥ 5 cm away).
    others = np.delete(out["contact_force"], element)
    assert np.all(others == 0)


def test_noise_is_seeded_with_configured_std():
    config = ProximitySkinConfig(noise_std=0.02, random_seed=5)
    diagram, plant, skin, context = make_scene(config)
    place_hand(plant, context, [5.0, 5.0, 5.0])
    counts = np.array(
        [sample(skin, context, step)["adc_counts"] for step in range(200)]
    )
    force_counts = counts[:, skin.force_indices]
    # Std of round(x·1023/5) for x ~ N(0.5, σ): σ·1023/5 combined with the
    # uniform rounding error (1/12 count²). 7800 samples: the sample std is
    # within ~1 % (1/sqrt(2n)); 4 % is a 5σ bound.
    expected = np.sqrt((0.02 * 1023 / 5) ** 2 + 1 / 12)
    assert np.std(force_counts) == pytest.approx(expected, rel=0.04)
    again = np.array(
        [sample(skin, context, step)["adc_counts"] for step in range(3)]
    )
    assert np.array_equal(again, counts[:3])
    other = ProximitySkinConfig(noise_std=0.02, random_seed=6)
    _, plant2, skin2, context2 = make_scene(other)
    place_hand(plant2, context2, [5.0, 5.0, 5.0])
    assert not np.array_equal(
        sample(skin2, context2, 0)["adc_counts"], counts[0]
    )


def test_vectorised_measurement_matches_drake_point_queries():
    from pydrake.math import RollPitchYaw

    config = ProximitySkinConfig(noise_std=0.0)
    diagram, plant, skin, context = make_scene(config, with_block=True)
    by_point_queries = SkinByPointQueries(
        plant, config, plant.GetModelInstanceByName("skinbot")
    )
    rng = np.random.default_rng(8)
    centre = np.array([0.3, -0.2, 0.8])
    plant_context = plant.GetMyMutableContextFromRoot(context)
    compared = touched = 0
    for _ in range(40):
        # Hand sphere and a box near the support (some touching it).
        for body in ("palm", "block"):
            direction = rng.normal(size=3)
            direction[2] = 0
            direction /= np.linalg.norm(direction)
            p = (
                centre
                + direction * rng.uniform(0.07, 0.2)
                + [0, 0, rng.uniform(-0.15, 0.15)]
            )
            plant.SetFreeBodyPose(
                plant_context,
                plant.GetBodyByName(body),
                RigidTransform(RollPitchYaw(rng.uniform(-3, 3, 3)), p),
            )
        skin_context = skin.GetMyContextFromRoot(context)
        query = skin.GetInputPort("query_object").Eval(skin_context)
        fast = skin.measure(query)
        reference = by_point_queries.measure(query)
        for a, b in zip(fast, reference):
            # Same geometry in double precision (1e-9 V, m, N).
            assert np.allclose(a, b, atol=1e-9, equal_nan=True)
        compared += np.count_nonzero(np.isfinite(reference[1]))
        touched += np.count_nonzero(reference[2] > 0)
    assert compared > 100  # obstacles were in range, not all "far"
    assert touched > 0  # and some pressed force elements


def test_vectorised_models_match_formulas():
    config = ProximitySkinConfig()
    d = np.array([0.0, 0.01, 0.05, np.inf])
    v = proximity_voltage(d, np.ones(4), np.ones(4), config)
    assert v[0] == 5.0 and v[3] == 0.0
    assert v[2] == pytest.approx(0.1)
    assert v[1] == pytest.approx(2.5)
    assert np.allclose(
        force_from_penetration(np.array([-1e-3, 1e-3, 1e-2]), config),
        [0.0, 2.0, 6.0],
    )


def test_config_errors():
    with pytest.raises(ConfigError, match="proximity_pairs"):
        load_config(
            ProximitySkinConfig, data="proximity_pairs: [[0, 1], [1, 2]]"
        )
    with pytest.raises(ConfigError, match="proximity_pairs"):
        load_config(ProximitySkinConfig, data="proximity_pairs: [[0, 49]]")
    with pytest.raises(ConfigError, match="field_of_view"):
        load_config(
            ProximitySkinConfig, data="field_of_view_half_angle_deg: 120"
        )
    with pytest.raises(ConfigError, match="reflectivity"):
        make_scene(ProximitySkinConfig(reflectivity={"no_such_body": 0.5}))
    with pytest.raises(ConfigError, match="taxel_frame_format"):
        make_scene(
            ProximitySkinConfig(taxel_frame_format="t_{module}{element}")
        )


def test_seeded_gaussian_is_standard_normal_and_independent():
    from scipy import stats

    from closerange.systems.skin.proximity_skin import seeded_gaussian

    samples = np.array([seeded_gaussian(7, k, 49) for k in range(4000)])
    x = samples.ravel()
    n = x.size
    # KS distance below the 1 % critical value 1.63/sqrt(n); mean and std
    # within 4 standard errors.
    assert stats.kstest(x, "norm").statistic < 1.63 / np.sqrt(n)
    assert abs(x.mean()) < 4 / np.sqrt(n)
    assert abs(x.std() - 1) < 4 / np.sqrt(2 * n)
    # Consecutive samples, neighbouring elements and other seeds are
    # uncorrelated (|r| < 4/sqrt(n)).
    bound = 4 / np.sqrt(samples[1:].size)
    assert (
        abs(np.corrcoef(samples[:-1].ravel(), samples[1:].ravel())[0, 1])
        < bound
    )
    assert abs(np.corrcoef(samples[:, 0], samples[:, 1])[0, 1]) < 4 / np.sqrt(
        len(samples)
    )
    other = np.array([seeded_gaussian(8, k, 49) for k in range(4000)])
    assert abs(np.corrcoef(samples.ravel(), other.ravel())[0, 1]) < bound
    assert np.array_equal(seeded_gaussian(7, 12, 49), samples[12])
