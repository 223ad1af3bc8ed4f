"""The frame the payload parameters of a table are taken in (see :mod:`csm_pipeline.table.payload`). Plain numpy."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from csm_pipeline.robots.inertial_parameters import pack, rotate, rotation_about, skew, transform, unpack


@dataclass(frozen=True)
class PayloadFrame:
    """Where the table's payload parameters are taken. ``body``: the hand body (carries the tool frame);
    ``joint``: index of the revolute joint whose parent-side frame F is the payload frame, or −1 for the hand
    body's frame; ``axis``: that joint's unit axis (in F and in its child-side frame M); ``R_MB``, ``p_MB``:
    the hand body's fixed pose in M (m)."""

    body: str
    joint: int
    axis: np.ndarray
    R_MB: np.ndarray
    p_MB: np.ndarray

    def in_joint_frame(self, pi_B: np.ndarray) -> np.ndarray:
        """π_M: the part's parameters in the joint's child-side frame M (fixed to the hand)."""
        return transform(pi_B, self.R_MB, self.p_MB)

    def turn(self, pi_M: np.ndarray, q: np.ndarray) -> np.ndarray:
        """π_F from π_M at joint positions q: F and M share their origin, the joint turns M about the axis."""
        if self.joint < 0:
            return pi_M
        return rotate(pi_M, rotation_about(self.axis, float(q[self.joint])))

    def turning(self, pi_M: np.ndarray) -> np.ndarray:
        """(6, 10) T with :meth:`turn` (π_M, q) = [1, s, c, s², s·c, c²] @ T, s and c the sine and cosine of
        the joint's angle (a revolute payload joint; the control loop's path: two numpy calls per tick).
        Exact, not fitted: Rodrigues' R = A₀ + s A₁ + c A₂ (A₀ = 1 + K², A₁ = K, A₂ = −K², K = [axis]×)
        makes R h affine and R I Rᵀ quadratic in (s, c)."""
        m, h, inertia = unpack(pi_M)
        K = skew(self.axis)
        A = (np.eye(3) + K @ K, K, -K @ K)
        out = np.zeros((6, len(pi_M)))
        for row, (i, j) in enumerate(((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))):
            rotated = A[i] @ inertia @ A[j].T
            if i != j:
                rotated = rotated + A[j] @ inertia @ A[i].T
            out[row] = pack(m if row == 0 else 0.0, A[j] @ h if i == 0 else np.zeros(3), rotated)
        return out

    def to_dict(self) -> dict:
        return {
            "body": self.body,
            "joint": self.joint,
            "axis": self.axis.tolist(),
            "R_MB": self.R_MB.tolist(),
            "p_MB": self.p_MB.tolist(),
        }

    @staticmethod
    def from_dict(data: dict) -> PayloadFrame:
        return PayloadFrame(
            str(data["body"]),
            int(data["joint"]),
            np.asarray(data["axis"], dtype=float),
            np.asarray(data["R_MB"], dtype=float),
            np.asarray(data["p_MB"], dtype=float),
        )
