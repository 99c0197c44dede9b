"""Kinematics of the Panda TCP on the pinocchio model: FK, Jacobian, manipulability m(q).

The arm has n = 7 revolute joints q [rad]; the fingers do not move the TCP frame
``panda_hand_tcp`` and are locked out of the model here (q has 7 entries).

Manipulability (Yoshikawa 1985, the paper's Sec. "Singularity-aware Guidance Field")::

    m(q) = sqrt(det(J(q) J(q)ᵀ)),   J ∈ R^{6×7}  (LOCAL_WORLD_ALIGNED: rows vx, vy, vz, ωx, ωy, ωz)

Which rows of J: all six. The paper's IAGF acts in the desk plane, but the controller of this
product (:mod:`iagf.sim.controller`) holds the TCP height z and the tool-down orientation stiffly
while the operator moves x, y; all six task directions must therefore stay controllable, and the
arm becomes uncontrollable for that task as soon as *any* of them loses rank (e.g. the wrist
aligning joints 5 and 7, the elbow straightening at the edge of reach). The planar 2-row measure
would miss the wrist singularity and the orientation rows; the 6-D measure sees them all. Units
mix [m/rad] and [1]; with the Panda's ~0.3–0.4 m links m is of order 0.1 in good poses. The
thresholds m_th = 0.05 and m_crit = 0.025 of :class:`iagf.config.IAGFConfig` are chosen for this
6-D measure (the values each layout gives: :mod:`iagf.sim.scene`).

Gradient with respect to the end-effector position: ∂m/∂q_i = m · tr((J Jᵀ)⁻¹ (∂J/∂q_i) Jᵀ)
from the analytic derivative of the geometric Jacobian, mapped to the TCP position by the
minimum-norm joint motion of the translational Jacobian J_p (3×7)::

    ∇_x m = (J_p⁺)ᵀ ∂m/∂q      [1/m]   (∂m along δx when q moves by δq = J_p⁺ δx)

It points toward higher manipulability and is defined at rest, unlike the paper's
sign(Δm)·Δx, so it can serve as the singularity direction v_r,S when the arm does not move.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

from iagf.control import all_finite
from iagf.errors import IAGFError
from iagf.robot.model import FINGER_JOINTS, TCP_FRAME, load_pinocchio_model

#: Tool pointing down: TCP x along world x, TCP z along world −z (hand closes along world y).
R_TOOL_DOWN: NDArray[np.float64] = np.diag([1.0, -1.0, -1.0])

#: The SRDF "default" (ready) pose of the arm [rad].
Q_READY: NDArray[np.float64] = np.array([0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4])


@dataclass(frozen=True)
class Pose:
    """A rigid transform: position p [m] (3,) and rotation matrix R (3, 3), world frame."""

    p: NDArray[np.float64]
    R: NDArray[np.float64]


@lru_cache(maxsize=1)
def _arm_model():
    """The 7-joint reduced pinocchio model (fingers locked), built once per process.

    Kinematics only read the model (all results go to each instance's own ``pinocchio.Data``),
    so every instance shares it and the URDF is parsed once.
    """
    import pinocchio as pin

    full = load_pinocchio_model()
    lock = [full.getJointId(name) for name in FINGER_JOINTS]
    return pin.buildReducedModel(full, lock, pin.neutral(full))


class PandaKinematics:
    """Pinocchio kinematics of the 7-DOF Panda arm to the TCP frame ``panda_hand_tcp``.

    ``model`` is shared by every instance of the process (read only); ``data`` is this one's.
    """

    def __init__(self) -> None:
        import pinocchio as pin

        self._pin = pin
        self.model = _arm_model()
        self.data = self.model.createData()
        self.frame_id = self.model.getFrameId(TCP_FRAME)
        self.nq = self.model.nq
        assert self.nq == 7
        self.q_lower = self.model.lowerPositionLimit.copy()
        self.q_upper = self.model.upperPositionLimit.copy()
        self._joint_ids = [self.model.getJointId(f"panda_joint{i}") for i in range(1, 8)]

    # ------------------------------------------------------------------ checks
    def _q(self, q: ArrayLike) -> NDArray[np.float64]:
        q = np.asarray(q, dtype=np.float64)
        if q.shape != (7,):
            raise IAGFError(f"q must have shape (7,) [rad], got {q.shape}")
        if not all_finite(q):
            raise IAGFError(f"q must be finite, got {q.tolist()}")
        return q

    # ------------------------------------------------------------------ kinematics
    def fk(self, q: ArrayLike) -> Pose:
        """TCP pose in the base/world frame for joint angles q [rad] (7,)."""
        q = self._q(q)
        pin = self._pin
        pin.framesForwardKinematics(self.model, self.data, q)
        M = self.data.oMf[self.frame_id]
        return Pose(p=M.translation.copy(), R=M.rotation.copy())

    def jacobian(self, q: ArrayLike) -> NDArray[np.float64]:
        """The 6×7 TCP Jacobian in LOCAL_WORLD_ALIGNED (rows v [m/s], ω [rad/s] per q̇ [rad/s])."""
        q = self._q(q)
        pin = self._pin
        return pin.computeFrameJacobian(
            self.model, self.data, q, self.frame_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        ).copy()

    def manipulability(self, q: ArrayLike) -> float:
        """m(q) = sqrt(det(J Jᵀ)) of the 6×7 TCP Jacobian (see the module docstring)."""
        J = self.jacobian(q)
        return float(np.sqrt(max(np.linalg.det(J @ J.T), 0.0)))

    def _jacobian_derivatives(self, q: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
        """J (6,7) and dJ[i] = ∂J/∂q_i (7,6,7) of the geometric Jacobian (revolute chain).

        Columns J_j = [z_j × (p_e − p_j); z_j]. For i < j the joint i rotates both z_j and
        (p_e − p_j): ∂J_j/∂q_i = [z_i × (z_j × (p_e − p_j)); z_i × z_j]; for i ≥ j only p_e
        moves: ∂J_j/∂q_i = [z_j × (z_i × (p_e − p_i)); 0].
        """
        pin = self._pin
        pin.framesForwardKinematics(self.model, self.data, q)
        p_e = self.data.oMf[self.frame_id].translation
        z = np.array([self.data.oMi[j].rotation[:, 2] for j in self._joint_ids])
        p = np.array([self.data.oMi[j].translation for j in self._joint_ids])
        r = p_e - p  # (7, 3)
        J = np.vstack([np.cross(z, r).T, z.T])
        zi = z[:, None, :]  # joint i along axis 0, joint j along axis 1
        upper = np.triu(np.ones((7, 7), dtype=bool), k=1)[:, :, None]  # i < j
        zj_x_rj = np.cross(z, r)[None, :, :]  # z_j × (p_e − p_j)
        zi_x_ri = np.cross(z, r)[:, None, :]  # z_i × (p_e − p_i)
        d_lin = np.where(upper, np.cross(zi, zj_x_rj), np.cross(z[None, :, :], zi_x_ri))
        d_ang = np.where(upper, np.cross(zi, z[None, :, :]), 0.0)
        dJ = np.concatenate([d_lin, d_ang], axis=2).transpose(0, 2, 1)  # (i, row, j)
        return J, dJ

    def manipulability_joint_gradient(self, q: ArrayLike) -> NDArray[np.float64]:
        """∂m/∂q (7,) [1/rad]: m · tr((J Jᵀ)⁻¹ ∂J/∂q_i Jᵀ)."""
        q = self._q(q)
        J, dJ = self._jacobian_derivatives(q)
        A = J @ J.T
        m = float(np.sqrt(max(np.linalg.det(A), 0.0)))
        Ainv_J = np.linalg.solve(A, J)  # (6, 7)
        return m * np.einsum("ikj,kj->i", dJ, Ainv_J)

    def manipulability_gradient(self, q: ArrayLike) -> NDArray[np.float64]:
        """∇_x m (3,) [1/m]: ∂m/∂q mapped through the pseudo-inverse of J_p (module docstring)."""
        q = self._q(q)
        g_q = self.manipulability_joint_gradient(q)
        Jp = self.jacobian(q)[:3]
        return np.linalg.pinv(Jp).T @ g_q

    # ------------------------------------------------------------------ inverse kinematics
    def inverse_kinematics(
        self,
        p: ArrayLike,
        *,
        R: ArrayLike = R_TOOL_DOWN,
        q0: ArrayLike = Q_READY,
        q_posture: ArrayLike = Q_READY,
        posture_gain: float = 0.1,
        tol: float = 1e-9,
        max_iter: int = 500,
        damping: float = 1e-4,
    ) -> NDArray[np.float64]:
        """Joint angles putting the TCP at position p [m] with rotation R (damped least squares).

        Starts at q0; the null space pulls toward q_posture with gain posture_gain, the same
        posture the controller's null-space task uses. Raises :class:`IAGFError` if the pose is
        not reached within 1e-6 m / 1e-5 rad (unreachable or singular).
        """
        pin = self._pin
        p = np.asarray(p, dtype=np.float64)
        R = np.asarray(R, dtype=np.float64)
        if p.shape != (3,) or not all_finite(p):
            raise IAGFError(f"p must be a finite (3,) position [m], got {p!r}")
        q = self._q(q0).copy()
        qp = self._q(q_posture)
        err = np.inf
        for it in range(max_iter):
            pin.framesForwardKinematics(self.model, self.data, q)
            cur = self.data.oMf[self.frame_id]
            e = np.concatenate([p - cur.translation, pin.log3(R @ cur.rotation.T)])
            err = float(np.linalg.norm(e))
            if err < tol:
                break
            J = pin.computeFrameJacobian(
                self.model, self.data, q, self.frame_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
            )
            # The last third of the iterations polishes without damping or posture pull.
            polish = it > 2 * max_iter // 3 or err < 1e-4
            lam = 0.0 if polish else damping
            Jinv = J.T @ np.linalg.inv(J @ J.T + lam * np.eye(6))
            dq = Jinv @ e
            if not polish:
                dq = dq + (np.eye(7) - Jinv @ J) @ (posture_gain * (qp - q))
            q = np.clip(q + dq, self.q_lower, self.q_upper)
        pin.framesForwardKinematics(self.model, self.data, q)
        cur = self.data.oMf[self.frame_id]
        if np.linalg.norm(cur.translation - p) > 1e-6 or np.linalg.norm(pin.log3(R @ cur.rotation.T)) > 1e-5:
            raise IAGFError(f"inverse_kinematics: TCP pose at p={p.tolist()} [m] not reachable (residual {err:.2e})")
        return q
