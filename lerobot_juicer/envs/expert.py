"""Privileged-state scripted expert for one_leg, and a CLI that runs it.

    python -m lerobot_juicer.envs.expert --task one_leg --episodes 50 --randomness low --seed 0 [--video out.mp4]

prints a progress bar and, last, one JSON line with `success_rate`, `mean_steps` and more.

The expert reads exact part poses from the env (privileged) and produces the env's own 10-D absolute actions.
Its recipe is the one the one_leg prototype measured (reference/one_leg_prototype.md §3): push the tabletop
into the corner (+x, then -y, repeated while it is not seated), grasp the lying leg top-down, lift and turn it
upright with the gripper approaching along -y (the reachable side), put the peg tip 15 mm above the hole,
descend slowly until the thread engages, release, then grasp-twist-release cycles of -90 degrees until the nut
reaches its stop. The in-hand pose of the leg is measured every step, so the insertion is closed-loop.

`bottleneck` is True on the step right before the precise insertion begins (the peg 15 mm above the hole):
JUICER annotates one bottleneck state for one_leg. `noise` scales per-episode variations of the plan (grasp
point, heights, speeds, hold times) and a small per-step jitter of the commanded pose, so that demonstrations
differ the way human ones do; `noise=0` gives the same path for the same scene.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable, Iterator

import numpy as np

from lerobot_juicer.envs.furniture import square_table as st
from lerobot_juicer.geometry import axis_angle_to_mat, inv_pose, make_pose, mat_to_rot6d, rot_z, rotation_error_vec, wrap_angle

DOWN = np.diag([1.0, -1.0, -1.0])  # EE pointing down, its x along world x
CORNER = np.array([0.59025, -0.08375])  # tabletop centre seated in the corner of the fixture
PUSH_Z = 0.045  # EE site height while pushing: fingertips ~10 mm above the table
GRASP_Z = 0.040  # lying-leg grasp height: fingertips ~5 mm above the table
SAFE_Z = 0.12
FINGERTIP = 0.050  # fingertips reach this far below the EE site (kitchen Panda fingers)

Action = np.ndarray


def down(yaw: float) -> np.ndarray:
    return rot_z(yaw) @ DOWN


class OneLegExpert:
    """Call `reset(env, rng)` after `env.reset()`, then `act()` each step; `bottleneck` flags the current step."""

    def __init__(self, noise: float = 1.0):
        if noise < 0:
            raise ValueError(f"noise must be >= 0, got {noise}")
        self.noise = noise

    # --- public ---------------------------------------------------------------------------------------

    def reset(self, env, rng: np.random.Generator) -> None:
        self.env = env.unwrapped
        self.rng = rng
        ee = self.env.ee_pose()
        self.cmd_pos, self.cmd_rot, self.cmd_grip = ee[:3, 3].copy(), ee[:3, :3].copy(), -1.0
        n = self.noise
        # Per-episode variations (scaled by `noise`): a demonstrator never repeats a path exactly.
        self.speed = 1.0 + n * rng.uniform(-0.2, 0.2)
        self.grasp_offset = 0.025 + n * rng.uniform(-0.005, 0.005)
        self.safe_z = SAFE_Z + n * rng.uniform(-0.01, 0.02)
        self.hover = 0.015 + n * rng.uniform(-0.002, 0.005)
        self.jitter = 0.0005 * n
        self.bottleneck = False
        self.done = False
        self.phase = "start"
        self._plan = self._one_leg()

    def act(self) -> Action:
        self.bottleneck = False
        try:
            action = next(self._plan)
        except StopIteration:
            self.done = True
            action = self._action()
        return action

    # --- motion primitives ------------------------------------------------------------------------------

    def _action(self) -> Action:
        pos = self.cmd_pos + (self.rng.normal(0, self.jitter, 3) if self.jitter else 0.0)
        return np.concatenate([pos, mat_to_rot6d(self.cmd_rot), [self.cmd_grip]]).astype(np.float32)

    def _goto(self, target: Callable[[], tuple[np.ndarray, np.ndarray]], lin: float = 0.08, ang: float = 0.8,
              until: Callable[[], bool] | None = None, max_steps: int = 150, tol: float = 0.003) -> Iterator[Action]:
        """Move the commanded pose toward target() at <= lin m/s and ang rad/s; stop on arrival or `until`."""
        dp, da = lin * self.speed / 10, ang * self.speed / 10
        for _ in range(max_steps):
            if until is not None and until():
                return
            t_pos, t_rot = target()
            d = t_pos - self.cmd_pos
            dist = np.linalg.norm(d)
            self.cmd_pos = self.cmd_pos + (d if dist <= dp else d * dp / dist)
            w = rotation_error_vec(t_rot, self.cmd_rot)
            a = np.linalg.norm(w)
            if a > 1e-9:
                self.cmd_rot = axis_angle_to_mat(w / a, min(a, da)) @ self.cmd_rot
            yield self._action()
            if until is None and dist <= dp and a <= da:
                ee = self.env.ee_pose()
                if np.linalg.norm(ee[:3, 3] - t_pos) < tol:
                    return

    def _hold(self, steps: int, grip: float | None = None) -> Iterator[Action]:
        if grip is not None:
            self.cmd_grip = grip
        for _ in range(steps):
            yield self._action()

    def _to(self, pos, rot, **kw) -> Iterator[Action]:
        pos, rot = np.asarray(pos, dtype=np.float64), np.asarray(rot)
        return self._goto(lambda: (pos, rot), **kw)

    # --- the task ---------------------------------------------------------------------------------------

    def _one_leg(self) -> Iterator[Action]:
        for self.phase, phase in (("push", self._push_into_corner), ("grasp", self._grasp_leg),
                                  ("insert", self._insert), ("screw", self._screw)):
            yield from phase()

    def _top(self):
        pose = self.env.part_pose(st.TOP)
        yaw = np.arctan2(pose[1, 0], pose[0, 0])  # the top's local x axis in the table plane
        return pose, float(wrap_angle(yaw))

    def _seated(self, tol=0.003, yaw_tol=np.deg2rad(2)) -> bool:
        pose, yaw = self._top()
        yaw90 = wrap_angle(yaw * 4) / 4  # square: 90-degree symmetric
        return bool(np.all(np.abs(pose[:2, 3] - CORNER) < tol) and abs(yaw90) < yaw_tol)

    def _drag_near_corner(self) -> Iterator[Action]:
        """Press the open fingertips on the top's centre and drag-turn it to just short of the corner, square.

        Fingers (friction 1) pressing ~25 N beat the table's friction (0.15), so the top follows the hand; two
        contacts 65 mm apart also turn it. This removes large yaw and off-side starts (`med`, `high`) before the
        wall pushes, which then only square it precisely.
        """
        pose, yaw = self._top()
        c = pose[:2, 3]
        yaw90 = float(wrap_angle(4 * yaw) / 4)
        surface = pose[2, 3] + 0.0156
        target = CORNER + np.array([-0.008, 0.008])
        self.cmd_grip = -1.0
        yield from self._to([*c, self.safe_z], down(yaw90))
        yield from self._to([*c, surface + FINGERTIP + 0.01], down(yaw90))
        yield from self._to([*c, surface + FINGERTIP - 0.005], down(yaw90), lin=0.02, max_steps=12)
        yield from self._to([*target, surface + FINGERTIP - 0.005], down(0.0), lin=0.03, ang=0.3, max_steps=80, tol=0.008)
        yield from self._to([*target, self.safe_z], down(0.0))

    def _push_into_corner(self, rounds: int = 3) -> Iterator[Action]:
        if not self._seated():
            yield from self._drag_near_corner()
        for _ in range(rounds):
            if self._seated():
                return
            yield from self._push(axis=0)
            yield from self._push(axis=1)

    def _push(self, axis: int, speed: float = 0.025, press: float = 0.008) -> Iterator[Action]:
        """Push the top with the open fingers along +x (axis 0) or -y (axis 1) until it meets the wall.

        The pusher aims off-centre, on the side that turns the top square (torque against its yaw), follows
        the top sideways, never presses more than `press` past the face it pushes (so the top is not wedged
        up against the wall) and gives up when the top stops moving (the next round re-plans).
        """
        direction = np.array([1.0, 0.0]) if axis == 0 else np.array([0.0, -1.0])
        lateral = np.array([-direction[1], direction[0]])
        goal = CORNER[0] - 0.0015 if axis == 0 else CORNER[1] + 0.0015
        rot = down(0.0 if axis == 0 else np.pi / 2)

        def geometry():
            pose, yaw = self._top()
            c = pose[:2, 3]
            half = 0.08125 * (abs(np.cos(yaw)) + abs(np.sin(yaw)))
            yaw90 = float(wrap_angle(4 * yaw) / 4)
            offset = np.sign(yaw90) * min(abs(yaw90) / np.deg2rad(30), 1.0) * 0.045
            if axis == 1:  # stay clear of the front wall with the fingers spread along x
                offset = min(offset, 0.6715 - 0.04 - c[0])
            return c, half, offset

        def arrived():
            centre = self.env.part_pose(st.TOP)[:2, 3]
            return centre[0] >= goal if axis == 0 else centre[1] <= goal

        c, half, offset = geometry()
        start = c - direction * (half + 0.03) + lateral * offset
        self.cmd_grip = -1.0
        yield from self._to([*start, self.safe_z], rot)
        yield from self._to([*start, PUSH_Z], rot)
        history = []
        for _ in range(160):
            if arrived():
                break
            c, half, offset = geometry()
            history.append(c @ direction)
            if len(history) > 20 and history[-1] - history[-21] < 0.001:
                break  # stalled: re-plan in the next round
            along = min(self.cmd_pos[:2] @ direction + speed * self.speed / 10,
                        (c @ direction) - half + press)  # at most `press` into the face
            side = (c + lateral * offset) @ lateral
            side = self.cmd_pos[:2] @ lateral + np.clip(side - self.cmd_pos[:2] @ lateral, -0.003, 0.003)
            self.cmd_pos = np.array([*(direction * along + lateral * side), PUSH_Z])
            self.cmd_rot = rot
            yield self._action()
        yield from self._to(self.cmd_pos + np.array([*direction * 0.004, 0]), rot, lin=0.01, max_steps=4)
        back = self.cmd_pos - np.array([*direction * 0.03, 0.0])
        yield from self._to(back, rot)
        yield from self._to([*back[:2], self.safe_z], rot)

    def _leg(self):
        return self.env.part_pose(st.LEGS[3])

    def _grasp_leg(self) -> Iterator[Action]:
        leg = self._leg()
        axis = leg[:3, 1]  # the leg's long axis, lying on the table
        yaw = float(np.arctan2(axis[1], axis[0]))
        grasp = leg[:3, 3] + axis * self.grasp_offset
        rot = down(yaw)
        yield from self._to([grasp[0], grasp[1], self.safe_z], rot)
        yield from self._to([grasp[0], grasp[1], GRASP_Z], rot, lin=0.04)
        yield from self._hold(8, grip=1.0)
        yield from self._to([grasp[0], grasp[1], 0.15], rot, lin=0.05)

    def _hole(self) -> np.ndarray:
        """Nominal leg pose in the chosen hole (the one nearest the robot, away from the side wall)."""
        top, _ = self._top()
        candidates = [top @ pose for pose in st.assembled_leg_poses()]
        return min(candidates, key=lambda t: t[0, 3] - t[1, 3])

    def _ee_for_leg(self, leg_target: np.ndarray):
        leg_in_ee = inv_pose(self.env.ee_pose()) @ self._leg()  # re-measured every step: closed loop on slip
        ee = leg_target @ inv_pose(leg_in_ee)
        return ee[:3, 3], ee[:3, :3]

    def _insert(self) -> Iterator[Action]:
        def above(h):
            target = self._hole().copy()
            target[:3, 3] += target[:3, 1] * h  # along the hole axis (the top's +y)
            return self._ee_for_leg(target)

        engaged = lambda: self.env.fastened_into(st.LEGS[3]) is not None  # noqa: E731
        yield from self._goto(lambda: above(0.04), lin=0.08, ang=0.8, max_steps=120)
        yield from self._goto(lambda: above(self.hover), lin=0.03, max_steps=40, tol=0.0015)
        yield from self._hold(2)
        self.bottleneck = True  # the state right before the precise insertion
        yield self._action()
        yield from self._goto(lambda: above(-0.012), lin=0.01, until=engaged, max_steps=60)
        yield from self._hold(2, grip=-1.0)
        yield from self._hold(4)
        ee = self.env.ee_pose()
        back = ee[:3, 3] - ee[:3, 2] * 0.07  # retreat along the approach axis
        yield from self._to(back, self.cmd_rot, lin=0.06)
        yield from self._to([back[0], back[1], 0.2], self.cmd_rot)

    def _screw(self, max_cycles: int = 8) -> Iterator[Action]:
        leg_part = st.LEGS[3]
        lead = self.env.task.nut.lead
        for _ in range(max_cycles):
            f = self.env.fastened_into(leg_part)
            if f is None or self.env.screw_progress(f.nut) >= 0.995:
                return
            leg = self._leg()
            face_yaw = float(np.arctan2(leg[1, 0], leg[0, 0]))
            yaw = face_yaw + np.pi / 2 * np.round((np.pi / 4 - face_yaw) / (np.pi / 2))  # nearest to +45 degrees
            top_end = leg[:3, 3] + leg[:3, 1] * 0.04375
            z = top_end[2] - 0.008
            # Turn the hand down at a safe height first: rotating near the leg sweeps the fingers into it.
            yield from self._to([*self.cmd_pos[:2], max(self.cmd_pos[2], z + 0.06)], down(yaw))
            yield from self._to([top_end[0], top_end[1], z + 0.03], down(yaw), lin=0.08)
            yield from self._to([top_end[0], top_end[1], z], down(yaw), lin=0.04)
            yield from self._hold(6, grip=1.0)
            at_stop = lambda: self.env.screw_progress(f.nut) >= 0.995  # noqa: E731
            for k in range(1, 11):
                if at_stop():  # twisting past the stop only rotates the tabletop
                    break
                self.cmd_rot = down(yaw - np.pi / 2 * k / 10)
                self.cmd_pos = np.array([top_end[0], top_end[1], z - lead / 4 * k / 10])
                yield self._action()
            yield from self._hold(2)
            yield from self._hold(5, grip=-1.0)
            yield from self._to(self.cmd_pos + np.array([0, 0, 0.03]), self.cmd_rot, lin=0.08)


EXPERTS = {"one_leg": OneLegExpert}


def make_expert(task: str, noise: float = 1.0):
    if task not in EXPERTS:
        raise NotImplementedError(f"no scripted expert for task {task!r} yet (available: {sorted(EXPERTS)})")
    return EXPERTS[task](noise=noise)


def run_episode(env, expert, seed: int, on_step=None) -> dict:
    """One expert episode; `on_step(obs, action, bottleneck, info)` sees every step. Returns a summary dict."""
    obs, info = env.reset(seed=seed)
    expert.reset(env, np.random.default_rng(seed))
    steps, bottlenecks = 0, 0
    while True:
        action = expert.act()
        bottleneck = expert.bottleneck
        if on_step is not None:
            on_step(obs, action, bottleneck, info)
        obs, _, terminated, truncated, info = env.step(action)
        steps += 1
        bottlenecks += bottleneck
        if terminated or truncated or expert.done:
            break
    return {"seed": seed, "success": bool(info["is_success"]), "steps": steps, "bottlenecks": bottlenecks,
            "physics_unstable": bool(info["physics_unstable"])}


def main(argv=None) -> int:
    import gymnasium as gym
    from tqdm import tqdm

    from lerobot_juicer.envs import GYM_IDS

    p = argparse.ArgumentParser(prog="python -m lerobot_juicer.envs.expert", description=__doc__.split("\n\n")[0])
    p.add_argument("--task", default="one_leg", choices=sorted(GYM_IDS))
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--randomness", default="low", choices=["low", "med", "high"])
    p.add_argument("--seed", type=int, default=0, help="episode k uses seed + k")
    p.add_argument("--noise", type=float, default=1.0, help="demonstration variation scale (0: none)")
    p.add_argument("--episode-length", type=int, default=None)
    p.add_argument("--video", default=None, help="write the first episode (front | wrist) to this .mp4")
    args = p.parse_args(argv)
    if args.episodes <= 0:
        p.error(f"--episodes must be positive, got {args.episodes}")

    env = gym.make(GYM_IDS[args.task], obs_type="state", randomness=args.randomness,
                   episode_length=args.episode_length)
    expert = make_expert(args.task, noise=args.noise)
    results, t0 = [], time.time()
    bar = tqdm(range(args.episodes), desc=f"{args.task} expert", unit="ep", file=sys.stderr)
    for k in bar:
        frames = [] if (args.video and k == 0) else None

        def record(obs, action, bottleneck, info, frames=frames):
            if frames is not None:
                u = env.unwrapped
                frames.append(np.hstack([u.render_camera("front"), u.render_camera("wrist")]))

        results.append(run_episode(env, expert, args.seed + k, on_step=record if frames is not None else None))
        if frames:
            from lerobot_juicer.video import write_mp4

            write_mp4(args.video, frames, fps=env.unwrapped.metadata["render_fps"])
        bar.set_postfix(success=f"{np.mean([r['success'] for r in results]):.2f}")
    env.close()
    elapsed = time.time() - t0
    steps = [r["steps"] for r in results]
    summary = {
        "task": args.task, "randomness": args.randomness, "episodes": len(results), "seed": args.seed,
        "success_rate": float(np.mean([r["success"] for r in results])),
        "mean_steps": float(np.mean(steps)),
        "mean_steps_success": float(np.mean([r["steps"] for r in results if r["success"]] or [np.nan])),
        "failed_seeds": [r["seed"] for r in results if not r["success"]],
        "physics_unstable": int(sum(r["physics_unstable"] for r in results)),
        "wall_s": round(elapsed, 2), "env_steps_per_s": round(sum(steps) / elapsed, 1),
        "video": args.video,
    }
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
