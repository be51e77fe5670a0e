"""Meshcat markers of a contact estimate, animated in the recording."""

import numpy as np
from pydrake.geometry import Cylinder, Rgba, Sphere
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import LeafSystem


class ContactMeshcatMarkers(LeafSystem):
    """Draws in Meshcat, at ``period``: the estimated contact point (red
    sphere), the true one (green), and the estimated force F̂ as a red arrow
    from the estimated contact point (1 cm per N). Transforms and
    visibility are saved with their time, so replay.html animates them.

    .. pydrake_system::

        name: ContactMeshcatMarkers
        input_ports:
        - contact_point_W
        - contact_point_true_W
        - force_estimate_W

    Ports:
      contact_point_W: estimated contact point [m] in W (NaN: none).
      contact_point_true_W: true contact point [m] in W (NaN: none).
      force_estimate_W: F̂ [N] in W.
    """

    def __init__(self, meshcat, period=1.0 / 30.0, prefix="contact"):
        super().__init__()
        self._meshcat = meshcat
        self._prefix = prefix
        self._estimate_port = self.DeclareVectorInputPort("contact_point_W", 3)
        self._true_port = self.DeclareVectorInputPort(
            "contact_point_true_W", 3
        )
        self._force_port = self.DeclareVectorInputPort("force_estimate_W", 3)
        meshcat.SetObject(
            f"{prefix}/estimate", Sphere(0.015), Rgba(0.9, 0.1, 0.1, 1.0)
        )
        meshcat.SetObject(
            f"{prefix}/true", Sphere(0.01), Rgba(0.1, 0.8, 0.1, 1.0)
        )
        meshcat.SetObject(
            f"{prefix}/force/shaft",
            Cylinder(0.006, 1.0),
            Rgba(0.9, 0.1, 0.1, 1.0),
        )
        self.DeclarePeriodicPublishEvent(period, 0.0, self._Draw)

    def _show(self, path, visible, t):
        self._meshcat.SetProperty(path, "visible", bool(visible), t)

    def _Draw(self, context):
        t = context.get_time()
        m, prefix = self._meshcat, self._prefix
        p_est = self._estimate_port.Eval(context)
        p_true = self._true_port.Eval(context)
        force = self._force_port.Eval(context)
        has_estimate = bool(np.all(np.isfinite(p_est)))
        has_true = bool(np.all(np.isfinite(p_true)))
        self._show(f"{prefix}/estimate", has_estimate, t)
        self._show(f"{prefix}/true", has_true, t)
        if has_estimate:
            m.SetTransform(f"{prefix}/estimate", RigidTransform(p_est), t)
        if has_true:
            m.SetTransform(f"{prefix}/true", RigidTransform(p_true), t)
        length = 0.01 * float(np.linalg.norm(force))
        show_force = has_estimate and length > 0.005
        self._show(f"{prefix}/force", show_force, t)
        if show_force:
            z = force / np.linalg.norm(force)
            helper = (
                np.array([1.0, 0, 0])
                if abs(z[0]) < 0.9
                else np.array([0, 1.0, 0])
            )
            x = np.cross(helper, z)
            x /= np.linalg.norm(x)
            R = RotationMatrix(np.column_stack([x, np.cross(z, x), z]))
            # The arrow ends at the contact point: the hand pushes along F.
            m.SetTransform(
                f"{prefix}/force", RigidTransform(R, p_est - length * z), t
            )
            m.SetTransform(
                f"{prefix}/force/shaft", RigidTransform([0, 0, length / 2]), t
            )
            m.SetProperty(
                f"{prefix}/force/shaft", "scale", [1.0, 1.0, length], t
            )
