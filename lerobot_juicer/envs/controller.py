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

from lerobot_juicer.geometry import rotation_error_vec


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

    def solve(self, q_seed: np.ndarray, target_pos: np.ndarray, target_rot: np.ndarray) -> np.ndarray:
        """Joint targets (7,) that put the site at (target_pos, target_rot), starting from q_seed."""
        d = self.scratch
        q = np.clip(np.asarray(q_seed, dtype=np.float64).copy(), self.q_low, self.q_high)
        eye = np.eye(6)
        for _ in range(self.max_iterations):
            d.qpos[self.qpos_adr] = q
            mujoco.mj_kinematics(self.model, d)
            mujoco.mj_comPos(self.model, d)
            pos = d.site_xpos[self.site_id]
            rot = d.site_xmat[self.site_id].reshape(3, 3)
            err_p = target_pos - pos
            err_r = rotation_error_vec(target_rot, rot)
            if np.linalg.norm(err_p) < self.pos_tolerance and np.linalg.norm(err_r) < self.rot_tolerance:
                break
            mujoco.mj_jacSite(self.model, d, self._jacp, self._jacr, self.site_id)
            jac = np.vstack([self._jacp[:, self.dof_adr], self._jacr[:, self.dof_adr]])
            err = np.concatenate([err_p, err_r])
            jjt = jac @ jac.T + (self.damping**2) * eye
            dq = jac.T @ np.linalg.solve(jjt, err)
            # Nullspace pull toward HOME keeps the elbow away from joint limits.
            j_pinv = jac.T @ np.linalg.inv(jjt)
            dq += (np.eye(len(q)) - j_pinv @ jac) @ (self.nullspace_gain * (self.home - q))
            q = np.clip(q + dq, self.q_low, self.q_high)
        step = np.clip(q - q_seed, -self.max_joint_step, self.max_joint_step)
        return np.clip(q_seed + step, self.q_low, self.q_high)
