"""Randomized scenarios (closerange.diagrams.randomize): a sample is fixed
by (scenario, seed); each distribution draws what it says (checked against
scipy's distributions with a Kolmogorov–Smirnov test over many seeds);
field paths, expressions and objects, and their errors.

References: scipy.stats for the distributions (the truncated normal's CDF
written out from the normal's), Drake's parser for the generated objects'
geometry, hand-written expectations for paths.
"""

import math
import textwrap

import numpy as np
import pytest
from pydrake.common.yaml import yaml_dump_typed
from pydrake.geometry import Box, Cylinder, Role, Sphere
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import DiagramBuilder
from scipy import stats

from closerange.diagrams.randomize import (
    parse_path,
    resolve_paths,
    sample_scenario,
    sample_values,
)
from closerange.diagrams.scenario import load_scenario
from closerange.diagrams.scene import load_directives
from closerange.systems.common.config import ConfigError

BASE = "base: walkby_demo\n"


def write(tmp_path, text, name="random.yaml"):
    path = tmp_path / name
    path.write_text(BASE + textwrap.dedent(text))
    return path


def test_a_sample_is_fixed_by_scenario_and_seed(tmp_path):
    path = write(
        tmp_path,
        """
        randomize:
          variables:
            x: {uniform: [-1, 1]}
          fields:
            human_motion.keyframes[1].positions.human_x: {expr: x}
            random_seed: {integers: [0, 1000]}
        """,
    )
    dumps = [yaml_dump_typed(load_scenario(path, seed=5)[1]) for _ in "ab"]
    assert dumps[0] == dumps[1]
    other = yaml_dump_typed(load_scenario(path, seed=6)[1])
    assert other != dumps[0]
    # The sample is a concrete scene: its randomize section is empty.
    assert load_scenario(path, seed=5)[1].randomize.is_empty()


def test_adding_an_entry_keeps_the_other_draws(tmp_path):
    one = write(
        tmp_path,
        """
        randomize:
          fields:
            human_motion.keyframes[1].positions.human_x: {uniform: [0, 1]}
        """,
        "one.yaml",
    )
    two = write(
        tmp_path,
        """
        randomize:
          variables:
            unused: {normal: [0, 1]}
          fields:
            random_seed: {integers: [0, 9]}
            human_motion.keyframes[1].positions.human_x: {uniform: [0, 1]}
        """,
        "two.yaml",
    )
    key = "human_motion.keyframes[1].positions.human_x"
    for seed in range(5):
        a = sample_values(load_scenario(one)[1], seed)[key]
        b = sample_values(load_scenario(two)[1], seed)[key]
        assert a == b


def draws(tmp_path, spec, n=2000):
    path = write(
        tmp_path,
        f"""
        randomize:
          variables:
            v: {spec}
        """,
        f"d{abs(hash(spec))}.yaml",
    )
    scenario = load_scenario(path)[1]
    return np.array([sample_values(scenario, s)["v"] for s in range(n)])


def test_distributions_against_scipy(tmp_path):
    # Over 2000 seeds each draw is a sample of its distribution: a KS test
    # against scipy's CDF at the 0.1 % level (seeds are fixed: no flakes).
    u = draws(tmp_path, "{uniform: [0.3, 1.6]}")
    assert u.min() >= 0.3 and u.max() <= 1.6
    assert stats.kstest(u, stats.uniform(0.3, 1.3).cdf).pvalue > 1e-3

    n = draws(tmp_path, "{normal: [1.0, 0.5]}")
    assert stats.kstest(n, stats.norm(1.0, 0.5).cdf).pvalue > 1e-3

    lo, hi = 0.6, 1.8
    t = draws(tmp_path, f"{{normal: [1.0, 0.5], bounds: [{lo}, {hi}]}}")
    assert t.min() >= lo and t.max() <= hi
    base = stats.norm(1.0, 0.5)

    def truncated_cdf(x):
        return (base.cdf(x) - base.cdf(lo)) / (base.cdf(hi) - base.cdf(lo))

    assert stats.kstest(t, truncated_cdf).pvalue > 1e-3

    i = draws(tmp_path, "{integers: [2, 5]}")
    assert set(i) == {2, 3, 4, 5}  # both ends included
    counts = np.bincount(i.astype(int))[2:]
    assert stats.chisquare(counts).pvalue > 1e-3

    c = draws(tmp_path, "{choice: [0.5, 7, 9]}", n=600)
    assert set(c) == {0.5, 7.0, 9.0}
    assert stats.chisquare(np.unique(c, return_counts=True)[1]).pvalue > 1e-3


