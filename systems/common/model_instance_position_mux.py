"""A plant's full position vector assembled from per-instance inputs.

Kinematic scenes pose a MultibodyPlant that is not simulated: each moving
model instance (a scripted robot, a person) has its own position source,
and Drake's ``MultibodyPositionToGeometryPose`` wants the plant's full q.
An instance's positions need not be contiguous in q, so this is a scatter
by index rather than Drake's ``Multiplexer``.
"""

import numpy as np
from pydrake.systems.framework import LeafSystem


class ModelInstancePositionMux(LeafSystem):
    """Assembles a plant's full position vector from per-instance inputs.

    .. pydrake_system::

        name: ModelInstancePositionMux
        input_ports:
        - <instance name>_positions (one per given instance)
        output_ports:
        - positions

    - ``<name>_positions`` (``plant.num_positions(instance)``,) [rad, m]:
      the instance's positions in the plant's joint order of that instance.
    - ``positions`` (``plant.num_positions()``,) [rad, m]: the plant's full
      q; instances without an input keep the plant's default positions.

    Stateless (the output is a function of the inputs).
    """

    def __init__(self, plant, model_instances):
        super().__init__()
        default_context = plant.CreateDefaultContext()
        self._default_q = plant.GetPositions(default_context).copy()
        self._default_q.setflags(write=False)
        all_indices = np.arange(plant.num_positions(), dtype=float)
        self._index_maps = []
        for instance in model_instances:
            name = plant.GetModelInstanceName(instance)
            indices = plant.GetPositionsFromArray(
                instance, all_indices
            ).astype(int)
            port = self.DeclareVectorInputPort(
                f"{name}_positions", len(indices)
            )
            self._index_maps.append((port, indices))
        self.DeclareVectorOutputPort(
            "positions", plant.num_positions(), self.CalcPositions
        )

    def CalcPositions(self, context, output):
        q = self._default_q.copy()
        for port, indices in self._index_maps:
            q[indices] = port.Eval(context)
        output.SetFromVector(q)
