"""Env throughput: our one_leg env against its raw limit and against LeRobot's own MuJoCo env (gym_aloha).

    MUJOCO_GL=egl .venv-bench/bin/python benchmarks/env_speed.py [--steps 300] [--skip-peer]

Prints one JSON object:
- state_steps_per_s / pixels_steps_per_s: one process, `state` and `pixels_agent_pos` (two 240x320 cameras),
  replaying the scripted expert's actions (real contacts: pushing, grasping, inserting);
- async2_*_steps_per_s: total over 2 `AsyncVectorEnv` workers as `lerobot.envs.factory.make_env` builds them;
- raw_limit_*: the same physics substeps (+ the same two renders) with nothing else: no IK, no observation,
  no checks -- what MuJoCo and the renderer alone allow on this machine;
- peer_gym_aloha_steps_per_s: `--env.type=aloha` (gym_aloha, three shadowed 480x640 cameras as shipped),
  needs the `bench` extra (`pip install -e .[bench]`, which brings mujoco 3.8.x);
- mujoco_version: the version all of the above ran on.
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

import lerobot_juicer  # noqa: E402,F401
from lerobot_juicer.envs.expert import make_expert  # noqa: E402
from lerobot_juicer.envs.scene import CAMERAS  # noqa: E402

GYM_ID = "lerobot_juicer/OneLeg-v0"


def expert_actions(n: int, seed: int = 0) -> list[np.ndarray]:
    env = gym.make(GYM_ID, obs_type="state")
    env.reset(seed=seed)
    expert = make_expert("one_leg")
    expert.reset(env, np.random.default_rng(seed))
    actions = []
    for _ in range(n):
        actions.append(expert.act())
        env.step(actions[-1])
    env.close()
    return actions


def time_env(obs_type: str, actions, seed: int = 0) -> float:
    env = gym.make(GYM_ID, obs_type=obs_type)
    env.reset(seed=seed)
    env.step(actions[0])  # warm-up: first render creates the GL context
    env.reset(seed=seed)
    t = time.perf_counter()
    for a in actions:
        env.step(a)
    rate = len(actions) / (time.perf_counter() - t)
    env.close()
    return rate


def time_raw(actions, render: bool, seed: int = 0) -> float:
    """Physics substeps (+ two renders) alone, driven by the joint targets the env computed for the same actions."""
    env = gym.make(GYM_ID, obs_type="state")
    env.reset(seed=seed)
    u = env.unwrapped
    targets = []
    for a in actions:
        env.step(a)
        targets.append(u.data.ctrl.copy())
    env.reset(seed=seed)
    m, d = u.model, u.data
    renderer = mujoco.Renderer(m, 240, 320) if render else None
    if renderer:
        renderer.update_scene(d, camera="front")
        renderer.render()
    n = u.n_substeps
    t = time.perf_counter()
    for ctrl in targets:
        d.ctrl[:] = ctrl
        mujoco.mj_step(m, d, n)
        if renderer:
            for cam in CAMERAS:
                renderer.update_scene(d, camera=cam)
                renderer.render()
    rate = len(targets) / (time.perf_counter() - t)
    if renderer:
        renderer.close()
    env.close()
    return rate


def time_async(obs_type: str, actions, n_envs: int = 2) -> float:
    from lerobot.envs.factory import make_env

    from lerobot_juicer.envs.configs import JuicerEnvConfig

    vec = make_env(JuicerEnvConfig(obs_type=obs_type), n_envs=n_envs, use_async_envs=True)["juicer"][0]
    vec.reset(seed=[0] * n_envs)
    batch = np.stack([actions[0]] * n_envs)
    vec.step(batch)
    vec.reset(seed=[0] * n_envs)
    t = time.perf_counter()
    for a in actions:
        vec.step(np.stack([a] * n_envs))
    rate = n_envs * len(actions) / (time.perf_counter() - t)
    vec.close()
    return rate


def time_gym_aloha(steps: int) -> float | None:
    try:
        import gym_aloha  # noqa: F401
    except ImportError:
        return None
    from lerobot.envs.configs import AlohaEnv
    from lerobot.envs.factory import make_env

    vec = make_env(AlohaEnv(), n_envs=1, use_async_envs=False)["aloha"][0]
    vec.reset(seed=0)
    rng = np.random.default_rng(0)
    low, high = vec.single_action_space.low, vec.single_action_space.high
    vec.step(rng.uniform(low, high)[None])
    t = time.perf_counter()
    for _ in range(steps):
        vec.step(rng.uniform(low, high)[None].astype(np.float32))
    rate = steps / (time.perf_counter() - t)
    vec.close()
    return rate


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--steps", type=int, default=300, help="env steps per measurement (expert actions)")
    p.add_argument("--peer-steps", type=int, default=50)
    p.add_argument("--skip-peer", action="store_true")
    p.add_argument("--skip-async", action="store_true")
    args = p.parse_args()

    actions = expert_actions(args.steps)
    out = {"mujoco_version": mujoco.__version__, "steps": args.steps, "cpu_count": os.cpu_count()}
    out["state_steps_per_s"] = round(time_env("state", actions), 1)
    out["raw_limit_state_steps_per_s"] = round(time_raw(actions, render=False), 1)
    out["pixels_steps_per_s"] = round(time_env("pixels_agent_pos", actions), 1)
    out["raw_limit_pixels_steps_per_s"] = round(time_raw(actions, render=True), 1)
    out["pixels_fraction_of_raw_limit"] = round(out["pixels_steps_per_s"] / out["raw_limit_pixels_steps_per_s"], 3)
    out["state_fraction_of_raw_limit"] = round(out["state_steps_per_s"] / out["raw_limit_state_steps_per_s"], 3)
    if not args.skip_async:
        out["async2_state_steps_per_s"] = round(time_async("state", actions), 1)
        out["async2_pixels_steps_per_s"] = round(time_async("pixels_agent_pos", actions), 1)
    if not args.skip_peer:
        peer = time_gym_aloha(args.peer_steps)
        out["peer_gym_aloha_steps_per_s"] = None if peer is None else round(peer, 2)
        if peer is None:
            out["peer_note"] = "gym_aloha not installed: pip install -e .[bench]"
    print(json.dumps(out))


if __name__ == "__main__":
    main()
