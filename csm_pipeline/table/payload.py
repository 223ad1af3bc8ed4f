"""Payload terms of the configuration-space table: the coefficients that multiply a held part's inertial
parameters.

A part held in the hand adds τ_p = Σ_k π_k (G_k + J_k θ̈ + [θ̇ᵀ C_k,i θ̇]) to the arm's torque, where π are its
ten inertial parameters (:mod:`csm_pipeline.robots.inertial_parameters`). The table stores G_k, J_k and C_k,i
like the bare arm's G, J and C_i, in the same symmetric slot layout, one set per parameter.

**The payload frame.** π is taken about the origin of the last joint's frame on its *parent* side (F), in
F's axes, when that joint is revolute: F does not turn with the joint, the joint's own rotation only moves π
(π_F = rotation of the constant hand-frame parameters by θn about the joint axis, a few multiplications per
tick), and the coefficients then do not depend on θn at all: the payload table needs no more dimensions
than the bare arm's. Otherwise π is taken in the hand body's own frame. Which joints the coefficients
depend on is detected numerically (the θn independence too), never assumed.

**Evaluation** (per configuration, from Drake): the spatial velocity Jacobian 𝒥 (6×n) of the hand at F's
origin O and its bias acceleration, both measured in the world and expressed in F; then by Newton–Euler
about O, G_k = −𝒥ᵀ Y_g(g_F) e_k, J_k = 𝒥ᵀ Φ(e_k) 𝒥, and the bias b_k(θ̇) = 𝒥ᵀ Y(α_b, a_b, ω) e_k polarised into
C_k,i like the bare arm's bias term. Tests check the result against Drake with the part welded to the hand
and against Pinocchio.

Slot order (global payload slots): G of every parameter (10·n), J (10·n(n+1)/2), C (10·n·n(n+1)/2),
parameter-major within each block, so that gravity and the inertia/velocity terms are contiguous groups.
"""

from __future__ import annotations

import numpy as np
from pydrake.multibody.tree import JacobianWrtVariable, RevoluteJoint

from csm_pipeline.robots import Robot
from csm_pipeline.robots.inertial_parameters import (
    NUM_PARAMETERS,
    gravity_wrench_regressor,
    spatial_inertia_basis,
    wrench_regressor,
)
from csm_pipeline.table.coefficients import SlotLayout
from csm_pipeline.table.dependence import Dependence, detect_group_dependence
from csm_pipeline.table.payload_frame import PayloadFrame


def payload_frame(robot: Robot) -> PayloadFrame:
    """The payload frame of ``robot``: the last revolute joint before its tool frame's body, if the bodies
    between are welded to that joint's child."""
    plant = robot.plant
    body = robot.tool_frame.body()
    context = plant.CreateDefaultContext()
    child = body
    while True:
        joint = _joint_to(plant, child)
        if joint is None or joint.num_velocities() > 0:
            break
        child = joint.parent_body()
    if not isinstance(joint, RevoluteJoint):
        return PayloadFrame(body.name(), -1, np.zeros(3), np.eye(3), np.zeros(3))
    X_MB = body.body_frame().CalcPose(context, joint.frame_on_child())
    return PayloadFrame(
        body.name(),
        int(joint.position_start()),
        np.asarray(joint.revolute_axis(), dtype=float),
        X_MB.rotation().matrix(),
        np.asarray(X_MB.translation()),
    )


def _joint_to(plant, body):
    for index in plant.GetJointIndices():
        joint = plant.get_joint(index)
        if joint.child_body().index() == body.index():
            return joint
    return None


