"""IdealResidual: the discrete first-order response of an exact-model
momentum observer to a step in τ_ext, its detection delay, NaN input and
bad configs."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from closerange.systems.common.config import ConfigError
from closerange.systems.contact.ideal_residual import IdealResidual
from closerange.systems.contact.momentum_observer import (
    MomentumObserverConfig,
)
from tests.fixtures.side_by_side import run_side_by_side

CONFIG = MomentumObserverConfig(
    period=0.005, gain=50.0, residual_threshold=5.0
)


def simulate(tau, force, updates, config=CONFIG):
    system = IdealResidual(len(tau), config)
    context = system.CreateDefaultContext()
    system.GetInputPort("tau_ext").FixValue(context, tau)
    system.GetInputPort("force_W").FixValue(context, force)
    # Updates at 0, h, ..., (updates - 1) h.
    Simulator(system, context).AdvanceTo((updates - 0.5) * config.period)
    return {
        name: system.GetOutputPort(name).Eval(context).copy()
        for name in ("residual", "contact_detected", "force_estimate_W")
    }


def test_step_response_is_the_discrete_first_order_filter():
    # h K = 0.005 * 50 = 0.25: after k updates r = τ (1 - 0.75^k).
    tau, force = [8.0, -6.0], [0.0, 20.0, 0.0]
    for k in (1, 2, 5, 40):
        out = simulate(tau, force, k)
        np.testing.assert_allclose(
            out["residual"], np.array(tau) * (1 - 0.75**k), rtol=1e-12
        )
        np.testing.assert_allclose(
            out["force_estimate_W"],
            np.array(force) * (1 - 0.75**k),
            rtol=1e-12,
        )


def test_detection_delay_of_a_step():
    # ‖τ‖ = 10 N m against r_th = 5: ‖r‖ = 10 (1 - 0.75^k) > 5 first at
    # k = 3 (0.75^2 = 0.5625 > 0.5 > 0.75^3 = 0.42), i.e. 2 h after the
    # step's first update.
    tau = [6.0, 8.0]
    assert simulate(tau, np.zeros(3), 2)["contact_detected"][0] == 0
    assert simulate(tau, np.zeros(3), 3)["contact_detected"][0] == 1


def test_nan_input_is_a_contact_and_holds_the_residual():
    system = IdealResidual(2, CONFIG)
    context = system.CreateDefaultContext()
    system.GetInputPort("tau_ext").FixValue(context, [1.0, 0.0])
    simulator = Simulator(system, context)
    simulator.AdvanceTo(0.0125)  # updates at 0, 0.005, 0.01
    held = system.GetOutputPort("residual").Eval(context).copy()
    system.GetInputPort("tau_ext").FixValue(context, [np.nan, 0.0])
    simulator.AdvanceTo(0.0225)
    assert system.GetOutputPort("contact_detected").Eval(context)[0] == 1
    np.testing.assert_array_equal(
        system.GetOutputPort("residual").Eval(context), held
    )


def test_bad_config_names_the_field():
    with pytest.raises(ConfigError, match="gain = 300.0"):
        IdealResidual(2, MomentumObserverConfig(period=0.005, gain=300.0))


def test_two_simulators_side_by_side_match_each_alone():
    system = IdealResidual(1, CONFIG)

    def setup(value):
        def fix(context):
            system.GetInputPort("tau_ext").FixValue(context, [value])
            system.GetInputPort("force_W").FixValue(context, np.zeros(3))

        return fix

    run_side_by_side(
        system,
        [setup(3.0), setup(-9.0)],
        [0.01, 0.02, 0.05],
        lambda c: system.GetOutputPort("residual").Eval(c).copy(),
    )
