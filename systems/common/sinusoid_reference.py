"""A smooth joint-space sinusoid reference (free-motion and tracking runs)."""

import numpy as np
from pydrake.systems.framework import LeafSystem


class SinusoidReference(LeafSystem):
    """q_d = q0 + s(t) A (sin(ωt + φ) − sin φ), q̇_d its derivative, with
    s(t) a smoothstep from 0 to 1 over ``ramp_time`` [s] so that the robot
    starts from rest without a velocity step.

    .. pydrake_system::

        name: SinusoidReference
        output_ports:
        - desired_state

    Ports:
      desired_state: [q_d; q̇_d] (2n) [rad or m, rad/s or m/s].

    Arguments: ``q0`` [rad or m], ``amplitudes`` A [rad or m],
    ``frequencies_hz`` f = ω / 2π [Hz] and ``phases_deg`` φ [°], one per
    joint; ``ramp_time`` ≥ 0 [s].
    """

    def __init__(
        self, q0, amplitudes, frequencies_hz, phases_deg, ramp_time=2.0
    ):
        super().__init__()
        self._q0 = np.asarray(q0, float).reshape(-1)
        n = len(self._q0)
        arrays = {}
        for name, value in (
            ("amplitudes", amplitudes),
            ("frequencies_hz", frequencies_hz),
            ("phases_deg", phases_deg),
        ):
            array = np.asarray(value, float).reshape(-1)
            if len(array) != n or not np.isfinite(array).all():
                raise ValueError(
                    f"SinusoidReference: {name} = {list(value)!r} must be "
                    f"{n} finite numbers (one per joint of q0)"
                )
            arrays[name] = array
        if not (np.isfinite(self._q0).all() and np.isfinite(ramp_time)):
            raise ValueError(
                f"SinusoidReference: q0 = {list(q0)!r} and ramp_time = "
                f"{ramp_time!r} must be finite"
            )
        if ramp_time < 0:
            raise ValueError(
                f"SinusoidReference: ramp_time = {ramp_time!r} must be >= 0 s"
            )
        self._ramp = float(ramp_time)
        self._A = arrays["amplitudes"]
        self._w = 2 * np.pi * arrays["frequencies_hz"]
        self._phi = np.radians(arrays["phases_deg"])
        self.DeclareVectorOutputPort(
            "desired_state",
            2 * n,
            self.CalcDesiredState,
            prerequisites_of_calc={self.time_ticket()},
        )

    def CalcDesiredState(self, context, output):
        t = context.get_time()
        angle = self._w * t + self._phi
        u = min(max(t / self._ramp, 0.0), 1.0) if self._ramp > 0 else 1.0
        s = u * u * (3 - 2 * u)
        s_dot = 6 * u * (1 - u) / self._ramp if 0 < u < 1 else 0.0
        wave = self._A * (np.sin(angle) - np.sin(self._phi))
        output.SetFromVector(
            np.concatenate(
                [
                    self._q0 + s * wave,
                    s * self._A * self._w * np.cos(angle) + s_dot * wave,
                ]
            )
        )
