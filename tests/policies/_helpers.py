"""Helpers of the policy tests: tiny configurations, random batches and tiny LeRobotDatasets (DESIGN section 3).

Everything is small enough for a 2-core CPU: 64x80 cameras, 56x56 encoder inputs, a 3-level U-Net of width 32,
no pretrained weights (there is no network access in CI).
"""

import importlib
import os
import sys
from pathlib import Path

import numpy as np
import torch

REPO_ROOT = Path(__file__).resolve().parents[2]
if str(REPO_ROOT) not in sys.path:  # tests also run before `pip install -e .`
    sys.path.insert(0, str(REPO_ROOT))

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

from lerobot.configs.types import FeatureType, PolicyFeature  # noqa: E402

import lerobot_juicer.policies  # noqa: E402,F401  (registers juicer_diffusion / juicer_mlp)

IMG_H, IMG_W = 64, 80
STATE_DIM, ENV_DIM, ACTION_DIM, SIM_STATE_DIM = 16, 35, 10, 20
FPS = 10

# Paper-size features (the parameter count is defined for two 240x320 cameras).
PAPER_INPUTS = {
    "observation.images.front": PolicyFeature(FeatureType.VISUAL, (3, 240, 320)),
    "observation.images.wrist": PolicyFeature(FeatureType.VISUAL, (3, 240, 320)),
    "observation.state": PolicyFeature(FeatureType.STATE, (STATE_DIM,)),
    "observation.environment_state": PolicyFeature(FeatureType.ENV, (ENV_DIM,)),
}
TINY_INPUTS = {
    "observation.images.front": PolicyFeature(FeatureType.VISUAL, (3, IMG_H, IMG_W)),
    "observation.images.wrist": PolicyFeature(FeatureType.VISUAL, (3, IMG_H, IMG_W)),
    "observation.state": PolicyFeature(FeatureType.STATE, (STATE_DIM,)),
    "observation.environment_state": PolicyFeature(FeatureType.ENV, (ENV_DIM,)),
}
STATE_ONLY_INPUTS = {
    "observation.state": PolicyFeature(FeatureType.STATE, (STATE_DIM,)),
    "observation.environment_state": PolicyFeature(FeatureType.ENV, (ENV_DIM,)),
}
OUTPUTS = {"action": PolicyFeature(FeatureType.ACTION, (ACTION_DIM,))}

# Small-model overrides, as keyword arguments and as lerobot-train flags.
TINY_ENCODER = {
    "pretrained_backbone_weights": None,
    "crop_shape": (56, 56),
    "crop_region_shape": (64, 72),
    "image_projection_dim": 16,
    "device": "cpu",
}
TINY_DIFFUSION = {**TINY_ENCODER, "down_dims": (32, 64, 128), "diffusion_step_embed_dim": 32}
TINY_MLP = {**TINY_ENCODER, "mlp_width": 64, "mlp_num_blocks": 2}

TINY_ENCODER_FLAGS = [
    "--policy.pretrained_backbone_weights=null",
    "--policy.crop_shape=[56,56]",
    "--policy.crop_region_shape=[64,72]",
    "--policy.image_projection_dim=16",
    "--policy.device=cpu",
    "--policy.push_to_hub=false",
]
TINY_DIFFUSION_FLAGS = [*TINY_ENCODER_FLAGS, "--policy.down_dims=[32,64,128]", "--policy.diffusion_step_embed_dim=32"]
TINY_MLP_FLAGS = [*TINY_ENCODER_FLAGS, "--policy.mlp_width=64", "--policy.mlp_num_blocks=2"]


def tiny_diffusion_config(inputs=None, **overrides):
    from lerobot_juicer.policies import JuicerDiffusionConfig

    kw = {**TINY_DIFFUSION, **overrides}
    return JuicerDiffusionConfig(input_features=dict(inputs or TINY_INPUTS), output_features=dict(OUTPUTS), **kw)


def tiny_mlp_config(inputs=None, **overrides):
    from lerobot_juicer.policies import JuicerMLPConfig

    kw = {**TINY_MLP, **overrides}
    return JuicerMLPConfig(input_features=dict(inputs or TINY_INPUTS), output_features=dict(OUTPUTS), **kw)


