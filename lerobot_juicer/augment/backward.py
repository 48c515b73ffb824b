"""Backward trajectory augmentation (JUICER Algorithm 1) on the env's public API.

For one candidate: restore the demo's exact scene at a bottleneck frame (`set_state(sim_state[b])`), drive the
robot away from the bottleneck end-effector pose ("disassembly": optional straight lifts, linear position
steps, slerp rotation steps) without recording, then record the way back -- the measured EE poses of the
disassembly in reverse order, commanded as absolute actions -- followed by the demo's own actions from the
bottleneck up to the check point (the first gripper change after the bottleneck plus `check_offset` steps).
The candidate is kept only if the scene then matches the demo's at the check point: every part within
`pos_tol` and `rot_tol`, the gripper width within `gripper_tol`.

Defaults are the original implementation's (reference/juicer.md §3.1): r ~ U(0.2, 0.5) m in a cone of
5-80 degrees around +z, roll/pitch/yaw deltas ~ U(-180, 180) degrees, 0-10 lifts of 2 cm, 2 cm position
steps clipped to 2.5 cm per axis, 7.5 degree rotation steps, check offset 30, tolerances 17 mm / 20 deg / 5 mm.
The env clips targets to its workspace, so a perturbation beyond it simply ends at the boundary.

Which bottleneck: a demo uniformly, then one of its bottleneck frames with probability proportional to
1 / (1 + successes so far of that bottleneck ordinal) (`pick_origin`, as the original). A candidate is simulated
without cameras (`run_candidate` in a state-mode env); only accepted ones are re-stepped in an env with cameras
(`render_candidate`), which reproduces the states bit for bit, so rejected candidates cost no rendering.
`juicer-augment backward` (backward_cmd.py) drives this over a dataset.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from lerobot_juicer.geometry import mat_to_rot6d, rot_x, rot_y, rot_z, slerp_mat


@dataclass(frozen=True)
class BackwardParams:
    radius: tuple[float, float] = (0.2, 0.5)  # m
    cone_deg: tuple[float, float] = (5.0, 80.0)  # polar angle from +z
    rot_deg: float = 180.0  # |roll|, |pitch|, |yaw| bound of the orientation change
    max_lifts: int = 10
    lift_step: float = 0.02  # m per lift step
    pos_step: float = 0.02  # m per linear waypoint (count = ceil(r / pos_step))
    max_axis_step: float = 0.025  # m per axis per step
    rot_step_deg: float = 7.5
    check_offset: int = 30
    pos_tol: float = 0.017  # m
    rot_tol_deg: float = 20.0
    gripper_tol: float = 0.005  # m

    def __post_init__(self):
        lo, hi = self.radius
        if not 0 <= lo <= hi:
            raise ValueError(f"radius must be 0 <= min <= max, got {self.radius}")
        if not 0 <= self.cone_deg[0] <= self.cone_deg[1] <= 180:
            raise ValueError(f"cone_deg must be within [0, 180] and ordered, got {self.cone_deg}")
        for name in ("lift_step", "pos_step", "max_axis_step", "rot_step_deg", "pos_tol", "rot_tol_deg", "gripper_tol"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if not 0 <= self.rot_deg <= 180:
            raise ValueError(f"rot_deg must be within [0, 180], got {self.rot_deg}")
        if self.max_lifts < 0 or self.check_offset < 0:
            raise ValueError(f"max_lifts and check_offset must be >= 0, got {self.max_lifts}, {self.check_offset}")


def check_index(actions: np.ndarray, bottleneck: int, offset: int) -> int:
    """First frame after `bottleneck` whose gripper command differs in sign, plus `offset` (capped at the end)."""
    closed = actions[:, 9] > 0
    later = np.nonzero(closed[bottleneck + 1:] != closed[bottleneck])[0]
    change = bottleneck + 1 + int(later[0]) if len(later) else len(actions) - 1
    return min(change + offset, len(actions) - 1)


def pick_origin(bottlenecks: dict[int, list[int]], successes: dict[int, int],
                rng: np.random.Generator) -> tuple[int, int, int]:
    """(episode, frame, ordinal): a demo uniformly, then its `ordinal`-th bottleneck frame with probability
    proportional to 1 / (1 + successes so far of that ordinal) -- the original's rule (its success counts are
    per bottleneck index, shared by all demos, and start at one). `bottlenecks` maps each demo episode to its
    bottleneck frames in order; `successes` maps an ordinal to its accepted candidates so far."""
    episodes = sorted(bottlenecks)
    if not episodes or not all(bottlenecks[e] for e in episodes):
        raise ValueError("every demo needs at least one bottleneck frame")
    episode = episodes[min(int(rng.random() * len(episodes)), len(episodes) - 1)]
    frames = bottlenecks[episode]
    weights = np.array([1.0 / (1 + successes.get(j, 0)) for j in range(len(frames))])
    j = int(rng.choice(len(frames), p=weights / weights.sum()))
    return episode, int(frames[j]), j


def _action(pos, rot, grip) -> np.ndarray:
    return np.concatenate([pos, mat_to_rot6d(rot), [grip]]).astype(np.float32)


def sample_perturbation(rng: np.random.Generator, p: BackwardParams) -> tuple[np.ndarray, np.ndarray, int]:
    r = rng.uniform(*p.radius)
    theta = np.deg2rad(rng.uniform(*p.cone_deg))
    phi = rng.uniform(0, 2 * np.pi)
    offset = r * np.array([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)])
    roll, pitch, yaw = np.deg2rad(rng.uniform(-p.rot_deg, p.rot_deg, 3))
    delta = rot_x(roll) @ rot_y(pitch) @ rot_z(yaw)  # intrinsic XYZ, right-multiplied below
    return offset, delta, int(rng.integers(0, p.max_lifts + 1))


def disassembly_targets(start_pos, start_rot, offset, delta, lifts: int, p: BackwardParams):
    """The EE targets of the disassembly motion: lifts, linear steps to start+offset, slerp to start_rot@delta."""
    pos, rot = np.array(start_pos, dtype=np.float64), np.array(start_rot)
    out = []
    for _ in range(lifts):
        pos = pos + [0, 0, p.lift_step]
        out.append((pos.copy(), rot))
    goal = np.asarray(start_pos) + offset
    n = max(1, math.ceil(np.linalg.norm(offset) / p.pos_step))
    base = pos.copy()
    for k in range(1, n + 1):
        target = base + (goal - base) * k / n
        pos = pos + np.clip(target - pos, -p.max_axis_step, p.max_axis_step)
        out.append((pos.copy(), rot))
    goal_rot = start_rot @ delta
    angle = np.arccos(np.clip((np.trace(start_rot.T @ goal_rot) - 1) / 2, -1, 1))
    n_rot = int(np.rad2deg(angle) / p.rot_step_deg)
    for k in range(1, n_rot + 1):
        out.append((pos.copy(), slerp_mat(start_rot, goal_rot, k / n_rot)))
    return out


def scene_errors(env_state: np.ndarray, demo_env_state: np.ndarray, width: float,
                 demo_width: float) -> tuple[float, float, float]:
    """(max part position error m, max part rotation error deg, gripper width error m) against the demo."""
    a, b = env_state.reshape(-1, 7), demo_env_state.reshape(-1, 7)
    pos = float(np.max(np.linalg.norm(a[:, :3] - b[:, :3], axis=1)))
    dots = np.abs(np.sum(a[:, 3:] / np.linalg.norm(a[:, 3:], axis=1, keepdims=True)
                         * b[:, 3:] / np.linalg.norm(b[:, 3:], axis=1, keepdims=True), axis=1))
    rot = float(np.max(np.rad2deg(2 * np.arccos(np.clip(dots, -1, 1)))))
    return pos, rot, abs(float(width) - float(demo_width))


def scene_matches(env_state: np.ndarray, demo_env_state: np.ndarray, width: float, demo_width: float,
                  p: BackwardParams) -> bool:
    """Every part within pos_tol and rot_tol of the demo's, and the gripper width within gripper_tol."""
    pos, rot, grip = scene_errors(env_state, demo_env_state, width, demo_width)
    return pos < p.pos_tol and rot < p.rot_tol_deg and grip < p.gripper_tol


