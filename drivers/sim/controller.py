"""The simulated arm's 1 kHz control: ruckig jerk-limited Cartesian trajectories tracked by a
torque-mode Cartesian impedance controller (J^T K e - D v, plus gravity and Coriolis compensation, the
setpoint's acceleration fed forward through the inverse dynamics, and a null-space posture term), the way a
Franka's cascaded impedance controller runs and tracks its motion generator."""
from __future__ import annotations

from typing import Optional

import numpy as np
import pybullet as pb
import ruckig
from scipy.spatial.transform import Rotation

from drivers import frames
from drivers.sim.config import CartesianLimits, ControllerConfig
from drivers.sim.world import SimWorld


class CartesianTrajectory:
    """A time-optimal jerk-limited path from one pose to another: translation and a rotation about one axis."""

    def __init__(self, T_start: np.ndarray, T_goal: np.ndarray, limits: CartesianLimits, scale: float):
        self.T_start = T_start.copy()
        self.T_goal = T_goal.copy()
        self.delta_p = T_goal[:3, 3] - T_start[:3, 3]
        rv = Rotation.from_matrix(T_goal[:3, :3] @ T_start[:3, :3].T).as_rotvec()
        self.angle = float(np.linalg.norm(rv))
        self.axis = rv / self.angle if self.angle > 1e-12 else np.array([0.0, 0.0, 1.0])
        inp = ruckig.InputParameter(4)
        inp.current_position = [0.0, 0.0, 0.0, 0.0]
        inp.current_velocity = [0.0] * 4
        inp.current_acceleration = [0.0] * 4
        inp.target_position = [*self.delta_p.tolist(), self.angle]
        inp.target_velocity = [0.0] * 4
        inp.target_acceleration = [0.0] * 4
        s = scale * limits.relative_dynamics
        inp.max_velocity = [limits.velocity_m_s * s] * 3 + [limits.angular_velocity_rad_s * s]
        inp.max_acceleration = [limits.acceleration_m_s2 * s] * 3 + [limits.angular_acceleration_rad_s2 * s]
        inp.max_jerk = [limits.jerk_m_s3 * s] * 3 + [limits.angular_jerk_rad_s3 * s]
        self._traj = ruckig.Trajectory(4)
        result = ruckig.Ruckig(4).calculate(inp, self._traj)
        if result not in (ruckig.Result.Working, ruckig.Result.Finished):
            raise RuntimeError(f"ruckig could not plan the motion: {result}")
        self.duration_s = float(self._traj.duration)

    def at(self, t_s: float):
        """(T, linear velocity, angular velocity, linear acceleration, angular acceleration) at ``t_s``
        after the start (zero rates outside the trajectory's duration)."""
        t = min(max(t_s, 0.0), self.duration_s)
        pos, vel, acc = self._traj.at_time(t)
        T = np.eye(4)
        T[:3, 3] = self.T_start[:3, 3] + np.asarray(pos[:3])
        T[:3, :3] = frames.rotate_about(self.axis, pos[3]) @ self.T_start[:3, :3]
        return T, np.asarray(vel[:3]), self.axis * vel[3], np.asarray(acc[:3]), self.axis * acc[3]


def _pinv_of_transpose(J: np.ndarray) -> np.ndarray:
    """pinv(J^T) = (J J^T)^-1 J for the full-rank 6x7 Jacobian (a 6x6 solve, a tenth of an SVD's cost);
    the SVD pseudo-inverse where J J^T is singular or the solve is not finite."""
    try:
        out = np.linalg.solve(J @ J.T, J)
        if np.isfinite(out).all():
            return out
    except np.linalg.LinAlgError:
        pass
    return np.linalg.pinv(J.T)


