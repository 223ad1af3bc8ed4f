"""Drake's exact inverse dynamics of a robot, gravity included.

``MultibodyPlant.CalcInverseDynamics`` alone returns M(q) v̇ + C(q, v) v minus the *applied* forces it is
given, so gravity is added by passing the force elements' contribution (gravity, and any other force
element of the model) as the applied forces: τ = M v̇ + C v − τ_g(q).
"""

from __future__ import annotations

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import MultibodyForces, SpatialInertia, UnitInertia

from csm_pipeline.robots.inertial_parameters import unpack


def spatial_inertia(pi: np.ndarray) -> SpatialInertia:
    """Drake's SpatialInertia of inertial parameters π (mass > 0; :mod:`.inertial_parameters`)."""
    m, h, inertia = unpack(pi)
    unit = inertia / m
    return SpatialInertia(m, h / m, UnitInertia(unit[0, 0], unit[1, 1], unit[2, 2], unit[0, 1], unit[0, 2], unit[1, 2]))


class ExactInverseDynamics:
    """``inverse_dynamics(q, v, a) -> tau`` evaluated by Drake, one sample per call (N·m or N)."""

    def __init__(self, plant: MultibodyPlant):
        self._plant = plant
        self._context = plant.CreateDefaultContext()
        self._forces = MultibodyForces(plant)

    def set_payload(self, body_name: str, pi_B: np.ndarray | None) -> None:
        """Add a part of inertial parameters ``pi_B`` (about the body's origin, in its frame; None or zero mass:
        no part) to body ``body_name`` of this model; replaces any part set before."""
        body = self._plant.GetBodyByName(body_name)
        bare = self._plant.CreateDefaultContext()
        held = body.CalcSpatialInertiaInBodyFrame(bare)
        if pi_B is not None and pi_B[0] > 0.0:
            held += spatial_inertia(pi_B)
        body.SetSpatialInertiaInBodyFrame(self._context, held)

    def __deepcopy__(self, memo) -> ExactInverseDynamics:
        """A copy for the same plant with its own scratch context (never a copy of the plant)."""
        return ExactInverseDynamics(self._plant)

    def __call__(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        plant, context = self._plant, self._context
        plant.SetPositionsAndVelocities(context, np.concatenate((q, v)))
        plant.CalcForceElementsContribution(context, self._forces)
        return plant.CalcInverseDynamics(context, a, self._forces)

    def batch(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """(N, n) samples, a per-sample loop over Drake."""
        return np.array([self(qi, vi, ai) for qi, vi, ai in zip(q, v, a, strict=True)])