@dataclass
class Frame:
    obs: dict  # the observation the action was chosen from (the simulating env's obs_type)
    action: np.ndarray
    sim_state: np.ndarray  # get_state() at obs
    bottleneck: bool


@dataclass
class Candidate:
    accepted: bool
    frames: list[Frame]  # the recorded trajectory: the way back, then the demo's actions to the check point
    lead_in: tuple[np.ndarray, np.ndarray]  # (state, action) of the step whose result is frames[0]'s obs
    start_distance: float  # m between the first recorded EE position and the bottleneck EE position
    end_distance: float  # m between the EE position at the end of the way back and the bottleneck EE position
    check_frame: int
    errors: tuple[float, float, float]  # scene_errors at the check point (inf if the physics went unstable)
    unstable: bool = False
    steps: int = 0  # env steps simulated in all (disassembly + recorded)


def run_candidate(env, demo: dict[str, np.ndarray], bottleneck: int, rng: np.random.Generator,
                  p: BackwardParams) -> Candidate:
    """One attempt from `demo` (arrays `sim_state` and `action`, frames first) at frame `bottleneck`.

    The env should simulate without rendering (obs_type "state"); `render_candidate` re-steps an accepted
    candidate in an env with cameras. The env must not truncate on its own within a candidate (make it with a
    large `episode_length`): a candidate ends early, rejected, only if the physics goes unstable.
    """
    u = env.unwrapped
    env.reset()  # restarts the episode clock; the scene comes from the demo's exact state
    u.set_state(demo["sim_state"][bottleneck])
    grip = float(demo["action"][bottleneck][9])
    ee = u.ee_pose()
    start_pos, start_rot = ee[:3, 3].copy(), ee[:3, :3].copy()
    offset, delta, lifts = sample_perturbation(rng, p)
    check = check_index(demo["action"], bottleneck, p.check_offset)
    poses = [(start_pos, start_rot)]
    lead_in = (u.get_state(), np.zeros(10, np.float32))
    steps = 0

    def rejected(frames):
        return Candidate(False, frames, lead_in, float("nan"), float("nan"), check, (np.inf,) * 3, True, steps)

    for pos, rot in disassembly_targets(start_pos, start_rot, offset, delta, lifts, p):
        action = _action(pos, rot, grip)
        lead_in = (u.get_state(), action)
        _, _, _, _, info = env.step(action)
        steps += 1
        if info["physics_unstable"]:
            return rejected([])
        m = u.ee_pose()
        poses.append((m[:3, 3].copy(), m[:3, :3].copy()))
    obs = u.observation()
    first = u.ee_pose()[:3, 3].copy()
    frames: list[Frame] = []
    # The way back: the measured poses of the disassembly, newest first, ending at the bottleneck pose.
    for pos, rot in reversed(poses[:-1]):
        action = _action(pos, rot, grip)
        frames.append(Frame(obs, action, u.get_state(), False))
        obs, _, _, _, info = env.step(action)
        steps += 1
        if info["physics_unstable"]:
            return rejected(frames)
    end = u.ee_pose()[:3, 3].copy()
    for t in range(bottleneck, check):
        action = np.asarray(demo["action"][t], dtype=np.float32)
        frames.append(Frame(obs, action, u.get_state(), t == bottleneck))
        obs, _, _, _, info = env.step(action)
        steps += 1
        if info["physics_unstable"]:
            return rejected(frames)
    now = (u.environment_state().astype(np.float64), float(u.agent_pos()[15]))
    reached = u.get_state()
    u.set_state(demo["sim_state"][check])  # the demo's scene at the check point, read off its exact state
    ref = (u.environment_state().astype(np.float64), float(u.agent_pos()[15]))
    u.set_state(reached)
    errors = scene_errors(now[0], ref[0], now[1], ref[1])
    accepted = errors[0] < p.pos_tol and errors[1] < p.rot_tol_deg and errors[2] < p.gripper_tol
    return Candidate(accepted, frames, lead_in, float(np.linalg.norm(first - start_pos)),
                     float(np.linalg.norm(end - start_pos)), check, errors, False, steps)


def render_candidate(env, candidate: Candidate,
                     record: Callable[[dict, np.ndarray, np.ndarray, bool], None]) -> None:
    """Re-step `candidate`'s recorded trajectory in `env` (e.g. one with cameras) and call
    `record(obs, action, sim_state, is_bottleneck)` for each frame with *that* env's observation. The
    simulation is deterministic, so the states are the recorded ones bit for bit (checked)."""
    u = env.unwrapped
    env.reset()
    state, action = candidate.lead_in
    u.set_state(state)
    obs, *_ = env.step(action)
    for t, f in enumerate(candidate.frames):
        now = u.get_state()
        if not np.array_equal(now, f.sim_state):
            raise RuntimeError(f"re-stepping the candidate diverged at frame {t} (max state difference "
                               f"{np.max(np.abs(now - f.sim_state)):.3g}): the two envs differ")
        record(obs, f.action, f.sim_state, f.bottleneck)
        obs, *_ = env.step(f.action)
