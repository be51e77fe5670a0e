"""Fault injection between a sensor (or a robot signal) and the monitor.

A scenario's ``faults:`` section is a list of :class:`FaultConfig`: each
names a target (a sensor of the scenario, or the robot signal
``robot_positions`` / ``robot_torques``), a kind, a start time and a
duration. :class:`SensorFaultInjector` sits on a sensor's outputs (the depth
image or scan, its capture time and sequence number, its pose), so the same
faults apply to a simulated sensor and to a recording's playback (the
``BagPlayback`` ports carry the same signals); :class:`SignalFaultInjector`
sits on a vector signal such as the measured joint positions.

Sensor faults (what the monitor downstream receives while one is active):

* ``freeze``: the last frame captured before the start, again and again,
  with fresh capture times and sequence numbers (a driver that restamps a
  stuck image).
* ``blind``: every pixel / beam invalid (NaN), stamps unchanged (a covered
  lens, a saturated sensor).
* ``nan``: the sensor's pose (``X_WS`` and the mount ``X_PS`` the
  self-filter renders from) is NaN.
* ``drop``: no new message: the last frame before the start, with its own
  capture time and sequence number.
* ``delay``: the newest frame captured at least ``latency`` [s] ago, with
  its own (old) capture time.
* ``noise_burst``: Gaussian noise of ``noise_sigma`` [m] added to every
  valid depth or range (reproducible per frame: ``default_rng([seed,
  sequence])``); results <= 0 are invalid.
* ``pose_error``: the mount moved: the sensor really sits at X_WS · X_error
  (X_error in the sensor frame S) while the monitor keeps the calibrated
  pose. The simulated sensor renders from the calibrated pose, so the
  injector reports what the monitor then believes relative to the image:
  X_WS · X_error⁻¹ (and X_PS · X_error⁻¹ to the self-filter).

Robot signal faults: ``nan`` (every entry NaN), ``freeze`` (the value at the
start), ``delay`` (the value ``latency`` [s] ago).

Several faults may overlap on one target; which frame is delivered is
decided first (drop, then delay, then freeze), then the data is changed
(blind, noise_burst), then the pose (nan, pose_error).
"""

import dataclasses
import math
from typing import NamedTuple

import numpy as np
from pydrake.common.schema import Transform
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageDepth32F

from closerange.systems.common.config import (
    ConfigError,
    choice,
    require,
    require_non_negative,
    validate_config,
)

SENSOR_FAULT_KINDS = (
    "freeze",
    "blind",
    "nan",
    "drop",
    "delay",
    "noise_burst",
    "pose_error",
)
SIGNAL_FAULT_KINDS = ("nan", "freeze", "delay")
ROBOT_SIGNALS = ("robot_positions", "robot_torques")
# [s] how often a SignalFaultInjector samples its signal (the measured
# stream the monitor reads is then a held sample of this period).
SIGNAL_SAMPLE_PERIOD = 0.005

# [s] The sensor injector updates this long after each capture instant, so
# that it sees the frame captured then (as the recording's playback does).
UPDATE_DELAY = 1e-6


