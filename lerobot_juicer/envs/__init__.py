"""Furniture-assembly environments (MuJoCo): gymnasium ids and the LeRobot `--env.type=juicer` config."""

import gymnasium as gym

GYM_IDS = {
    "one_leg": "lerobot_juicer/OneLeg-v0",
    "lamp": "lerobot_juicer/Lamp-v0",
    "round_table": "lerobot_juicer/RoundTable-v0",
    "square_table": "lerobot_juicer/SquareTable-v0",
}

for _task, _gym_id in GYM_IDS.items():
    if _gym_id not in gym.registry:
        # No max_episode_steps here: the env truncates itself at `episode_length` and exposes
        # `_max_episode_steps`, which lerobot-eval reads.
        gym.register(id=_gym_id, entry_point="lerobot_juicer.envs.furniture_env:FurnitureEnv", kwargs={"task": _task})

from lerobot_juicer.envs.configs import JuicerEnvConfig  # noqa: E402,F401  (registers --env.type=juicer)
