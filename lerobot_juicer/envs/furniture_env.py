"""The gymnasium env: a furniture task in MuJoCo, a Panda under absolute end-effector pose control at 10 Hz.

Action (10-D float32, robot base frame): target EE position (3, m; clipped to FurnitureBench's workspace),
target EE orientation as 6-D rotation (6: first two columns of R), gripper (1: > 0 close, <= 0 open to the
task's maximum width). Each step solves differential IK once and moves the arm's joint-position actuators to
the solution, ramped over the 50 physics substeps (dt 2 ms) of the 100 ms step.

Observations by `obs_type`:
- `state`: {"agent_pos" (16), "environment_state" (7 per part)}; nothing is rendered;
- `pixels_agent_pos`: {"pixels": {"front", "wrist"} uint8 HxWx3, "agent_pos"};
- `pixels_state`: both.
agent_pos = EE position (3), EE 6-D rotation (6), EE linear velocity (3, m/s), EE angular velocity (3, rad/s,
both world-aligned), gripper width (1, m). environment_state = per part in the task's order: position (3) and
quaternion (w, x, y, z; w >= 0), robot base frame.

Fastening is physical (reference/mujoco.md §5): when a peg sits in a hole at the thread start, straight and
centred, the env welds it to that hole's virtual nut; turning it then screws it down. The weld's relative
pose is a model parameter, so `get_state()` saves it next to MuJoCo's integration state.
"""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np

from lerobot_juicer.envs import robot
from lerobot_juicer.envs.controller import DiffIKController
from lerobot_juicer.envs.furniture import make_task
from lerobot_juicer.envs.furniture.base import body_pose
from lerobot_juicer.envs.scene import CAMERAS, build_scene
from lerobot_juicer.geometry import mat_to_quat, mat_to_rot6d, rot6d_to_mat

CONTROL_HZ = 10
OBS_TYPES = ("pixels_agent_pos", "state", "pixels_state")
ACTION_DIM = 10
AGENT_POS_DIM = 16
STATE_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION
RAMP_CHUNKS = 10  # 50 substeps of 2 ms: targets move every 10 ms


class FurnitureEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": CONTROL_HZ}

    def __init__(
        self,
        task: str = "one_leg",
        obs_type: str = "pixels_agent_pos",
        randomness: str = "low",
        image_height: int = 240,
        image_width: int = 320,
        episode_length: int | None = None,
        render_mode: str | None = "rgb_array",
        clearance: float | None = None,
    ):
        if obs_type not in OBS_TYPES:
            raise ValueError(f"obs_type must be one of {OBS_TYPES}, got {obs_type!r}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be 'rgb_array' or None, got {render_mode!r}")
        if image_height < 16 or image_width < 16:
            raise ValueError(f"image size must be at least 16x16, got {image_height}x{image_width}")
        task_kwargs = {} if clearance is None else {"clearance": clearance}
        self.task = make_task(task, **task_kwargs)
        self.task.sample_initial_poses(np.random.default_rng(0), randomness)  # validates `randomness` early
        self.task_name = task
        self.task_description = self.task.task_description
        self.obs_type = obs_type
        self.randomness = randomness
        self.render_mode = render_mode
        self.image_height, self.image_width = image_height, image_width
        self._max_episode_steps = int(episode_length or self.task.episode_length)
        if self._max_episode_steps <= 0:
            raise ValueError(f"episode_length must be positive, got {episode_length}")

        self.model = build_scene(self.task, image_height, image_width).compile()
        self.data = mujoco.MjData(self.model)
        self.n_substeps = int(round(1.0 / CONTROL_HZ / self.model.opt.timestep))
        m = self.model
        self._arm_act = np.array([i for i in range(m.nu) if m.actuator_trntype[i] == mujoco.mjtTrn.mjTRN_JOINT
                                  and m.joint(m.actuator_trnid[i, 0]).name in robot.ARM_JOINTS])
        self._finger_act = np.array([i for i in range(m.nu)
                                     if m.joint(m.actuator_trnid[i, 0]).name in robot.FINGER_JOINTS])
        self._arm_qpos = np.array([m.jnt_qposadr[m.joint(j).id] for j in robot.ARM_JOINTS])
        self._finger_qpos = np.array([m.jnt_qposadr[m.joint(j).id] for j in robot.FINGER_JOINTS])
        self._ee_site = m.site(robot.EE_SITE).id
        self._part_body = {p: m.body(p).id for p in self.task.parts}
        self._part_qpos = {p: m.jnt_qposadr[m.body_jntadr[b]] for p, b in self._part_body.items()}
        self._part_dof = {p: m.jnt_dofadr[m.body_jntadr[b]] for p, b in self._part_body.items()}
        self._locks = [(f, m.equality(f.lock).id) for f in self.task.fastenings]
        self._lock_eq_ids = np.array([i for _, i in self._locks], dtype=int)
        self._nut_joints = {f.nut: (m.joint(f"{f.nut}_hinge").id, m.joint(f"{f.nut}_slide").id) for f in self.task.fastenings}
        self._default_eq_data = m.eq_data.copy()
        self.controller = DiffIKController(m, robot.EE_SITE, robot.ARM_JOINTS, robot.HOME_QPOS)
        self._state_size = mujoco.mj_stateSize(m, STATE_SPEC)
        self._renderer: mujoco.Renderer | None = None
        self._elapsed = 0

        # Positions outside the workspace are clipped; the 6-D rotation is normalised (Gram-Schmidt).
        self.action_space = gym.spaces.Box(
            np.concatenate([robot.WORKSPACE_LOW, -np.ones(7)]).astype(np.float32),
            np.concatenate([robot.WORKSPACE_HIGH, np.ones(7)]).astype(np.float32),
        )
        spaces = {}
        if obs_type in ("pixels_agent_pos", "pixels_state"):
            img = gym.spaces.Box(0, 255, (image_height, image_width, 3), np.uint8)
            spaces["pixels"] = gym.spaces.Dict({cam: img for cam in CAMERAS})
        spaces["agent_pos"] = gym.spaces.Box(-np.inf, np.inf, (AGENT_POS_DIM,), np.float32)
        if obs_type in ("state", "pixels_state"):
            spaces["environment_state"] = gym.spaces.Box(-np.inf, np.inf, (7 * len(self.task.parts),), np.float32)
        self.observation_space = gym.spaces.Dict(spaces)

    # --- gymnasium API ---------------------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        m.eq_data[:] = self._default_eq_data
        d.qpos[self._arm_qpos] = robot.HOME_QPOS
        d.ctrl[self._arm_act] = robot.HOME_QPOS
        open_width = self.task.max_gripper_width / 2
        d.qpos[self._finger_qpos] = open_width
        d.ctrl[self._finger_act] = open_width
        for part, (pos, rot) in self.task.sample_initial_poses(self.np_random, self.randomness).items():
            self._write_part_pose(part, pos, rot)
        mujoco.mj_forward(m, d)
        self._elapsed = 0
        return self.observation(), self._info(physics_unstable=False)

    def step(self, action):
        pos, rot, close = self._parse_action(action)
        m, d = self.model, self.data
        q_seed = d.ctrl[self._arm_act].copy()
        q_goal = self.controller.solve(q_seed, pos, rot)
        d.ctrl[self._finger_act] = 0.0 if close else self.task.max_gripper_width / 2
        backup = self.get_state()
        bad_before = self._instability_warnings()
        # The joint targets ramp to the IK solution in RAMP_CHUNKS stages: smooth motion, few Python calls.
        per_chunk = self.n_substeps // RAMP_CHUNKS
        for k in range(1, RAMP_CHUNKS + 1):
            d.ctrl[self._arm_act] = q_seed + (q_goal - q_seed) * (k / RAMP_CHUNKS)
            mujoco.mj_step(m, d, per_chunk)
        # MuJoCo resets the data itself on a blow-up and only counts a warning: check the counters and values.
        unstable = bool(self._instability_warnings() > bad_before
                        or not np.all(np.isfinite(d.qpos)) or not np.all(np.isfinite(d.qvel)))
        if unstable:  # keep the last good scene so observations stay finite; the episode ends
            self.set_state(backup)
        else:
            # mj_step leaves poses and cameras at the start of its last substep: bring them to the new state,
            # so that the observation is a function of get_state() (as after set_state).
            mujoco.mj_forward(m, d)
            self._engage_threads()
        self._elapsed += 1
        info = self._info(physics_unstable=unstable)
        success = (not unstable) and info["is_success"]
        truncated = unstable or self._elapsed >= self._max_episode_steps
        return self.observation(), float(success), success, truncated, info

    def render(self):
        return self.render_camera("front")

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # --- state ---------------------------------------------------------------------------------------------

    def get_state(self) -> np.ndarray:
        """Flat float64 vector: MuJoCo's integration state, then each lock's weld relpose (7 per lock)."""
        state = np.empty(self._state_size)
        mujoco.mj_getState(self.model, self.data, state, STATE_SPEC)
        return np.concatenate([state, self.model.eq_data[self._lock_eq_ids, 3:10].ravel()])

    def set_state(self, state) -> None:
        state = np.asarray(state, dtype=np.float64)
        expected = self._state_size + 7 * len(self._lock_eq_ids)
        if state.shape != (expected,):
            raise ValueError(f"state must have shape ({expected},) for task {self.task_name!r}, got {state.shape}")
        mujoco.mj_setState(self.model, self.data, state[: self._state_size], STATE_SPEC)
        self.model.eq_data[self._lock_eq_ids, 3:10] = state[self._state_size:].reshape(-1, 7)
        mujoco.mj_forward(self.model, self.data)

    @property
    def state_dim(self) -> int:
        return self._state_size + 7 * len(self._lock_eq_ids)

    # --- task queries (used by the expert, the tests and `info`) ----------------------------------------------

    def part_pose(self, part: str) -> np.ndarray:
        return body_pose(self.data, self._part_body[part])

    def ee_pose(self) -> np.ndarray:
        t = np.eye(4)
        t[:3, :3] = self.data.site_xmat[self._ee_site].reshape(3, 3)
        t[:3, 3] = self.data.site_xpos[self._ee_site]
        return t

    def screw_progress(self, nut: str) -> float:
        """How far the nut has turned: 0 at the thread start, 1 at its stop (the hinge's lower limit)."""
        hinge, _ = self._nut_joints[nut]
        return float(self.data.qpos[self.model.jnt_qposadr[hinge]] / self.model.jnt_range[hinge, 0])

    def fastened_into(self, part: str):
        """The fastening (hole) `part` is welded into, or None."""
        for f, eq in self._locks:
            if f.part == part and self.data.eq_active[eq]:
                return f
        return None

    def is_fastened(self, part: str) -> bool:
        """Welded into a hole and screwed to within `task.fastened_tolerance` of the stop."""
        f = self.fastened_into(part)
        return f is not None and self.screw_progress(f.nut) >= 1.0 - self.task.fastened_tolerance

    def assembled_pairs(self) -> list[tuple[str, str]]:
        return [(a, b) for a, b in self.task.assembly_pairs
                if self.is_fastened(b) and self.task.pair_assembled(self.part_pose(a), self.part_pose(b), (a, b))]

    def is_success(self) -> bool:
        return len(self.assembled_pairs()) == len(self.task.assembly_pairs)

    def set_part_pose(self, part: str, pose: np.ndarray) -> None:
        """Place a part (4x4 pose, robot base frame) at rest; for tests and debugging."""
        self._write_part_pose(part, pose[:3, 3], pose[:3, :3])
        mujoco.mj_forward(self.model, self.data)

    def fasten(self, part: str, hole: str, screwed: bool = True) -> None:
        """Weld `part` into `hole` where it is now, with the nut at its stop (`screwed`) or at the thread start."""
        f = next((f for f, _ in self._locks if f.part == part and f.hole == hole), None)
        if f is None:
            raise ValueError(f"{part!r} has no fastening into {hole!r} in task {self.task_name!r}")
        hinge, slide = self._nut_joints[f.nut]
        for j in (hinge, slide):
            self.data.qpos[self.model.jnt_qposadr[j]] = self.model.jnt_range[j, 0] if screwed else 0.0
        mujoco.mj_forward(self.model, self.data)
        self._activate_lock(f)

    # --- internals --------------------------------------------------------------------------------------------

    def _instability_warnings(self) -> int:
        w = self.data.warning
        return int(sum(w[k].number for k in (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL,
                                              mujoco.mjtWarning.mjWARN_BADQACC)))

    def _parse_action(self, action):
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (ACTION_DIM,):
            raise ValueError(f"action must have shape ({ACTION_DIM},), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite, got {a.tolist()}")
        pos = np.clip(a[:3], robot.WORKSPACE_LOW, robot.WORKSPACE_HIGH)
        try:
            rot = rot6d_to_mat(a[3:9])
        except ValueError as e:
            raise ValueError(f"action[3:9] is not a valid 6-D rotation: {a[3:9].tolist()}") from e
        return pos, rot, a[9] > 0

    def _write_part_pose(self, part, pos, rot):
        adr, dof = self._part_qpos[part], self._part_dof[part]
        self.data.qpos[adr:adr + 3] = pos
        self.data.qpos[adr + 3:adr + 7] = mat_to_quat(rot)
        self.data.qvel[dof:dof + 6] = 0.0

    def _engage_threads(self) -> None:
        """Weld a peg to its hole's nut once it sits at the thread start: centred, deep enough and straight."""
        used = {f.nut for f, eq in self._locks if self.data.eq_active[eq]}
        busy = {f.part for f, eq in self._locks if self.data.eq_active[eq]}
        for f, eq in self._locks:
            if f.nut in used or f.part in busy:
                continue
            part, owner = self.part_pose(f.part), self.part_pose(f.owner)
            tip = part[:3, :3] @ np.array(f.peg_tip) + part[:3, 3]
            local = owner[:3, :3].T @ (tip - owner[:3, 3]) - np.array(f.hole_pos)
            lateral = np.hypot(local[0], local[2])
            depth = -local[1]
            tilt = np.arccos(np.clip(part[:3, 1] @ owner[:3, 1], -1, 1))
            if (lateral < self.task.engagement_lateral and depth > f.engagement_depth - self.task.engagement_depth_slack
                    and tilt < self.task.engagement_tilt):
                self._activate_lock(f)
                used.add(f.nut)
                busy.add(f.part)

    def _activate_lock(self, f) -> None:
        m, d = self.model, self.data
        eq = m.equality(f.lock).id
        b1, b2 = m.eq_obj1id[eq], m.eq_obj2id[eq]
        q1_inv = np.zeros(4)
        mujoco.mju_negQuat(q1_inv, d.xquat[b1])
        rel_pos = np.zeros(3)
        mujoco.mju_rotVecQuat(rel_pos, d.xpos[b2] - d.xpos[b1], q1_inv)
        rel_quat = np.zeros(4)
        mujoco.mju_mulQuat(rel_quat, q1_inv, d.xquat[b2])
        m.eq_data[eq, 0:3] = 0.0
        m.eq_data[eq, 3:6] = rel_pos
        m.eq_data[eq, 6:10] = rel_quat
        m.eq_data[eq, 10] = 1.0
        d.eq_active[eq] = 1

    def agent_pos(self) -> np.ndarray:
        """The 16-D proprioceptive state now (see the module docstring)."""
        d = self.data
        rot = d.site_xmat[self._ee_site].reshape(3, 3)
        vel = np.zeros(6)
        mujoco.mj_objectVelocity(self.model, d, mujoco.mjtObj.mjOBJ_SITE, self._ee_site, vel, 0)
        width = d.qpos[self._finger_qpos].sum()
        return np.concatenate([d.site_xpos[self._ee_site], mat_to_rot6d(rot), vel[3:], vel[:3], [width]]).astype(np.float32)

    def environment_state(self) -> np.ndarray:
        """Part poses now: 7 per part (position, quaternion wxyz with w >= 0), in `task.parts` order."""
        out = []
        for part in self.task.parts:
            b = self._part_body[part]
            q = self.data.xquat[b]
            out += [self.data.xpos[b], q if q[0] >= 0 else -q]
        return np.concatenate(out).astype(np.float32)

    def observation(self) -> dict:
        """The observation of the current scene, as `reset`/`step` return it for this `obs_type`."""
        obs = {}
        if self.obs_type != "state":
            obs["pixels"] = {cam: self.render_camera(cam) for cam in CAMERAS}
        obs["agent_pos"] = self.agent_pos()
        if self.obs_type != "pixels_agent_pos":
            obs["environment_state"] = self.environment_state()
        return obs

    def render_camera(self, camera: str) -> np.ndarray:
        """One camera image (`front` or `wrist`), HxWx3 uint8, at the env's image size."""
        if self._renderer is None:  # created on first use, in the process that renders (vector-env workers)
            self._renderer = mujoco.Renderer(self.model, self.image_height, self.image_width)
        self._renderer.update_scene(self.data, camera=camera)
        return self._renderer.render().copy()

    def _info(self, physics_unstable: bool) -> dict:
        pairs = self.assembled_pairs()
        info = {
            "is_success": len(pairs) == len(self.task.assembly_pairs),
            "assembled_pairs": [f"{a}+{b}" for a, b in pairs],
            "num_assembled": len(pairs),
            "physics_unstable": physics_unstable,
            "elapsed_steps": self._elapsed,
        }
        for part in dict.fromkeys(f.part for f, _ in self._locks):  # fixed keys, so vector envs can stack them
            f = self.fastened_into(part)
            info[f"{part}_hole"] = f.hole if f else ""
            info[f"{part}_screw_progress"] = self.screw_progress(f.nut) if f else 0.0
        return info
