"""LeRobot env config `--env.type=juicer`: makes the furniture envs available to `lerobot-eval` / `lerobot-train`."""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_IMAGES, OBS_STATE

from lerobot_juicer.envs.furniture import TASKS, make_task
from lerobot_juicer.envs.furniture.base import RANDOMNESS_LEVELS
from lerobot_juicer.envs.furniture_env import ACTION_DIM, AGENT_POS_DIM, CONTROL_HZ, OBS_TYPES
from lerobot_juicer.envs.scene import CAMERAS


@EnvConfig.register_subclass("juicer")
@dataclass
class JuicerEnvConfig(EnvConfig):
    task: str | None = "one_leg"
    fps: int = CONTROL_HZ
    randomness: str = "low"
    obs_type: str = "pixels_agent_pos"
    image_height: int = 240
    image_width: int = 320
    episode_length: int | None = None  # None: the task's default (one_leg: 1000)
    render_mode: str = "rgb_array"
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    # Camera features are keyed by their dataset names (not "pixels/<cam>"): `--eval.recording=true` rejects '/'.
    features_map: dict[str, str] = field(default_factory=dict)

    def __post_init__(self):
        if self.task not in TASKS:
            raise ValueError(f"--env.task must be one of {TASKS}, got {self.task!r}")
        if self.randomness not in RANDOMNESS_LEVELS:
            raise ValueError(f"--env.randomness must be one of {RANDOMNESS_LEVELS}, got {self.randomness!r}")
        if self.obs_type not in OBS_TYPES:
            raise ValueError(f"--env.obs_type must be one of {OBS_TYPES}, got {self.obs_type!r}")
        if self.episode_length is not None and self.episode_length <= 0:
            raise ValueError(f"--env.episode_length must be positive, got {self.episode_length}")
        n_parts = len(make_task(self.task).parts)  # raises "not implemented yet" for the unbuilt tasks
        self.features[ACTION] = PolicyFeature(type=FeatureType.ACTION, shape=(ACTION_DIM,))
        self.features_map[ACTION] = ACTION
        self.features["agent_pos"] = PolicyFeature(type=FeatureType.STATE, shape=(AGENT_POS_DIM,))
        self.features_map["agent_pos"] = OBS_STATE
        if self.obs_type in ("pixels_agent_pos", "pixels_state"):
            for cam in CAMERAS:
                key = f"{OBS_IMAGES}.{cam}"
                self.features[key] = PolicyFeature(type=FeatureType.VISUAL, shape=(self.image_height, self.image_width, 3))
                self.features_map[key] = key
        if self.obs_type in ("state", "pixels_state"):
            self.features["environment_state"] = PolicyFeature(type=FeatureType.ENV, shape=(7 * n_parts,))
            self.features_map["environment_state"] = OBS_ENV_STATE

    @property
    def package_name(self) -> str:
        return "lerobot_juicer"

    @property
    def gym_id(self) -> str:
        from lerobot_juicer.envs import GYM_IDS

        return GYM_IDS[self.task]

    @property
    def gym_kwargs(self) -> dict:
        return {
            "obs_type": self.obs_type,
            "randomness": self.randomness,
            "image_height": self.image_height,
            "image_width": self.image_width,
            "episode_length": self.episode_length,
            "render_mode": self.render_mode,
        }
