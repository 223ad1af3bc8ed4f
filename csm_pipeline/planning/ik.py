"""Forward and inverse kinematics of the tool point T, fixed at ``p_FT`` in the robot's tool frame F.

Inverse kinematics is Drake's :class:`InverseKinematics`: the tool point on the target position and the tool
axes on the target orientation, joint limits as bounds, and a cost ‖q − q_seed‖², solved by SNOPT from the
seed, from the home pose and from mid-range; of the solutions that reach the target, the one nearest the
seed is returned, so successive targets seeded from the previous configuration stay on the same branch.
SNOPT meets the orientation constraint only to its feasibility tolerance (about 1e-3 rad), so each solution
is polished by Newton steps on the tool-point pose error (the spatial Jacobian, least squares) within the
joint limits, to 1e-6 m and 1e-6 rad.
"""

from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.tree import JacobianWrtVariable

from csm_pipeline.errors import ConfigError, InfeasibleMotionError
from csm_pipeline.robots import Robot

IK_POSITION_TOLERANCE_M = 1e-7
IK_ANGLE_TOLERANCE_RAD = 1e-6
ACCEPT_POSITION_M = 1e-6
ACCEPT_ANGLE_RAD = 1e-6
NEWTON_STEPS = 8


class ToolKinematics:
    """FK and IK of the tool point of one robot."""

    def __init__(self, robot: Robot, frame_name: str, p_FT: np.ndarray, source: str):
        plant = robot.plant
        if not plant.HasFrameNamed(frame_name, robot.model_instance):
            raise ConfigError(source, "tool.frame", frame_name, f"no frame of that name in robot {robot.spec.name!r}")
        self.robot = robot
        self.frame = plant.GetFrameByName(frame_name, robot.model_instance)
        self.p_FT = np.asarray(p_FT, dtype=float)
        self.X_FT = RigidTransform(self.p_FT)
        self._context = plant.CreateDefaultContext()
        self._lower = robot.spec.position_lower
        self._upper = robot.spec.position_upper
        self._home = np.asarray(robot.spec.home_q, dtype=float)
        # Drake's IK and solvers (about 50 ms to import) only when a plan is made, not in every command that
        # reads a plan's module
        from pydrake.solvers import SnoptSolver, Solve

        snopt = SnoptSolver()
        self._solve = snopt.Solve if snopt.available() and snopt.enabled() else Solve

    def pose(self, q: np.ndarray) -> RigidTransform:
        """X_WT at configuration q."""
        plant = self.robot.plant
        plant.SetPositions(self._context, self.robot.model_instance, q)
        return plant.CalcRelativeTransform(self._context, plant.world_frame(), self.frame) @ self.X_FT

    def points(self, qs: np.ndarray) -> np.ndarray:
        """p_WT for each row of ``qs`` (m×n → m×3)."""
        return np.array([self.pose(q).translation() for q in qs])

    def solve(self, X_WT: RigidTransform, seed: np.ndarray) -> np.ndarray:
        """The configuration nearest ``seed`` found to put the tool point at ``X_WT`` within joint limits."""
        seed = np.asarray(seed, dtype=float)
        reached = []
        closest = (np.inf, np.inf)
        for start in (seed, self._home, 0.5 * (self._lower + self._upper)):
            q_drake = self._drake_ik(X_WT, seed, start)
            q = self._polish(q_drake, X_WT)
            position_error, angle_error = self._errors(q, X_WT)
            if position_error <= ACCEPT_POSITION_M and angle_error <= ACCEPT_ANGLE_RAD:
                reached.append(q)
                continue
            for miss in (self._errors(q_drake, X_WT), (position_error, angle_error)):
                if miss[0] + 0.1 * miss[1] < closest[0] + 0.1 * closest[1]:
                    closest = miss
        if reached:
            return min(reached, key=lambda q: float(np.linalg.norm(q - seed)))
        raise InfeasibleMotionError(
            "no configuration within the joint limits reaches it (outside the arm's reach or joint limits): "
            f"the closest found misses by {closest[0] * 1e3:.3f} mm and {np.degrees(closest[1]):.3f} deg"
        )

    def _drake_ik(self, X_WT: RigidTransform, seed: np.ndarray, start: np.ndarray) -> np.ndarray:
        from pydrake.multibody.inverse_kinematics import InverseKinematics

        plant = self.robot.plant
        ik = InverseKinematics(plant, with_joint_limits=True)
        p = X_WT.translation()
        ik.AddPositionConstraint(
            self.frame, self.p_FT, plant.world_frame(), p - IK_POSITION_TOLERANCE_M, p + IK_POSITION_TOLERANCE_M
        )
        ik.AddOrientationConstraint(
            plant.world_frame(), X_WT.rotation(), self.frame, RotationMatrix(), IK_ANGLE_TOLERANCE_RAD
        )
        prog = ik.get_mutable_prog()
        prog.AddQuadraticErrorCost(np.eye(len(seed)), seed, ik.q())
        initial = np.clip(start, self._lower, self._upper)
        result = self._solve(prog, initial)
        return np.clip(result.GetSolution(ik.q()), self._lower, self._upper)

    def _polish(self, q: np.ndarray, X_WT: RigidTransform) -> np.ndarray:
        """Newton steps on the pose error [rotation vector; position] expressed in the world."""
        plant = self.robot.plant
        for _ in range(NEWTON_STEPS):
            X = self.pose(q)
            rotation = X_WT.rotation().multiply(X.rotation().inverse()).ToAngleAxis()
            error = np.concatenate([rotation.axis() * rotation.angle(), X_WT.translation() - X.translation()])
            if np.abs(error).max() < 1e-12:
                break
            J = plant.CalcJacobianSpatialVelocity(
                self._context, JacobianWrtVariable.kV, self.frame, self.p_FT, plant.world_frame(), plant.world_frame()
            )
            q = np.clip(q + np.linalg.lstsq(J, error, rcond=None)[0], self._lower, self._upper)
        return q

    def _errors(self, q: np.ndarray, X_WT: RigidTransform) -> tuple[float, float]:
        X = self.pose(q)
        position_error = float(np.linalg.norm(X.translation() - X_WT.translation()))
        angle_error = float(abs(X.rotation().InvertAndCompose(X_WT.rotation()).ToAngleAxis().angle()))
        return position_error, angle_error