class PayloadEvaluator:
    """Evaluates the payload slots of one robot at configurations (its own plant context)."""

    def __init__(self, robot: Robot, frame: PayloadFrame):
        plant = robot.plant
        self._plant = plant
        self._context = plant.CreateDefaultContext()
        self._layout = SlotLayout(robot.spec.num_joints)
        if frame.joint < 0:
            self._F = self._M = plant.GetBodyByName(frame.body, robot.model_instance).body_frame()
        else:
            joint = next(
                plant.get_joint(i)
                for i in plant.GetJointIndices()
                if plant.get_joint(i).num_velocities() > 0 and plant.get_joint(i).position_start() == frame.joint
            )
            self._F, self._M = joint.frame_on_parent(), joint.frame_on_child()
        self._gravity_W = np.asarray(plant.gravity_field().gravity_vector(), dtype=float)
        self._basis = spatial_inertia_basis()

    def slots(
        self, q: np.ndarray, start: int = 0, stop: int | None = None, live: np.ndarray | None = None
    ) -> np.ndarray:
        """Payload slots [start, stop) (the global payload slot order; default all) at joint positions q,
        computing only the blocks they reach: the gravity slots need no bias evaluation. ``live``
        (num_pairs,) bool, default all: the velocity pairs to polarise, as in :meth:`blocks`."""
        n, k = self._layout.n, NUM_PARAMETERS
        jacobian = self._jacobian(q)
        gravity_end = k * n
        pieces = [self._gravity(jacobian).ravel()] if start < gravity_end else []
        if stop is None or stop > gravity_end:
            J, C = self._motion(jacobian, live)
            pieces += [J.ravel(), C.ravel()]
        offset = 0 if start < gravity_end else gravity_end
        return np.concatenate(pieces)[start - offset : None if stop is None else stop - offset]

    def blocks(self, q: np.ndarray, live: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """G (10, n), upper-triangle J (10, p) and upper-triangle C (10, n, p) per parameter at q. ``live``
        (num_pairs,) bool, default all: the velocity pairs (j, k) to polarise; a pair left out is one whose
        coefficients vanish for every parameter and i, and is returned as zero (its diagonal b(e_j), then the
        zero vector, is not evaluated for the off-diagonal pairs of j either)."""
        jacobian = self._jacobian(q)
        return (self._gravity(jacobian), *self._motion(jacobian, live))

    def _jacobian(self, q: np.ndarray) -> np.ndarray:
        """Sets q (and zero velocities) in the context; the hand's spatial velocity Jacobian at F's origin,
        expressed in F (6, n)."""
        plant, context = self._plant, self._context
        plant.SetPositions(context, q)
        plant.SetVelocities(context, np.zeros(self._layout.n))
        return plant.CalcJacobianSpatialVelocity(
            context, JacobianWrtVariable.kV, self._M, np.zeros(3), plant.world_frame(), self._F
        )

    def _gravity(self, jacobian: np.ndarray) -> np.ndarray:
        R_FW = self._F.CalcPoseInWorld(self._context).rotation().matrix().T
        return -(jacobian.T @ gravity_wrench_regressor(R_FW @ self._gravity_W)).T  # (10, n)

    def _motion(self, jacobian: np.ndarray, live: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        plant, context, layout = self._plant, self._context, self._layout
        inertia = jacobian.T @ self._basis @ jacobian  # 𝒥ᵀ Φ(e_k) 𝒥: (10, n, n)
        rows, cols = layout.pairs
        J = inertia[:, rows, cols]
        velocities = np.array(layout.polarisation_velocities)  # (p, n)
        accelerations = np.zeros((layout.num_pairs, 2, 3))  # [rotational, translational] bias per velocity
        world = plant.world_frame()
        for index, u in enumerate(velocities):
            if live is None or live[index]:
                plant.SetVelocities(context, u)
                A = plant.CalcBiasSpatialAcceleration(
                    context, JacobianWrtVariable.kV, self._M, np.zeros(3), world, self._F
                )
                accelerations[index] = A.rotational(), A.translational()
        plant.SetVelocities(context, np.zeros(layout.n))
        wrenches = wrench_regressor(accelerations[:, 0], accelerations[:, 1], velocities @ jacobian[:3].T)
        bias = jacobian.T @ wrenches  # b(u) = 𝒥ᵀ Y(u) per polarisation velocity u: (p, n, 10)
        if live is not None:
            bias[~np.asarray(live, dtype=bool)] = 0.0  # a skipped u has no bias acceleration: its wrench is not b(u)
        diagonal = bias[layout.pair_of[rows, rows]], bias[layout.pair_of[cols, cols]]
        upper = np.where((rows == cols)[:, None, None], bias, 0.5 * (bias - diagonal[0] - diagonal[1]))  # (p, n, 10)
        if live is not None:
            upper[~np.asarray(live, dtype=bool)] = 0.0
        return J, np.transpose(upper, (2, 1, 0))


def detect_payload_dependence(robot: Robot, frame: PayloadFrame, *, seed: int = 0) -> Dependence:
    """Which joints the payload coefficients depend on: their gravity group and their inertia/velocity group."""
    evaluator = PayloadEvaluator(robot, frame)

    def evaluate(q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        G, J, C = evaluator.blocks(q)
        return G.ravel(), np.concatenate([J.ravel(), C.ravel()])

    return detect_group_dependence(robot, evaluate, seed=seed)
