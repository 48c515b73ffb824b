"""Gymnasium conventions, observation layout, bad input and physics blow-ups."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from lerobot_juicer.envs.furniture_env import FurnitureEnv
from tests.envs.conftest import hold_action


def test_gymnasium_env_checker_passes():
    env = FurnitureEnv(obs_type="pixels_state", image_height=48, image_width=64)
    check_env(env, skip_render_check=False)
    env.close()


@pytest.mark.parametrize("obs_type", ["state", "pixels_agent_pos", "pixels_state"])
def test_observation_layout(make_env, obs_type):
    env = make_env(obs_type=obs_type, image_height=48, image_width=64)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert obs["agent_pos"].shape == (16,) and obs["agent_pos"].dtype == np.float32
    assert ("pixels" in obs) == (obs_type != "state")
    assert ("environment_state" in obs) == (obs_type != "pixels_agent_pos")
    if "pixels" in obs:
        assert set(obs["pixels"]) == {"front", "wrist"}
        assert obs["pixels"]["front"].shape == (48, 64, 3) and obs["pixels"]["front"].dtype == np.uint8
        assert obs["pixels"]["front"].std() > 5  # a real image, not a blank buffer
        assert not np.array_equal(obs["pixels"]["front"], obs["pixels"]["wrist"])
    if "environment_state" in obs:
        parts = obs["environment_state"].reshape(5, 7)
        np.testing.assert_allclose(np.linalg.norm(parts[:, 3:], axis=1), 1.0, atol=1e-5)
        assert np.all(parts[:, 3] >= 0)
    # 16-D state: EE position, 6-D rotation (unit columns), velocities, gripper width (open = 0.065 m)
    a = obs["agent_pos"]
    np.testing.assert_allclose(np.linalg.norm(a[3:6]), 1.0, atol=1e-5)
    assert a[15] == pytest.approx(0.065, abs=1e-4)
    assert info["is_success"] is False
    obs, reward, terminated, truncated, info = env.step(hold_action(env))
    assert "is_success" in info and not terminated and not truncated


def test_state_mode_renders_nothing_but_render_works(make_env):
    env = make_env(obs_type="state", image_height=48, image_width=64)
    env.reset(seed=0)
    env.step(hold_action(env))
    assert env.unwrapped._renderer is None
    frame = env.render()
    assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8
    assert env.unwrapped.metadata["render_fps"] == 10


def test_task_description_and_episode_cap(make_env):
    env = make_env()
    assert "leg" in env.unwrapped.task_description
    assert env.unwrapped._max_episode_steps == 1000
    short = make_env(episode_length=3)
    short.reset(seed=0)
    a = hold_action(short)
    results = [short.step(a)[3] for _ in range(3)]
    assert results == [False, False, True]


@pytest.mark.parametrize(
    "bad, match",
    [
        (np.full(10, np.nan), "finite"),
        (np.array([0.5, 0, 0.1, 1, 0, 0, 0, 1, 0, np.inf]), "finite"),
        (np.zeros(9), r"shape \(10,\).*\(9,\)"),
        (np.zeros((2, 10)), r"\(2, 10\)"),
        (np.array([0.5, 0, 0.1, 0, 0, 0, 0, 1, 0, -1]), "6-D rotation"),
    ],
)
def test_bad_actions_raise_value_error(make_env, bad, match):
    env = make_env()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step(bad)


def test_workspace_clipping(make_env):
    env = make_env()
    env.reset(seed=0)
    a = hold_action(env)
    a[2] = 5.0  # far above the 0.4 m limit
    for _ in range(30):
        env.step(a)
    assert env.unwrapped.ee_pose()[2, 3] == pytest.approx(0.4, abs=0.01)


def test_physics_blow_up_truncates_instead_of_crashing(make_env):
    env = make_env()
    env.reset(seed=0)
    u = env.unwrapped
    u.data.qvel[:] = 1e12  # an exploding state
    obs, reward, terminated, truncated, info = env.step(hold_action(env))
    assert truncated and info["physics_unstable"]
    assert all(np.all(np.isfinite(v)) for v in obs.values())


def test_bad_constructor_arguments():
    with pytest.raises(ValueError, match="obs_type"):
        FurnitureEnv(obs_type="rgb")
    with pytest.raises(ValueError, match="randomness"):
        FurnitureEnv(randomness="extreme")
    with pytest.raises(NotImplementedError, match="not implemented yet"):
        gym.make("lerobot_juicer/Lamp-v0")
    with pytest.raises(ValueError, match="unknown task"):
        FurnitureEnv(task="chair")


def test_randomness_levels_are_collision_free_and_bounded():
    env = FurnitureEnv(obs_type="state")
    for level, max_offset in (("low", 0.015), ("med", 0.05)):
        env.randomness = level
        for seed in range(5):
            obs, _ = env.reset(seed=seed)
            top = obs["environment_state"][:3]
            assert np.all(np.abs(top[:2] - [0.5415, 0.0]) <= max_offset + 1e-6)
            assert env.unwrapped.data.ncon < 40  # parts rest on the table, no interpenetration
    env.randomness = "high"
    for seed in range(1, 12):  # every seed finds a collision-free layout
        env.reset(seed=seed)
    obs, _ = env.reset(seed=0)
    variants = np.array([(0.533, 0.002), (0.510, -0.021), (0.440, -0.074)])
    assert np.min(np.abs(variants - obs["environment_state"][:2]).max(axis=1)) < 1e-4
    env.close()
