"""The model terms of the four controllers compared (numpy; the Drake system wraps them).

Every controller applies τ = τ_model(θ, θ̇_d, θ̈_d) + s(θ) ⊙ τ_servo, with the same servo
(:mod:`csm_pipeline.execution.servo`); only the model term and the gain schedule s(θ) differ:

* ``pd`` — the "present controllers": no model, fixed gains (s = 1).
* ``stanford`` — the Stanford scheme (Raibert & Horn, Fig. 1): gravity G(θ) and the diagonal inertia
  J_ii(θ) θ̈_d,i as acceleration feedforward; the gains scheduled by J_ii(θ) / J_ii(nominal). No
  off-diagonal inertia, no velocity terms.
* ``csm`` — the Configuration Space Method (Fig. 2): the full G + J θ̈_d + [θ̇_dᵀ C_i θ̇_d] looked up in
  the configuration-space table by the measured θ; fixed low gains. The best this project builds: the run's
  table (the most levels within the cell budget, float64), multilinear lookup by default.
* ``csm-1978`` — the same method as the paper planned to implement it: its table dimensions (the detected
  ones: θ1 and θ6 dropped on the Stanford arm), M = 8 levels, nearest hyper-region lookup, 16-bit storage
  (:data:`PAPER_TABLE`).
* ``computed-torque`` — Drake's exact inverse dynamics at (θ, θ̇_d, θ̈_d) every tick; the reference.

``stanford`` and ``csm`` read the same table, so their difference is the model terms alone.

The part being carried: each law is given the payload the robot program declared (its ten inertial
parameters in the hand body's frame, :mod:`csm_pipeline.execution.payload_knowledge`; None when none is
declared). ``csm`` adds the table's payload terms for it, by lookup (no rebuild per part); ``stanford`` adds
their G and J_ii parts; ``computed-torque`` adds the part to its Drake model; ``pd`` has no model and
``csm-1978`` the paper's table, which holds no payload terms. No law models friction (the paper's Eq. 1
neglects it).
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from csm_pipeline.robots import ExactInverseDynamics
from csm_pipeline.table import ConfigurationSpaceTable, TableRequest

CONTROLLER_NAMES = ("csm", "csm-1978", "pd", "stanford", "computed-torque")
CSM_1978 = "csm-1978"
# Raibert & Horn's planned table: M = 8, 16-bit words, no payload terms
PAPER_TABLE = TableRequest(levels=8, dtype="float16", payload=False)
PAPER_LOOKUP = "nearest"


class ControlLaw(ABC):
    """A model term. ``scratch`` is per-simulation working memory made by :meth:`make_scratch` (the Drake
    system keeps it in a cache entry, not in the law)."""

    name: str

    def make_scratch(self) -> object:
        return None

    @abstractmethod
    def evaluate(
        self, scratch: object, q: np.ndarray, v_d: np.ndarray, a_d: np.ndarray, payload: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray | float, int, bool]:
        """At the measured q (float64 vectors, as the controller reads them): τ_model (n,) in N·m or N; s(θ), the
        factor each joint's servo gains are scaled by; the table cell the lookup read (flat node index of the
        largest table, as :meth:`TableLookup.locate <csm_pipeline.table.TableLookup.locate>` gives it) and whether
        q lies outside the table's span (clamped), (−1, False) for laws that read no table. ``payload``: the
        declared part's inertial parameters (hand body frame), None when none is declared."""


class IndependentJointPD(ControlLaw):
    name = "pd"

    def __init__(self, n: int):
        self._zero = np.zeros(n)

    def evaluate(self, scratch, q, v_d, a_d, payload):
        return self._zero, 1.0, -1, False


class _TableLaw(ControlLaw):
    uses_payload_terms = True

    def __init__(self, table: ConfigurationSpaceTable, mode: str):
        if self.uses_payload_terms and table.payload is None:
            raise ValueError(f"{self.name} needs a table with payload terms")
        self.table = table
        self.mode = mode

    def make_scratch(self):
        return self.table.lookup(self.mode)


class StanfordScheme(_TableLaw):
    name = "stanford"

    def __init__(self, table: ConfigurationSpaceTable, mode: str, nominal_inertia: np.ndarray):
        super().__init__(table, mode)
        self._nominal = np.asarray(nominal_inertia, dtype=float)

    def evaluate(self, scratch, q, v_d, a_d, payload):
        # G and J_ii with the declared part's terms
        gravity, diagonal, cell, clamped = scratch.control_gravity_and_diagonal(q, payload)
        return gravity + diagonal * a_d, diagonal / self._nominal, cell, clamped


class ConfigurationSpaceMethod(_TableLaw):
    name = "csm"

    def evaluate(self, scratch, q, v_d, a_d, payload):
        tau, cell, clamped = scratch.control_torque(q, v_d, a_d, payload)
        return tau, 1.0, cell, clamped


class PaperConfigurationSpaceMethod(ConfigurationSpaceMethod):
    """``csm-1978``: the method on the paper's table (:data:`PAPER_TABLE`) with nearest lookup; the paper's
    table has no payload terms, so a declared part is not compensated."""

    name = CSM_1978
    uses_payload_terms = False

    def __init__(self, table: ConfigurationSpaceTable):
        super().__init__(table, PAPER_LOOKUP)

    def evaluate(self, scratch, q, v_d, a_d, payload):
        tau, cell, clamped = scratch.control_torque(q, v_d, a_d, None)
        return tau, 1.0, cell, clamped


class ComputedTorque(ControlLaw):
    name = "computed-torque"

    def __init__(self, plant, hand_body: str):
        self._plant = plant
        self._hand_body = hand_body

    def make_scratch(self):
        return _ModelWithPart(ExactInverseDynamics(self._plant))

    def evaluate(self, scratch, q, v_d, a_d, payload):
        scratch.hold(self._hand_body, payload)
        return scratch.dynamics(q, v_d, a_d), 1.0, -1, False


class _ModelWithPart:
    """Computed torque's model and the part it last put in the hand (its inertia is set only on a change)."""

    def __init__(self, dynamics: ExactInverseDynamics):
        self.dynamics = dynamics
        self._held: np.ndarray | None = None

    def hold(self, body: str, payload: np.ndarray | None) -> None:
        if payload is self._held or (
            payload is not None and self._held is not None and np.array_equal(payload, self._held)
        ):
            return
        self.dynamics.set_payload(body, payload)
        self._held = None if payload is None else payload.copy()
