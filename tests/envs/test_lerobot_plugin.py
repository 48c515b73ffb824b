"""The env as upstream LeRobot sees it: plugin discovery, EnvConfig, make_env (sync and async)."""

import json
import subprocess
import sys

import numpy as np
import pytest
from lerobot.envs.configs import EnvConfig
from lerobot.envs.factory import make_env
from lerobot.envs.utils import env_to_policy_features, preprocess_observation

from lerobot_juicer.envs.configs import JuicerEnvConfig


def test_upstream_discovers_the_plugin_without_flags():
    """In a fresh interpreter, LeRobot's own discovery imports our distribution `lerobot_env_juicer`."""
    code = (
        "import json\n"
        "from lerobot.utils.import_utils import register_third_party_plugins\n"
        "from lerobot.envs.configs import EnvConfig\n"
        "from lerobot.configs.policies import PreTrainedConfig\n"
        "register_third_party_plugins()\n"
        "print(json.dumps({'env': sorted(EnvConfig.get_known_choices()), "
        "'policy': sorted(PreTrainedConfig.get_known_choices())}))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=300)
    choices = json.loads(out.stdout.strip().splitlines()[-1])
    assert "juicer" in choices["env"]


def test_discover_packages_path_flag_loads_the_env():
    code = (
        "from lerobot.configs.parser import load_plugin\n"
        "from lerobot.envs.configs import EnvConfig\n"
        "load_plugin('lerobot_juicer')\n"
        "print(EnvConfig.get_choice_class('juicer').__name__)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=300)
    assert out.stdout.strip().splitlines()[-1] == "JuicerEnvConfig"


def test_env_config_features_match_the_dataset_keys():
    cfg = JuicerEnvConfig(obs_type="pixels_state", image_height=48, image_width=64)
    assert EnvConfig.get_choice_class("juicer") is JuicerEnvConfig
    feats = env_to_policy_features(cfg)
    assert set(feats) == {"action", "observation.state", "observation.environment_state",
                          "observation.images.front", "observation.images.wrist"}
    assert feats["observation.images.front"].shape == (3, 48, 64)
    assert feats["observation.state"].shape == (16,)
    assert feats["observation.environment_state"].shape == (35,)
    assert feats["action"].shape == (10,)
    assert cfg.gym_id == "lerobot_juicer/OneLeg-v0"


def test_env_config_rejects_bad_values():
    with pytest.raises(ValueError, match="'chair'"):
        JuicerEnvConfig(task="chair")
    with pytest.raises(NotImplementedError, match="not implemented yet"):
        JuicerEnvConfig(task="round_table")
    with pytest.raises(ValueError, match="'huge'"):
        JuicerEnvConfig(randomness="huge")
    with pytest.raises(ValueError, match="'rgb'"):
        JuicerEnvConfig(obs_type="rgb")


@pytest.mark.parametrize("use_async", [False, True])
def test_make_env_with_two_envs(use_async):
    cfg = JuicerEnvConfig(obs_type="pixels_agent_pos", image_height=48, image_width=64, episode_length=5)
    envs = make_env(cfg, n_envs=2, use_async_envs=use_async)
    vec = envs["juicer"][0]
    try:
        obs, info = vec.reset(seed=[0, 1])
        assert obs["pixels"]["front"].shape == (2, 48, 64, 3)
        assert vec.call("_max_episode_steps") == (5, 5)
        assert vec.call("task_description")[0].startswith("push the square tabletop")
        batch = preprocess_observation(obs)
        assert set(batch) >= {"observation.images.front", "observation.images.wrist", "observation.state"}
        assert tuple(batch["observation.images.wrist"].shape) == (2, 3, 48, 64)
        action = obs["agent_pos"][:, :10].copy()  # hold the current pose
        action[:, 9] = -1.0
        obs, reward, terminated, truncated, info = vec.step(action)
        assert "is_success" in info and info["is_success"].shape == (2,)
        frames = vec.call("render")
        assert frames[0].shape == (48, 64, 3)
    finally:
        vec.close()