def test_expressions_are_evaluated_in_dependency_order(tmp_path):
    path = write(
        tmp_path,
        """
        randomize:
          variables:
            t_walk: {expr: "hypot(x1 - x0, 0.5) / speed"}
            speed: {uniform: [0.5, 1.6]}
            x0: {value: -1.0}
            x1: {uniform: [0.2, 0.4]}
            side: {expr: "1 if x1 > 0.3 else -1"}
          fields:
            human_motion.keyframes[1].time: {expr: t_walk}
        """,
    )
    scenario = load_scenario(path)[1]
    for seed in range(10):
        v = sample_values(scenario, seed)
        assert v["t_walk"] == pytest.approx(
            math.hypot(v["x1"] - v["x0"], 0.5) / v["speed"], rel=1e-12
        )
        assert v["side"] == (1 if v["x1"] > 0.3 else -1)
        assert v["human_motion.keyframes[1].time"] == v["t_walk"]


@pytest.mark.parametrize(
    "spec, message",
    [
        ("{expr: 'y + 1'}", "unknown name 'y'"),
        ("{expr: 'spam(1)'}", "unknown function 'spam'"),
        ("{expr: \"__import__('os')\"}", "unknown function '__import__'"),
        ("{expr: 'x.real'}", "Attribute is not allowed"),
        ("{expr: '[1, 2][0]'}", "is not allowed"),
        ("{expr: 'lambda: 1'}", "Lambda is not allowed"),
        ("{uniform: [2, 1]}", "low <= high"),
        ("{normal: [0, -1]}", "std >= 0"),
        ("{uniform: [0, 1], normal: [0, 1]}", "this one sets uniform, normal"),
        ("{bounds: [0, 1], uniform: [0, 1]}", "goes with normal"),
        ("{}", "needs a distribution"),
    ],
)
def test_bad_distributions_fail_at_load_naming_them(tmp_path, spec, message):
    path = write(
        tmp_path,
        f"""
        randomize:
          variables:
            x: {spec}
        """,
    )
    with pytest.raises(ConfigError, match=message.replace("(", r"\(")):
        load_scenario(path)


def test_a_cycle_and_a_failing_draw_name_the_entry(tmp_path):
    path = write(
        tmp_path,
        """
        randomize:
          variables:
            a: {expr: "b + 1"}
            b: {expr: "a * 2"}
        """,
    )
    with pytest.raises(ConfigError, match="a cycle: a -> b -> a"):
        load_scenario(path, seed=0)
    path = write(
        tmp_path,
        """
        randomize:
          fields:
            human_motion.keyframes[1].time: {expr: "1 / 0"}
        """,
    )
    with pytest.raises(ConfigError, match="keyframes.1..time.*division"):
        load_scenario(path, seed=0)


def test_field_paths():
    assert parse_path("a.b[2].c[*][k.x=v 1]") == [
        ("attr", "a"),
        ("attr", "b"),
        ("index", 2),
        ("attr", "c"),
        ("all", None),
        ("match", ("k.x", "v 1")),
    ]
    for bad in ("", ".a", "a[", "a[x]", "a..b", "a-b"):
        with pytest.raises(ConfigError, match="field path"):
            parse_path(bad)


def test_paths_address_fields_items_and_keys(tmp_path):
    path = write(
        tmp_path,
        """
        randomize:
          fields:
            directives[add_weld.child=table::table].add_weld.X_PC.translation[1]:
              {value: -0.5}
            human_motion.keyframes[*].positions.elbow_r: {uniform: [0, 1]}
            random_seed: {value: 7}
        """,
    )
    scenario = load_scenario(path)[1]
    sample = sample_scenario(scenario, 3)
    weld = [
        d.add_weld
        for d in sample.directives
        if d.add_weld and d.add_weld.child == "table::table"
    ][0]
    assert weld.X_PC.translation[1] == -0.5
    # [*]: every keyframe gets the joint (a new key of the mapping), each
    # with its own draw.
    elbows = [k.positions["elbow_r"] for k in sample.human_motion.keyframes]
    assert len(elbows) == len(scenario.human_motion.keyframes)
    assert len(set(elbows)) == len(elbows)
    # An integer field stays an integer.
    assert sample.random_seed == 7 and isinstance(sample.random_seed, int)
    assert len(resolve_paths(scenario, "human_motion.keyframes[*].time")) > 1


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("no_such_field", "{value: 1}", "has no field 'no_such_field'"),
        ("human_motion.keyframes[99].time", "{value: 1}", "index 99 outside"),
        ("directives[name=x].add_model", "{value: 1}", "no item with name"),
        ("random_seed", "{value: 1.5}", "holds an integer"),
        ("human_motion", "{value: 1}", "randomize addresses numbers"),
        ("description[0]", "{value: 1}", "needs a list"),
    ],
)
def test_bad_paths_name_the_path(tmp_path, field, value, message):
    path = write(
        tmp_path,
        f"""
        randomize:
          fields:
            {field}: {value}
        """,
    )
    with pytest.raises(ConfigError, match=message):
        load_scenario(path, seed=0)


