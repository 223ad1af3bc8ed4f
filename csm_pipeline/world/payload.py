"""The part joins and leaves the hand body of the simulated ("truth") plant.

At ``grasp`` the part's spatial inertia (mass, central inertia in tool axes, centre of mass at
``p_FT + p_TP`` in the tool frame F) is added to the body that carries the tool frame, by changing that
body's spatial-inertia parameter in the simulation context; at ``release`` the body's own inertia returns.
What the controllers are told of the part is theirs to declare (:mod:`csm_pipeline.execution.payload_knowledge`).
"""

from __future__ import annotations

import copy

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import Frame, SpatialInertia
from pydrake.systems.framework import Context

from csm_pipeline.robots.dynamics import spatial_inertia
from csm_pipeline.robots.inertial_parameters import from_central
from csm_pipeline.tasks import Part


def part_parameters(tool_frame: Frame, p_FT: np.ndarray, part: Part) -> np.ndarray:
    """The part's ten inertial parameters about the origin of the body B carrying ``tool_frame``, in B's axes,
    while it is held (:mod:`csm_pipeline.robots.inertial_parameters`)."""
    X_BF = tool_frame.GetFixedPoseInBodyFrame()
    R_BF = X_BF.rotation().matrix()
    ixx, iyy, izz, ixy, ixz, iyz = part.inertia_kgm2
    central_F = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    p_BP = X_BF.multiply(np.asarray(p_FT, dtype=float) + np.asarray(part.p_TP, dtype=float))
    return from_central(part.mass_kg, p_BP, R_BF @ central_F @ R_BF.T)


class Payload:
    def __init__(self, plant: MultibodyPlant, tool_frame: Frame, p_FT: np.ndarray, part: Part):
        self._plant = plant
        self._body = tool_frame.body()
        self._part = spatial_inertia(part_parameters(tool_frame, p_FT, part))
        self._bare: SpatialInertia | None = None
        self.mass_kg = part.mass_kg

    def attach(self, plant_context: Context) -> None:
        if self._bare is not None:
            return  # already held
        self._bare = self._body.CalcSpatialInertiaInBodyFrame(plant_context)
        held = copy.copy(self._bare)
        held += self._part
        self._body.SetSpatialInertiaInBodyFrame(plant_context, held)

    def detach(self, plant_context: Context) -> None:
        if self._bare is not None:
            self._body.SetSpatialInertiaInBodyFrame(plant_context, self._bare)
            self._bare = None
