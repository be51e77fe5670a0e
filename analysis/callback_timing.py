"""Timers on every callback of the Python LeafSystems in a running diagram.

:class:`CallbackTimers` wraps, for the duration of a ``with`` block, every
plain method defined by a closerange LeafSystem class (calc, update and
event callbacks and the helpers they call). Systems built inside the block
bind the wrapped methods, so the simulator calls the timers on every
callback as it runs; nothing in the systems changes. Each call is charged
its *exclusive* time: its wall and process CPU time minus those of the
timed calls nested inside it (a self-filter that pulls a camera's noisy
image on demand is not charged for the noise model). Time spent in C++
called from a callback (a render, a SceneGraph query) is the callback's.

Totals accumulate per key ``(type name of the system, method name, system
name)``;
:meth:`CallbackTimers.take` returns and resets them, so a caller advancing
the simulator one period at a time gets the cost of each period.
"""

import collections
import inspect
import time

from pydrake.systems.framework import LeafSystem


def closerange_leaf_system_classes():
    """Every LeafSystem subclass defined in a loaded closerange module."""
    found, todo = [], list(LeafSystem.__subclasses__())
    while todo:
        cls = todo.pop()
        todo.extend(cls.__subclasses__())
        if cls.__module__.startswith("closerange."):
            found.append(cls)
    return found


class CallbackTimers:
    """``with CallbackTimers() as timers:`` build and simulate; then
    ``timers.take()`` → {key: [wall s, cpu s, calls]}."""

    def __init__(self, classes=None):
        self._classes = classes
        self._originals = []
        self._totals = collections.defaultdict(lambda: [0.0, 0.0, 0])
        # Per active call: [wall, cpu] of its timed children.
        self._stack = []

    def __enter__(self):
        classes = self._classes or closerange_leaf_system_classes()
        for cls in classes:
            for name, fn in list(vars(cls).items()):
                if name.startswith("__") or not inspect.isfunction(fn):
                    continue
                self._originals.append((cls, name, fn))
                setattr(cls, name, self._wrap(name, fn))
        return self

    def __exit__(self, *exc):
        for cls, name, fn in reversed(self._originals):
            setattr(cls, name, fn)
        self._originals.clear()
        return False

    def _wrap(self, method_name, fn):
        totals, stack = self._totals, self._stack

        def timed(system, *args, **kwargs):
            stack.append([0.0, 0.0])
            w0, c0 = time.perf_counter(), time.process_time()
            try:
                return fn(system, *args, **kwargs)
            finally:
                wall = time.perf_counter() - w0
                cpu = time.process_time() - c0
                child_wall, child_cpu = stack.pop()
                if stack:
                    stack[-1][0] += wall
                    stack[-1][1] += cpu
                key = (type(system).__name__, method_name, system.get_name())
                entry = totals[key]
                entry[0] += wall - child_wall
                entry[1] += cpu - child_cpu
                entry[2] += 1

        timed.__wrapped__ = fn
        timed.__name__ = fn.__name__
        return timed

    def take(self):
        """The exclusive totals since the last take, and a reset."""
        out = {key: list(value) for key, value in self._totals.items()}
        self._totals.clear()
        return out