def test_objects_are_drakes_shapes_where_drawn(tmp_path, monkeypatch):
    monkeypatch.setenv("CLOSERANGE_OBJECT_DIR", str(tmp_path / "objects"))
    path = write(
        tmp_path,
        """
        randomize:
          objects:
          - name: thing
            count: {integers: [2, 3]}
            variables:
              r: {uniform: [1.0, 2.0]}
            shapes: [box, cylinder, sphere]
            size: [{uniform: [0.1, 0.3]}, {uniform: [0.1, 0.3]},
                   {uniform: [0.1, 0.3]}]
            position: [{expr: "r"}, {expr: "-r"}, {uniform: [0.0, 0.5]}]
            yaw_deg: {uniform: [0, 90]}
        """,
    )
    scenario = load_scenario(path)[1]
    for seed in range(4):
        sample = sample_scenario(scenario, seed)
        values = sample_values(scenario, seed)
        count = values["objects.thing.count"]
        assert count in (2, 3)
        builder = DiagramBuilder()
        plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
        load_directives(plant, sample.directives)
        plant.Finalize()
        inspector = scene_graph.model_inspector()
        context = plant.CreateDefaultContext()
        for k in range(count):
            item = f"objects.thing[{k}]"
            body = plant.GetBodyByName(
                "body", plant.GetModelInstanceByName(f"thing_{k}")
            )
            (geometry,) = plant.GetCollisionGeometriesForBody(body)
            shape = inspector.GetShape(geometry)
            size = values[f"{item}.size"]
            kind = values[f"{item}.shape"]
            if kind == "box":
                assert isinstance(shape, Box)
                np.testing.assert_allclose(
                    [shape.width(), shape.depth(), shape.height()],
                    size,
                    rtol=1e-5,
                )
                height = size[2]
            elif kind == "cylinder":
                assert isinstance(shape, Cylinder)
                np.testing.assert_allclose(
                    [shape.radius(), shape.length()], size[:2], rtol=1e-5
                )
                height = size[1]
            else:
                assert isinstance(shape, Sphere)
                assert shape.radius() == pytest.approx(size[0], rel=1e-5)
                height = 2 * size[0]
            # The bottom centre sits at the drawn position, turned by yaw
            # about z.
            X_WG = plant.EvalBodyPoseInWorld(context, body) @ (
                inspector.GetPoseInFrame(geometry)
            )
            position = values[f"{item}.position"]
            np.testing.assert_allclose(
                X_WG.translation(),
                [position[0], position[1], position[2] + height / 2],
                atol=1e-5,
            )
            assert position[0] == -position[1]  # r shared within the item
            yaw = X_WG.rotation().ToRollPitchYaw().yaw_angle()
            assert math.degrees(yaw) == pytest.approx(
                values[f"{item}.yaw_deg"], abs=1e-6
            )
            assert inspector.GetProperties(geometry, Role.kProximity)


def test_objects_are_added_to_list_fields(tmp_path, monkeypatch):
    monkeypatch.setenv("CLOSERANGE_OBJECT_DIR", str(tmp_path / "objects"))
    path = tmp_path / "monitor.yaml"
    path.write_text(
        textwrap.dedent(
            """
            base: close_range_monitor
            randomize:
              objects:
              - name: shadow
                count: {value: 2}
                size: [{value: 0.1}, {value: 0.1}, {value: 0.1}]
                position: [{value: 0.0}, {value: 0.5}, {value: 0.2}]
                add_to: [ground_truth_obstacles]
            """
        )
    )
    base = load_scenario("close_range_monitor")[1]
    sample = load_scenario(path, seed=0)[1]
    assert sample.ground_truth_obstacles == [
        *base.ground_truth_obstacles,
        "shadow_0",
        "shadow_1",
    ]
    assert len(list((tmp_path / "objects").glob("*.sdf"))) == 1  # by content


def test_a_derived_file_overrides_a_distribution(tmp_path):
    write(
        tmp_path,
        """
        randomize:
          fields:
            random_seed: {integers: [0, 10]}
        """,
        "base.yaml",
    )
    derived = tmp_path / "derived.yaml"
    derived.write_text(
        "base: base.yaml\nrandomize:\n  fields:\n"
        "    random_seed: {integers: [100, 110]}\n"
    )
    assert 100 <= load_scenario(derived, seed=0)[1].random_seed <= 110
    derived.write_text(
        "base: base.yaml\nrandomize:\n  fields:\n"
        "    random_seed: {choice: [1, 2]}\n"
    )
    with pytest.raises(ConfigError, match="base file"):
        load_scenario(derived)


def test_seed_errors(tmp_path):
    with pytest.raises(ConfigError, match="no randomize: section"):
        load_scenario("walkby_demo", seed=1)
    path = write(
        tmp_path, "randomize:\n  fields:\n    random_seed: {value: 1}\n"
    )
    for bad in (-1, 2**63, 1.5, "3"):
        with pytest.raises(ConfigError, match="seed"):
            load_scenario(path, seed=bad)
