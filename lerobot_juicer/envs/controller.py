"""Absolute end-effector pose -> arm joint targets, by damped least-squares differential IK.

Runs once per 10 Hz control step on a scratch MjData (the simulation's data is never touched), seeded with
the last *commanded* joint targets (the actuators' ctrl), which keeps the solution continuous in time.
Parameters are the ones the one_leg prototype measured (reference/one_leg_prototype.md §2): a small damping
(lambda 0.01) and a weak nullspace pull toward HOME; larger values leak nullspace motion into the task and
leave a mm-level steady error.
"""

from __future__ import annotations

import mujoco
import numpy as np



class DiffIKController:
    def __init__(
        self,
        model: mujoco.MjModel,
        site: str,
        arm_joints: list[str],
        home_qpos: np.ndarray,
        damping: float = 0.01,
        nullspace_gain: float = 0.05,
        max_iterations: int = 15,
        pos_tolerance: float = 1e-5,
        rot_tolerance: float = 1e-4,
        max_joint_step: float = 0.2,
    ):
        self.model = model
        self.scratch = mujoco.MjData(model)
        self.site_id = model.site(site).id
        self.qpos_adr = np.array([model.jnt_qposadr[model.joint(j).id] for j in arm_joints])
        self.dof_adr = np.array([model.jnt_dofadr[model.joint(j).id] for j in arm_joints])
        ranges = np.array([model.jnt_range[model.joint(j).id] for j in arm_joints])
        self.q_low, self.q_high = ranges[:, 0] + 1e-3, ranges[:, 1] - 1e-3
        self.home = np.asarray(home_qpos, dtype=np.float64)
        self.damping = damping
        self.nullspace_gain = nullspace_gain
        self.max_iterations = max_iterations
        self.pos_tolerance = pos_tolerance
        self.rot_tolerance = rot_tolerance
        self.max_joint_step = max_joint_step
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))
        self._damping_eye = (damping**2) * np.eye(6)
        self._q_target, self._q_site, self._q_err = np.zeros(4), np.zeros(4), np.zeros(4)

    def solve(self, q_seed: np.ndarray, target_pos: np.ndarray, target_rot: np.ndarray) -> np.ndarray:
        """Joint targets (7,) that put the site at (target_pos, target_rot), starting from q_seed."""
        m, d = self.model, self.scratch
        q = np.clip(np.asarray(q_seed, dtype=np.float64).copy(), self.q_low, self.q_high)
        mujoco.mju_mat2Quat(self._q_target, np.ascontiguousarray(target_rot, dtype=np.float64).ravel())
        err = np.empty(6)
        for _ in range(self.max_iterations):
            d.qpos[self.qpos_adr] = q
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            err[:3] = target_pos - d.site_xpos[self.site_id]
            # Orientation error as a world-frame rotation vector: q_err = q_target * conj(q_site).
            mujoco.mju_mat2Quat(self._q_site, d.site_xmat[self.site_id])
            mujoco.mju_negQuat(self._q_site, self._q_site)
            mujoco.mju_mulQuat(self._q_err, self._q_target, self._q_site)
            mujoco.mju_quat2Vel(err[3:], self._q_err, 1.0)
            if np.dot(err[:3], err[:3]) < self.pos_tolerance**2 and np.dot(err[3:], err[3:]) < self.rot_tolerance**2:
                break
            mujoco.mj_jacSite(m, d, self._jacp, self._jacr, self.site_id)
            jac = np.vstack([self._jacp[:, self.dof_adr], self._jacr[:, self.dof_adr]])
            j_pinv = jac.T @ np.linalg.inv(jac @ jac.T + self._damping_eye)
            # Nullspace pull toward HOME keeps the elbow away from joint limits.
            dq = j_pinv @ err + self.nullspace_gain * (self.home - q - j_pinv @ (jac @ (self.home - q)))
            q = np.clip(q + dq, self.q_low, self.q_high)
        step = np.clip(q - q_seed, -self.max_joint_step, self.max_joint_step)
        return np.clip(q_seed + step, self.q_low, self.q_high)