def random_obs(batch_size=1, inputs=None, n_obs_steps=None, generator=None):
    """A normalised observation batch (images in [0, 1]); with n_obs_steps, a (B, T, ...) training layout."""
    inputs = inputs or TINY_INPUTS
    g = generator or torch.Generator().manual_seed(0)
    obs = {}
    for key, ft in inputs.items():
        shape = (batch_size,) + ((n_obs_steps,) if n_obs_steps else ()) + tuple(ft.shape)
        obs[key] = torch.rand(shape, generator=g) if ft.type is FeatureType.VISUAL else torch.randn(shape, generator=g)
    return obs


def juicer_env_available() -> bool:
    """True once `lerobot_juicer.envs` registers the `juicer` LeRobot env config."""
    try:
        importlib.import_module("lerobot_juicer.envs")
        from lerobot.envs.configs import EnvConfig

        return "juicer" in EnvConfig.get_known_choices()
    except Exception:  # noqa: BLE001  (any import failure means: not there yet)
        return False


def _expert(state: np.ndarray, target: np.ndarray) -> np.ndarray:
    """A learnable 'expert': move 20% of the way to the target, keep the rotation, close the gripper near it."""
    act = np.zeros(ACTION_DIM, dtype=np.float32)
    act[:3] = state[:3] + 0.2 * (target - state[:3])
    act[3:9] = state[3:9]
    act[9] = 1.0 if np.linalg.norm(target - state[:3]) < 0.05 else -1.0
    return act


def write_tiny_dataset(root: Path, *, cameras: bool, n_episodes: int = 3, length: int = 12, seed: int = 0):
    """A LeRobotDataset v3 with the features of DESIGN section 3 (no cameras for a state-only dataset)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    features = {
        "observation.state": {"dtype": "float32", "shape": (STATE_DIM,), "names": None},
        "observation.environment_state": {"dtype": "float32", "shape": (ENV_DIM,), "names": None},
        "action": {"dtype": "float32", "shape": (ACTION_DIM,), "names": None},
        "bottleneck": {"dtype": "bool", "shape": (1,), "names": None},
        "source": {"dtype": "string", "shape": (1,), "names": None},
        "sim_state": {"dtype": "float64", "shape": (SIM_STATE_DIM,), "names": None},
    }
    if cameras:
        for cam in ("front", "wrist"):
            features[f"observation.images.{cam}"] = {
                "dtype": "video",
                "shape": (IMG_H, IMG_W, 3),
                "names": ["height", "width", "channels"],
            }
    rng = np.random.default_rng(seed)
    ds = LeRobotDataset.create(
        repo_id="local/tiny_juicer" + ("" if cameras else "_state"),
        fps=FPS,
        features=features,
        root=root,
        robot_type="panda",
        use_videos=cameras,
    )
    try:
        for ep in range(n_episodes):
            target = rng.uniform(-0.2, 0.2, size=3).astype(np.float32)
            state = np.zeros(STATE_DIM, dtype=np.float32)
            state[:3] = rng.uniform(-0.3, 0.3, size=3)
            state[3:9] = np.array([1, 0, 0, 0, 1, 0], dtype=np.float32)  # identity rotation
            state[15] = 0.06
            env_state = np.zeros(ENV_DIM, dtype=np.float32)
            env_state[:3] = target
            env_state[3::7] = 1.0  # quaternion w of each part
            for t in range(length):
                act = _expert(state, target)
                frame = {
                    "observation.state": state.copy(),
                    "observation.environment_state": env_state.copy(),
                    "action": act,
                    "bottleneck": np.array([t == length // 2]),
                    "source": "scripted",
                    "sim_state": rng.normal(size=SIM_STATE_DIM),
                    "task": "one_leg",
                }
                if cameras:
                    # A bright square at a position that depends on the end-effector: learnable from pixels.
                    for cam, gain in (("front", 1.0), ("wrist", -1.0)):
                        img = np.full((IMG_H, IMG_W, 3), 40, dtype=np.uint8)
                        cy = int(np.clip(IMG_H / 2 + gain * state[0] * 60, 6, IMG_H - 7))
                        cx = int(np.clip(IMG_W / 2 + gain * state[1] * 60, 6, IMG_W - 7))
                        img[cy - 6 : cy + 6, cx - 6 : cx + 6] = (220, 180, 60)
                        frame[f"observation.images.{cam}"] = img
                ds.add_frame(frame)
                new_pos = act[:3]
                state[9:12] = (new_pos - state[:3]) * FPS
                state[:3] = new_pos
            ds.save_episode()
    finally:
        ds.finalize()
    return root