@dataclasses.dataclass
class FaultConfig:
    """One scheduled fault (SI units).

    target: a sensor's name, or ``robot_positions`` / ``robot_torques``.
    kind: for a sensor one of freeze, blind, nan, drop, delay, noise_burst,
      pose_error; for a robot signal one of nan, freeze, delay.
    start: [s] simulation time the fault begins (>= 0).
    duration: [s] how long it lasts (> 0; .inf: to the end of the run).
    latency: [s] for ``delay``: the age of what is delivered (> 0).
    noise_sigma: [m] for ``noise_burst``: standard deviation (> 0).
    X_error: for ``pose_error``: the sensor frame's actual pose in its
      calibrated frame S (translation [m], rotation).
    """

    target: str = ""
    kind: str = choice(*SENSOR_FAULT_KINDS)
    start: float = 0.0
    duration: float = math.inf
    latency: float = 0.0
    noise_sigma: float = 0.05
    X_error: Transform = dataclasses.field(default_factory=Transform)

    def validate(self):
        require(
            isinstance(self.target, str) and bool(self.target),
            self,
            "target",
            "must name a sensor or one of " + ", ".join(ROBOT_SIGNALS),
        )
        if self.target in ROBOT_SIGNALS:
            require(
                self.kind in SIGNAL_FAULT_KINDS,
                self,
                "kind",
                f"a robot signal ({self.target}) takes one of "
                + ", ".join(SIGNAL_FAULT_KINDS),
            )
        require_non_negative(self, "start")
        require(
            isinstance(self.duration, (int, float)) and self.duration > 0,
            self,
            "duration",
            "must be > 0 s (.inf: to the end)",
        )
        if self.kind == "delay":
            require(
                math.isfinite(self.latency) and self.latency > 0,
                self,
                "latency",
                "must be a finite number > 0 s for a delay",
            )
        if self.kind == "noise_burst":
            require(
                math.isfinite(self.noise_sigma) and self.noise_sigma > 0,
                self,
                "noise_sigma",
                "must be a finite number > 0 m for a noise_burst",
            )
        if self.kind == "pose_error":
            X = self.X_error.GetDeterministicValue().GetAsMatrix4()
            require(
                np.all(np.isfinite(X)),
                self,
                "X_error",
                "must be a finite transform",
            )

    @property
    def end(self):
        """[s] the first instant after the fault."""
        return self.start + self.duration

    def active(self, time):
        return self.start <= time < self.end


def check_fault_targets(faults, sensor_names, signals=ROBOT_SIGNALS):
    """Raises ConfigError naming the first fault whose target is neither
    one of ``sensor_names`` nor one of ``signals`` (the robot signals the
    diagram can fault)."""
    for k, fault in enumerate(faults):
        if fault.target in sensor_names or fault.target in signals:
            continue
        known = sorted(sensor_names) + list(signals)
        raise ConfigError(
            f"faults[{k}].target = {fault.target!r}: no such sensor or "
            f"robot signal in this diagram (known: {known})"
        )


def faults_of(faults, target):
    """The faults of ``faults`` that act on ``target``."""
    return [f for f in faults if f.target == target]


class _Frame(NamedTuple):
    """One sensor frame as the injector keeps it (read-only data)."""

    capture_time: float  # [s], -inf: no frame
    sequence: int  # -1: none
    data: np.ndarray  # (H, W) float32 depth or (N,) float64 ranges


def _read_only(array):
    array.setflags(write=False)
    return array


def _nan_pose():
    return RigidTransform(np.full(3, np.nan))