class ImpedanceController:
    """Computes and applies the arm's joint torques each physics step toward a moving setpoint."""

    def __init__(self, world: SimWorld, config: ControllerConfig):
        self.world = world
        self.config = config
        self.T_d = world.T_R_G()
        self.v_d = np.zeros(3)
        self.w_d = np.zeros(3)
        self.a_d = np.zeros(3)
        self.alpha_d = np.zeros(3)
        self.set_stiffness(None)
        self._n_all = len(world.movable_joints)
        self._arm_cols = [world.movable_joints.index(j) for j in world.arm_joints]
        # The posture the null-space term keeps: the configuration the arm starts in (the IK solution of
        # the start pose), so it never pulls the wrist into its torque limits and leaks into the task.
        self._q_rest = world.joint_positions(world.arm_joints)
        self._tau_max = np.asarray(config.torque_limits_nm)

    def set_stiffness(self, translational: Optional[float], rotational: Optional[float] = None) -> None:
        c = self.config
        kt = c.translational_stiffness_n_per_m if translational is None else translational
        kr = c.rotational_stiffness_nm_per_rad if rotational is None else rotational
        self.K = np.diag([kt] * 3 + [kr] * 3)
        self.D = np.diag([2 * c.damping_ratio * np.sqrt(kt * c.effective_mass_kg)] * 3
                         + [2 * c.damping_ratio * np.sqrt(kr * c.effective_inertia_kgm2)] * 3)

    def is_compliant(self) -> bool:
        return bool(self.K[0, 0] != self.config.translational_stiffness_n_per_m
                    or self.K[3, 3] != self.config.rotational_stiffness_nm_per_rad)

    def hold(self, T: np.ndarray) -> None:
        self.T_d, self.v_d, self.w_d = T.copy(), np.zeros(3), np.zeros(3)
        self.a_d, self.alpha_d = np.zeros(3), np.zeros(3)

    def update(self) -> None:
        w = self.world
        cid = w.client
        states = pb.getJointStates(w.robot, w.movable_joints, physicsClientId=cid)
        q = [s[0] for s in states]
        qd = [s[1] for s in states]
        ls = pb.getLinkState(w.robot, w.tcp_link, computeLinkVelocity=1, computeForwardKinematics=1,
                             physicsClientId=cid)
        p, v, om = np.asarray(ls[4]), np.asarray(ls[6]), np.asarray(ls[7])
        R = np.reshape(pb.getMatrixFromQuaternion(ls[5]), (3, 3))
        e_p = self.T_d[:3, 3] - p
        e_r = frames.rotvec_fast(self.T_d[:3, :3] @ R.T)
        e = np.concatenate([e_p, e_r])
        de = np.concatenate([v - self.v_d, om - self.w_d])
        F = self.K @ e - self.D @ de
        zeros = [0.0] * self._n_all
        Jl, Ja = pb.calculateJacobian(w.robot, w.tcp_link, [0, 0, 0], q, zeros, zeros, physicsClientId=cid)
        J = np.vstack([np.asarray(Jl)[:, self._arm_cols], np.asarray(Ja)[:, self._arm_cols]])
        J_pinv_T = _pinv_of_transpose(J)
        # gravity and Coriolis, plus (feed-forward) the torques that give the setpoint's acceleration
        qdd = np.zeros(self._n_all)
        if self.config.acceleration_feedforward:
            # qdd = J^+ a_d, without the -J'q' term (about 0.015 m/s^2 against 0.65 m/s^2 at these speeds)
            qdd[self._arm_cols] = J_pinv_T.T @ np.concatenate([self.a_d, self.alpha_d])
        tau_bias = np.asarray(pb.calculateInverseDynamics(w.robot, q, qd, qdd.tolist(),
                                                          physicsClientId=cid))[self._arm_cols]
        qa = np.asarray(q)[self._arm_cols]
        qda = np.asarray(qd)[self._arm_cols]
        kn = self.config.nullspace_stiffness_nm_per_rad
        tau_posture = kn * (self._q_rest - qa) - 2 * np.sqrt(kn) * qda
        N = np.eye(7) - J.T @ J_pinv_T
        tau = J.T @ F + N @ tau_posture + tau_bias
        tau = np.clip(tau, -self._tau_max, self._tau_max)
        pb.setJointMotorControlArray(w.robot, w.arm_joints, pb.TORQUE_CONTROL, forces=tau.tolist(),
                                     physicsClientId=cid)

    def tracking_error(self):
        """(position error m, rotation error rad) between the setpoint and the measured TCP."""
        return frames.distance(self.T_d, self.world.T_R_G())
