"""The momentum observer's model terms from Drake, and an observer running
on them: the reference for the tree kernel and the benchmark's peer.

p = M(q) v (CalcMassMatrix), τ_g (CalcGravityGeneralizedForces) and
Ṁ v − C(q, v) v with Ṁ the exact directional derivative of M along
q̇ = N(q) v (one AutoDiff derivative of CalcMassMatrix) and C v from
CalcBiasTerm.
"""

import numpy as np
from pydrake.autodiffutils import ExtractGradient, InitializeAutoDiff
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import ValueProducer

from closerange.systems.contact.momentum_observer import MomentumObserver


class DrakeMomentumTerms:
    """A plant, its AutoDiff copy and a context of each (parameters from
    ``parameter_context`` when given). Copies get their own contexts."""

    def __init__(self, plant, parameter_context=None, plant_ad=None):
        self.plant = plant
        self.plant_ad = plant_ad or plant.ToAutoDiffXd()
        self.parameter_context = parameter_context
        self.context_ad = self.plant_ad.CreateDefaultContext()
        if parameter_context is None:
            self.context = plant.CreateDefaultContext()
        else:
            self.context = parameter_context.Clone()
            self.context_ad.SetTimeStateAndParametersFrom(parameter_context)

    def __deepcopy__(self, memo):
        return DrakeMomentumTerms(
            self.plant, self.parameter_context, self.plant_ad
        )

    def mass_matrix_derivative(self, q, v):
        """Ṁ [kg m²/s] at (q, v), along q̇ = N(q) v."""
        self.plant.SetPositions(self.context, q)
        qdot = self.plant.MapVelocityToQDot(self.context, v)
        self.plant_ad.SetPositions(
            self.context_ad, InitializeAutoDiff(q, qdot.reshape(-1, 1))
        )
        M_ad = self.plant_ad.CalcMassMatrix(self.context_ad)
        nv = len(v)
        return ExtractGradient(M_ad.reshape(-1)).reshape(nv, nv)

    def __call__(self, q, v):
        """(p, τ_g, Ṁv − Cv) at (q, v); NaN for a non-finite state (Drake
        refuses it)."""
        if not (np.isfinite(q).all() and np.isfinite(v).all()):
            return (np.full(len(v), np.nan),) * 3
        M_dot = self.mass_matrix_derivative(q, v)
        plant, context = self.plant, self.context
        plant.SetPositions(context, q)
        plant.SetVelocities(context, v)
        return (
            plant.CalcMassMatrix(context) @ v,
            plant.CalcGravityGeneralizedForces(context),
            M_dot @ v - plant.CalcBiasTerm(context),
        )


class ReferenceMomentumObserver(MomentumObserver):
    """The MomentumObserver's recursion on Drake's model terms (per-context
    scratch in a cache entry)."""

    def __init__(self, plant, config=None, model_context=None):
        super().__init__(plant, config, model_context)
        self._drake_terms = self.DeclareCacheEntry(
            "drake_terms",
            ValueProducer(
                allocate=lambda: AbstractValue.Make(
                    DrakeMomentumTerms(plant, model_context)
                ),
                calc=lambda context, value: None,
            ),
            prerequisites_of_calc={self.nothing_ticket()},
        )

    def _model_terms(self, context, q, v):
        return self._drake_terms.Eval(context)(q, v)
