import gymnasium as gym
import numpy as np
import pytest

import lerobot_juicer  # noqa: F401  (registers the gym ids)
from lerobot_juicer.geometry import mat_to_rot6d


@pytest.fixture
def make_env():
    envs = []

    def _make(**kwargs):
        kwargs.setdefault("obs_type", "state")
        env = gym.make("lerobot_juicer/OneLeg-v0", **kwargs)
        envs.append(env)
        return env

    yield _make
    for env in envs:
        env.close()


def hold_action(env, grip=-1.0):
    """The action that keeps the EE where it is."""
    ee = env.unwrapped.ee_pose()
    return np.concatenate([ee[:3, 3], mat_to_rot6d(ee[:3, :3]), [grip]]).astype(np.float32)