class SensorFaultInjector(LeafSystem):
    """Applies the scheduled faults of one sensor to its outputs (module
    doc); without an active fault it passes every signal through.

    .. pydrake_system::

        name: SensorFaultInjector
        input_ports:
        - measurement
        - capture_time
        - sequence (optional)
        - X_WS
        output_ports:
        - measurement
        - capture_time
        - sequence
        - X_WS
        - X_PS

    Inputs:
      measurement: a camera's ImageDepth32F z depth [m] (NaN invalid), or
        a laser's [N] ranges [m] (NaN invalid).
      capture_time: [1] s, when the frame was captured.
      sequence: [1] the frame's number; unconnected: round(capture_time ·
        rate_hz).
      X_WS: abstract RigidTransform, the sensor frame S in the world now.

    Outputs: the same signals as delivered to the monitor, and
      X_PS: abstract RigidTransform, the mount the monitor believes (the
      sensor config's X_PS, changed by ``nan`` and ``pose_error``): connect
      it to the self-filter's X_PS.

    The frame delivered is decided by an unrestricted update
    ``UPDATE_DELAY`` after each capture instant (period 1 / rate_hz), which
    sees the frame captured then, so a healthy frame reaches the monitor
    exactly when the sensor's own output would. Frames are kept (copied)
    only while a freeze, drop or delay needs them.

    Args:
      sensor_config: the sensor's DepthCameraConfig or LaserScannerConfig
        (rate_hz, image size or beam count, X_PS).
      faults: the FaultConfig list of this sensor (other targets raise).
      seed: the noise_burst seed.
      update_delay: [s] the update's offset after each capture instant
        (> the source's own delivery delay: a recording's playback
        delivers GRID_DELAY after the stamps, so its injector waits
        longer).
    """

    def __init__(self, sensor_config, faults, seed=0, update_delay=None):
        super().__init__()
        validate_config(sensor_config)
        for fault in faults:
            validate_config(fault)
            if fault.target != sensor_config.name:
                raise ConfigError(
                    f"SensorFaultInjector({sensor_config.name!r}): fault "
                    f"for {fault.target!r}"
                )
            if fault.kind not in SENSOR_FAULT_KINDS:
                raise ConfigError(
                    f"FaultConfig.kind = {fault.kind!r}: not a sensor fault"
                )
        self._name = sensor_config.name
        self._faults = tuple(faults)
        self._seed = int(seed)
        self._rate = float(sensor_config.rate_hz)
        self._period = 1.0 / self._rate
        self._X_PS = sensor_config.X_PS.GetDeterministicValue()
        self._camera = hasattr(sensor_config, "width")
        if self._camera:
            w, h = sensor_config.width, sensor_config.height
            self._shape = (h, w)
            self._in = self.DeclareAbstractInputPort(
                "measurement", AbstractValue.Make(ImageDepth32F(w, h))
            )
        else:
            n = sensor_config.num_beams()
            self._shape = (n,)
            self._in = self.DeclareVectorInputPort("measurement", n)
        self._capture_in = self.DeclareVectorInputPort("capture_time", 1)
        self._sequence_in = self.DeclareVectorInputPort("sequence", 1)
        self._pose_in = self.DeclareAbstractInputPort(
            "X_WS", AbstractValue.Make(RigidTransform())
        )
        none = _Frame(-math.inf, -1, _read_only(np.full(self._shape, np.nan)))
        # (delivered frame, kept frames, believed X_PS)
        self._state = self.DeclareAbstractState(
            AbstractValue.Make((none, (), self._X_PS))
        )
        self.DeclarePeriodicUnrestrictedUpdateEvent(
            self._period,
            UPDATE_DELAY if update_delay is None else float(update_delay),
            self._Update,
        )
        state = {self.abstract_state_ticket(self._state)}
        if self._camera:
            self.DeclareAbstractOutputPort(
                "measurement",
                lambda: AbstractValue.Make(ImageDepth32F(w, h)),
                self._CalcImage,
                prerequisites_of_calc=state,
            )
        else:
            self.DeclareVectorOutputPort(
                "measurement",
                n,
                lambda c, o: o.SetFromVector(self._delivered(c).data),
                prerequisites_of_calc=state,
            )
        self.DeclareVectorOutputPort(
            "capture_time",
            1,
            lambda c, o: o.SetAtIndex(0, self._delivered(c).capture_time),
            prerequisites_of_calc=state,
        )
        self.DeclareVectorOutputPort(
            "sequence",
            1,
            lambda c, o: o.SetAtIndex(0, self._delivered(c).sequence),
            prerequisites_of_calc=state,
        )
        self.DeclareAbstractOutputPort(
            "X_WS",
            lambda: AbstractValue.Make(RigidTransform()),
            self._CalcPose,
            prerequisites_of_calc={
                self.input_port_ticket(self._pose_in.get_index()),
                self.time_ticket(),
            },
        )
        self.DeclareAbstractOutputPort(
            "X_PS",
            lambda: AbstractValue.Make(RigidTransform()),
            lambda c, o: o.set_value(self._get(c)[2]),
            prerequisites_of_calc=state,
        )

    @property
    def faults(self):
        return self._faults

    def _get(self, context):
        return context.get_abstract_state(int(self._state)).get_value()

    def _delivered(self, context):
        return self._get(context)[0]

    def _CalcImage(self, context, output):
        output.get_mutable_value().mutable_data[:, :, 0] = self._delivered(
            context
        ).data

    def _believed(self, X, time):
        """A pose as the monitor believes it at ``time``."""
        for fault in self._faults:
            if not fault.active(time):
                continue
            if fault.kind == "nan":
                return _nan_pose()
            if fault.kind == "pose_error":
                X = X @ fault.X_error.GetDeterministicValue().inverse()
        return X

    def _CalcPose(self, context, output):
        output.set_value(
            self._believed(self._pose_in.Eval(context), context.get_time())
        )

    def _input_frame(self, context):
        capture = float(self._capture_in.Eval(context)[0])
        if self._sequence_in.HasValue(context):
            sequence = float(self._sequence_in.Eval(context)[0])
        else:
            sequence = capture * self._rate
        sequence = int(round(sequence)) if math.isfinite(sequence) else -1
        value = self._in.Eval(context)
        if self._camera:
            data = np.array(value.data[:, :, 0], np.float32)
        else:
            data = np.array(value, float)
        return _Frame(capture, sequence, _read_only(data))

    def _keeps(self, t):
        """(earliest capture time worth keeping, or None) at time t."""
        keep = None
        for f in self._faults:
            if f.kind == "delay":
                lo, hi = f.start - f.latency - 2 * self._period, f.end
                oldest = t - f.latency - 2 * self._period
            elif f.kind in ("freeze", "drop"):
                lo, hi = f.start - 2 * self._period, f.end
                oldest = -math.inf  # the frame before the start
            else:
                continue
            if lo <= t < hi:
                keep = oldest if keep is None else min(keep, oldest)
        return keep

    def _Update(self, context, state):
        t = context.get_time()
        current = self._input_frame(context)
        _, kept, _ = self._get(context)
        oldest = self._keeps(t)
        if oldest is None:
            kept = ()
        else:
            frames = [f for f in kept if f.capture_time < current.capture_time]
            frames.append(current)
            kept = tuple(self._prune(frames, oldest))
        frame = self._frame_at(t, current, kept)
        X_PS = self._believed(self._X_PS, t)
        state.get_mutable_abstract_state(int(self._state)).set_value(
            (frame, kept, X_PS)
        )

    def _prune(self, frames, oldest):
        """Frames captured at or after ``oldest``, the newest one before it
        and, per freeze or drop, the newest one before its start."""
        starts = [
            f.start for f in self._faults if f.kind in ("freeze", "drop")
        ]
        keep = set()
        older = [k for k, f in enumerate(frames) if f.capture_time < oldest]
        if older:
            keep.add(older[-1])
        keep.update(
            k for k, f in enumerate(frames) if f.capture_time >= oldest
        )
        for s in starts:
            before = [k for k, f in enumerate(frames) if f.capture_time < s]
            if before:
                keep.add(before[-1])
        return [frames[k] for k in sorted(keep)]

    def _frame_at(self, t, current, kept):
        """The frame delivered at update time t (module doc's order)."""
        active = [f for f in self._faults if f.active(t)]
        frames = kept or (current,)

        def newest(before):
            candidates = [f for f in frames if f.capture_time < before]
            return candidates[-1] if candidates else None

        frame = current
        for f in active:
            if f.kind == "drop":
                frame = newest(f.start) or _Frame(
                    -math.inf, -1, _read_only(np.full(self._shape, np.nan))
                )
        for f in active:
            if f.kind == "delay" and frame is current:
                candidates = [
                    k for k in frames if k.capture_time <= t - f.latency
                ]
                frame = candidates[-1] if candidates else frames[0]
        for f in active:
            if f.kind == "freeze" and frame is current:
                held = newest(f.start)
                if held is not None:
                    frame = _Frame(
                        current.capture_time, current.sequence, held.data
                    )
        for f in active:
            if f.kind == "blind":
                frame = frame._replace(
                    data=_read_only(
                        np.full(self._shape, np.nan, frame.data.dtype)
                    )
                )
            elif f.kind == "noise_burst":
                rng = np.random.default_rng(
                    [self._seed, max(frame.sequence, 0)]
                )
                data = frame.data + f.noise_sigma * rng.standard_normal(
                    self._shape
                ).astype(frame.data.dtype)
                data[~(data > 0)] = np.nan
                frame = frame._replace(data=_read_only(data))
        return frame


class SignalFaultInjector(LeafSystem):
    """Applies nan / freeze / delay faults to a vector signal (the measured
    joint positions or torques a monitor reads).

    .. pydrake_system::

        name: SignalFaultInjector
        input_ports:
        - signal
        output_ports:
        - signal

    ``signal`` [n], in the units of the input. The input is sampled every
    ``sample_period`` [s] (discrete state; a freeze holds the latest sample
    at or before its start, a delay the latest sample at or before t −
    latency, so both are exact to one sample period); outside every fault
    the output is the input itself.

    Args:
      size: n.
      faults: the FaultConfig list of this signal (kinds nan, freeze,
        delay).
      sample_period: [s] (> 0).
    """

    def __init__(self, size, faults, sample_period=SIGNAL_SAMPLE_PERIOD):
        super().__init__()
        for fault in faults:
            validate_config(fault)
            if fault.kind not in SIGNAL_FAULT_KINDS:
                raise ConfigError(
                    f"FaultConfig.kind = {fault.kind!r} on {fault.target!r}: "
                    "a signal takes one of " + ", ".join(SIGNAL_FAULT_KINDS)
                )
        if not (math.isfinite(sample_period) and sample_period > 0):
            raise ConfigError(
                f"SignalFaultInjector.sample_period = {sample_period!r}: "
                "must be a finite number > 0 s"
            )
        self._faults = tuple(faults)
        self._size = int(size)
        self._period = float(sample_period)
        span = max([f.latency for f in faults if f.kind == "delay"] + [0.0])
        self._n_kept = int(math.ceil(span / self._period)) + 2
        self._in = self.DeclareVectorInputPort("signal", self._size)
        # Kept samples: (times, values) oldest first, and the frozen ones.
        self._state = self.DeclareAbstractState(AbstractValue.Make(((), ())))
        self.DeclarePeriodicUnrestrictedUpdateEvent(
            self._period, 0.0, self._Update
        )
        self.DeclareInitializationUnrestrictedUpdateEvent(self._Update)
        self.DeclareVectorOutputPort(
            "signal",
            self._size,
            self._Calc,
            prerequisites_of_calc={
                self.all_input_ports_ticket(),
                self.abstract_state_ticket(self._state),
                self.time_ticket(),
            },
        )

    def _Update(self, context, state):
        t = context.get_time()
        u = _read_only(np.array(self._in.Eval(context), float))
        recent, frozen = context.get_abstract_state(
            int(self._state)
        ).get_value()
        recent = (recent + ((t, u),))[-self._n_kept :]
        frozen = dict(frozen)
        for k, f in enumerate(self._faults):
            if f.kind == "freeze" and t <= f.start + 1e-12:
                frozen[k] = u  # the latest sample at or before the start
        state.get_mutable_abstract_state(int(self._state)).set_value(
            (recent, tuple(frozen.items()))
        )

    def _Calc(self, context, output):
        t = context.get_time()
        u = self._in.Eval(context)
        recent, frozen = context.get_abstract_state(
            int(self._state)
        ).get_value()
        frozen = dict(frozen)
        value = np.array(u, float)
        for k, f in enumerate(self._faults):
            if not f.active(t):
                continue
            if f.kind == "delay":
                old = [v for (s, v) in recent if s <= t - f.latency + 1e-12]
                value = np.array(old[-1] if old else recent[0][1])
            elif f.kind == "freeze" and k in frozen:
                value = np.array(frozen[k])
        for f in self._faults:
            if f.active(t) and f.kind == "nan":
                value[:] = np.nan
        output.SetFromVector(value)


def AddSignalFaults(
    builder, port, faults, name, sample_period=SIGNAL_SAMPLE_PERIOD
):
    """``port`` (a vector OutputPort) through a SignalFaultInjector named
    ``faults_<name>`` applying ``faults`` (those whose target is
    ``name``); ``port`` itself when there are none."""
    faults = faults_of(faults, name)
    if not faults:
        return port
    injector = builder.AddNamedSystem(
        f"faults_{name}",
        SignalFaultInjector(port.size(), faults, sample_period),
    )
    builder.Connect(port, injector.get_input_port())
    return injector.get_output_port()
