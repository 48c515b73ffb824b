"""Configuration of `juicer_diffusion`: upstream `DiffusionConfig` with JUICER's paper configuration as defaults.

The options shared with the `juicer_mlp` baselines (cameras, encoders, augmentation, which observations are
used, state noise, task conditioning, optimiser preset) live in `JuicerObservationConfig`, a dataclass mixin
that both configs inherit, so the two policies have the same field names and the same validation.

Defaults follow the JUICER paper (Ankile et al. 2024, appendix tables) and its code (`../shared/reference/
juicer.md` section 5). Fields inherited from `DiffusionConfig` keep their upstream meaning unless a comment
below says otherwise.
"""

import functools
import re
from dataclasses import dataclass, field

from lerobot.configs import NormalizationMode, PreTrainedConfig
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.optim import AdamWConfig, DiffuserSchedulerConfig
from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig
from lerobot.utils.constants import OBS_IMAGES, OBS_STATE

# The four JUICER tasks, in the order of the task embedding (index = row of the embedding table).
JUICER_TASKS: tuple[str, ...] = ("one_leg", "lamp", "round_table", "square_table")

_POOLINGS = ("avg", "spatial_softmax")


def _camera_key(name: str) -> str:
    """`front` -> `observation.images.front`; full keys are returned unchanged."""
    return name if name.startswith("observation.") else f"{OBS_IMAGES}.{name}"


def _norm_task(text: str) -> str:
    return re.sub(r"[\s_\-]+", " ", str(text).strip().lower())


@functools.lru_cache(maxsize=1)
def _env_task_descriptions() -> dict[str, str]:
    """{normalised task description: task name} of the tasks `lerobot_juicer.envs` has built (empty without it).

    `lerobot-eval` passes the env's `task_description` (a sentence) as the task string, so this lets a
    task-conditioned policy recognise it without hard-coding the sentences here.
    """
    try:
        from lerobot_juicer.envs.furniture import TASKS, make_task
    except Exception:  # noqa: BLE001  (no env package: names and aliases only)
        return {}
    out = {}
    for name in TASKS:
        try:
            out[_norm_task(make_task(name).task_description)] = name
        except Exception:  # noqa: BLE001  (task not built yet)
            continue
    return out


def match_task(task: str, known_tasks, aliases: dict[str, str] | None = None) -> int:
    """Index of the task string `task` in `known_tasks`.

    In order: the name itself (any case, spaces or dashes for underscores: "one_leg", "One leg"); an entry of
    `aliases` (string -> known task name, e.g. a dataset's task sentence); the `task_description` of a
    `lerobot_juicer` env task; a known name appearing as whole words in a longer string ("assemble the
    round_table"). Raises ValueError naming the string otherwise.
    """
    norm = _norm_task(task)
    known = [_norm_task(k) for k in known_tasks]
    if norm in known:
        return known.index(norm)
    for source in ({_norm_task(k): v for k, v in (aliases or {}).items()}, _env_task_descriptions()):
        name = source.get(norm)
        if name is not None and _norm_task(name) in known:
            return known.index(_norm_task(name))
    contained = [
        (len(k), i) for i, k in enumerate(known) if k and re.search(r"(?<![a-z0-9])" + re.escape(k) + r"(?![a-z0-9])", norm)
    ]
    if contained:
        return max(contained)[1]
    raise ValueError(
        f"Task {task!r} is not one of the known tasks {list(known_tasks)} (task_conditioning=True). Map it with "
        "--policy.task_aliases='{\"<task string>\": \"<known task>\"}' or extend --policy.known_tasks."
    )


@dataclass
class JuicerObservationConfig:
    """Options shared by `juicer_diffusion` and `juicer_mlp` (a mixin: not a policy config on its own).

    Cameras and encoders:
        vision_backbone: torchvision ResNet used per camera (JUICER: resnet18).
        pretrained_backbone_weights: torchvision weights to load, e.g. "ResNet18_Weights.IMAGENET1K_V1"
            (JUICER's choice; downloaded once by torchvision), or None (offline, random init).
        use_group_norm: replace every BatchNorm2d of the backbone by GroupNorm(C/16, C). Unlike upstream
            `diffusion`, this is allowed together with pretrained weights: the weights are loaded first and
            then the BatchNorm layers are replaced by fresh GroupNorm layers, exactly as JUICER did.
        use_separate_rgb_encoder_per_camera: one backbone per camera (JUICER: true) or one shared backbone.
        image_pooling: "avg" (global average pooling, JUICER) or "spatial_softmax" (upstream diffusion's
            keypoints, `spatial_softmax_num_keypoints` of them).
        image_projection_dim: per-camera Linear projection of the pooled features (JUICER: 512 -> 128).
        crop_shape: encoder input size (H, W) (JUICER: 224x224). Cameras listed in `crop_cameras` are cropped
            to it (random crop while training if `crop_is_random`, centre crop at evaluation); the other
            cameras are resized to it (JUICER's wrist view: its action labels are not translation invariant).
            None feeds the images at their native size.
        crop_region_shape: while training, random crops are drawn inside the centred region of this size
            (JUICER: CenterCrop(240, 280) then RandomCrop(224)); None draws them anywhere in the image.
        crop_cameras: cameras that are cropped (short names like "front" or full keys).
    Training-time image augmentation (both views; never at evaluation):
        image_augmentation: on/off.
        color_jitter: brightness, contrast, saturation and hue jitter strength, as torchvision ColorJitter
            (JUICER: 0.3 each); a single float or four floats (b, c, s, h). Hue must be <= 0.5.
        blur_kernel_size / blur_sigma: Gaussian blur kernel (odd) and range of sigma (JUICER: 5, [0.01, 2]).
            Every parameter is drawn per sample and per camera.
    Observations:
        use_environment_state: condition on `observation.environment_state` (privileged part poses).
            False by default: an image policy ignores it. A dataset without cameras always uses it (a
            state-only policy would otherwise be blind).
        task_conditioning: condition on the dataset/env task string through a learned embedding of
            `known_tasks` (`task_embedding_dim` wide), concatenated to the observation features. A task string
            is matched to a known task by name, by `task_aliases` ({string: known task}), by the
            `task_description` of the `lerobot_juicer` env tasks, or by a known name inside it; a dataset task
            that matches none is an error when the policy is created.
    State noise (the paper's state-noise baseline, training only):
        state_noise: add noise to the end-effector position and rotation of a fraction of the batch.
        state_noise_fraction: that fraction (JUICER: 0.2).
        state_noise_pos_std: position noise std in metres (1 cm). state_noise_rot_std: rotation noise, std of
            XYZ Euler angles in radians (0.1), applied in the end-effector frame. Unlike the original code the
            noise is in physical units: the state is un-normalised with the dataset statistics, perturbed and
            normalised again. It uses observation.state[0:3] (position) and [3:9] (6-D rotation: the first two
            columns of the rotation matrix), the layout of DESIGN section 2.
    Optimiser preset (JUICER: AdamW lr 1e-4, weight decay 1e-6, cosine with 500 warm-up steps, no clipping):
        optimizer_grad_clip_norm: 0 disables gradient clipping (LeRobot's convention).
    """

    vision_backbone: str = "resnet18"
    pretrained_backbone_weights: str | None = "ResNet18_Weights.IMAGENET1K_V1"
    use_group_norm: bool = True
    use_separate_rgb_encoder_per_camera: bool = True
    image_pooling: str = "avg"
    spatial_softmax_num_keypoints: int = 32
    image_projection_dim: int = 128
    crop_shape: tuple[int, int] | None = (224, 224)
    crop_is_random: bool = True
    crop_region_shape: tuple[int, int] | None = (240, 280)
    crop_cameras: tuple[str, ...] = ("front",)

    image_augmentation: bool = True
    color_jitter: tuple[float, ...] = (0.3, 0.3, 0.3, 0.3)
    blur_kernel_size: int = 5
    blur_sigma: tuple[float, float] = (0.01, 2.0)

    use_environment_state: bool = False
    task_conditioning: bool = False
    known_tasks: tuple[str, ...] = JUICER_TASKS
    task_aliases: dict[str, str] = field(default_factory=dict)
    task_embedding_dim: int = 128

    state_noise: bool = False
    state_noise_fraction: float = 0.2
    state_noise_pos_std: float = 0.01
    state_noise_rot_std: float = 0.1

    optimizer_lr: float = 1e-4
    optimizer_betas: tuple[float, float] = (0.9, 0.999)
    optimizer_eps: float = 1e-8
    optimizer_weight_decay: float = 1e-6
    optimizer_grad_clip_norm: float = 0.0
    scheduler_name: str = "cosine"
    scheduler_warmup_steps: int = 500

    # ---------------------------------------------------------------- derived views
    @property
    def env_state_feature(self) -> PolicyFeature | None:
        """`observation.environment_state` if the policy conditions on it, else None (see the class doc)."""
        ft = super().env_state_feature  # type: ignore[misc]
        if ft is None:
            return None
        if self.use_environment_state or not self.image_features:  # type: ignore[attr-defined]
            return ft
        return None

    @property
    def crop_camera_keys(self) -> tuple[str, ...]:
        return tuple(_camera_key(c) for c in self.crop_cameras)

    @property
    def color_jitter_strengths(self) -> tuple[float, float, float, float]:
        cj = tuple(float(v) for v in self.color_jitter)
        return (cj[0],) * 4 if len(cj) == 1 else cj  # type: ignore[return-value]

    @property
    def observation_delta_indices(self) -> list:
        return list(range(1 - self.n_obs_steps, 1))  # type: ignore[attr-defined]

    @property
    def action_delta_indices(self) -> list:
        # With n_obs_steps = 1 this is [0 .. horizon-1]: the chunk a_t .. a_{t+T_p-1} predicted from o_t.
        return list(range(1 - self.n_obs_steps, 1 - self.n_obs_steps + self.horizon))  # type: ignore[attr-defined]

    @property
    def reward_delta_indices(self) -> None:
        return None

    # ---------------------------------------------------------------- presets
    def get_optimizer_preset(self) -> AdamWConfig:
        return AdamWConfig(
            lr=self.optimizer_lr,
            betas=tuple(self.optimizer_betas),
            eps=self.optimizer_eps,
            weight_decay=self.optimizer_weight_decay,
            grad_clip_norm=self.optimizer_grad_clip_norm,
        )

    def get_scheduler_preset(self) -> DiffuserSchedulerConfig:
        return DiffuserSchedulerConfig(name=self.scheduler_name, num_warmup_steps=self.scheduler_warmup_steps)

    # ---------------------------------------------------------------- validation
    def _validate_juicer_options(self) -> None:
        """Checks of the shared options; each error names the bad value and the flag."""
        n_obs = self.n_obs_steps  # type: ignore[attr-defined]
        horizon = self.horizon  # type: ignore[attr-defined]
        n_act = self.n_action_steps  # type: ignore[attr-defined]
        for name, value in (("n_obs_steps", n_obs), ("horizon", horizon), ("n_action_steps", n_act)):
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"`{name}` must be a positive integer. Got {name}={value!r}.")
        if n_act > horizon - n_obs + 1:
            raise ValueError(
                f"`n_action_steps` must be <= horizon - n_obs_steps + 1 (the actions predicted from the current "
                f"step on). Got n_action_steps={n_act}, horizon={horizon}, n_obs_steps={n_obs}."
            )
        if not self.vision_backbone.startswith("resnet"):
            raise ValueError(f"`vision_backbone` must be a torchvision ResNet. Got {self.vision_backbone!r}.")
        if self.image_pooling not in _POOLINGS:
            raise ValueError(f"`image_pooling` must be one of {list(_POOLINGS)}. Got {self.image_pooling!r}.")
        if self.spatial_softmax_num_keypoints < 1:
            raise ValueError(
                f"`spatial_softmax_num_keypoints` must be >= 1. Got {self.spatial_softmax_num_keypoints}."
            )
        if self.image_projection_dim < 1:
            raise ValueError(f"`image_projection_dim` must be >= 1. Got {self.image_projection_dim}.")
        for name in ("crop_shape", "crop_region_shape"):
            shape = getattr(self, name)
            if shape is None:
                continue
            if len(shape) != 2 or any(int(d) <= 0 for d in shape):
                raise ValueError(f"`{name}` must be two positive integers (H, W) or null. Got {shape!r}.")
            setattr(self, name, (int(shape[0]), int(shape[1])))
        if self.crop_shape is not None and self.crop_region_shape is not None:
            if any(r < c for r, c in zip(self.crop_region_shape, self.crop_shape, strict=True)):
                raise ValueError(
                    f"`crop_region_shape` {self.crop_region_shape} must contain `crop_shape` {self.crop_shape}."
                )
        self.crop_cameras = tuple(self.crop_cameras)
        if len(self.color_jitter) not in (1, 4):
            raise ValueError(
                f"`color_jitter` must be one float or four (brightness, contrast, saturation, hue). "
                f"Got {self.color_jitter!r}."
            )
        b, c, s, h = self.color_jitter_strengths
        if min(b, c, s, h) < 0 or h > 0.5:
            raise ValueError(f"`color_jitter` values must be >= 0 and the hue one <= 0.5. Got {self.color_jitter!r}.")
        if self.blur_kernel_size < 1 or self.blur_kernel_size % 2 == 0:
            raise ValueError(f"`blur_kernel_size` must be a positive odd integer. Got {self.blur_kernel_size}.")
        if len(self.blur_sigma) != 2 or not (0 < self.blur_sigma[0] <= self.blur_sigma[1]):
            raise ValueError(f"`blur_sigma` must be (min, max) with 0 < min <= max. Got {self.blur_sigma!r}.")
        self.blur_sigma = (float(self.blur_sigma[0]), float(self.blur_sigma[1]))
        if len(set(self.known_tasks)) != len(self.known_tasks) or not self.known_tasks:
            raise ValueError(f"`known_tasks` must be a non-empty list of distinct names. Got {self.known_tasks!r}.")
        self.known_tasks = tuple(self.known_tasks)
        bad = {k: v for k, v in dict(self.task_aliases).items() if v not in self.known_tasks}
        if bad:
            raise ValueError(f"`task_aliases` maps to tasks that are not in known_tasks {list(self.known_tasks)}: {bad}.")
        if self.task_embedding_dim < 1:
            raise ValueError(f"`task_embedding_dim` must be >= 1. Got {self.task_embedding_dim}.")
        if not (0.0 <= self.state_noise_fraction <= 1.0):
            raise ValueError(f"`state_noise_fraction` must be in [0, 1]. Got {self.state_noise_fraction}.")
        if self.state_noise_pos_std < 0 or self.state_noise_rot_std < 0:
            raise ValueError(
                "`state_noise_pos_std` and `state_noise_rot_std` must be >= 0. "
                f"Got {self.state_noise_pos_std}, {self.state_noise_rot_std}."
            )
        if self.optimizer_lr <= 0:
            raise ValueError(f"`optimizer_lr` must be > 0. Got {self.optimizer_lr}.")
        if self.scheduler_warmup_steps < 0:
            raise ValueError(f"`scheduler_warmup_steps` must be >= 0. Got {self.scheduler_warmup_steps}.")
        if self.drop_n_last_frames is None:  # type: ignore[attr-defined]
            # As the original sampler (pad_after = T_a - 1): never start a window whose executed actions would
            # run past the episode end by more than T_a - 1 frames.
            self.drop_n_last_frames = max(0, horizon - n_act - n_obs + 1)
        elif self.drop_n_last_frames < 0:  # type: ignore[attr-defined]
            raise ValueError(f"`drop_n_last_frames` must be >= 0. Got {self.drop_n_last_frames}.")  # type: ignore[attr-defined]

    def validate_features(self) -> None:
        """Checks the dataset/env features against the options (called by the policy constructor)."""
        name = self.type  # type: ignore[attr-defined]
        if self.robot_state_feature is None:  # type: ignore[attr-defined]
            raise ValueError(
                f"`{name}` needs `{OBS_STATE}` among the input features. "
                f"Got {sorted(self.input_features or {})}."  # type: ignore[attr-defined]
            )
        images = self.image_features  # type: ignore[attr-defined]
        if not images and self.env_state_feature is None:
            raise ValueError(
                f"`{name}` needs at least one camera ({OBS_IMAGES}.*) or `observation.environment_state` "
                f"among the input features. Got {sorted(self.input_features or {})}."  # type: ignore[attr-defined]
            )
        if self.action_feature is None:  # type: ignore[attr-defined]
            raise ValueError(
                f"`{name}` needs `action` among the output features. Got {sorted(self.output_features or {})}."  # type: ignore[attr-defined]
            )
        if images:
            first_key, first_ft = next(iter(images.items()))
            for key, ft in images.items():
                if tuple(ft.shape) != tuple(first_ft.shape):
                    raise ValueError(
                        f"All cameras must have the same shape: `{key}` is {tuple(ft.shape)} but `{first_key}` "
                        f"is {tuple(first_ft.shape)}."
                    )
            unknown = [k for k in self.crop_camera_keys if k not in images]
            if unknown:
                raise ValueError(
                    f"`crop_cameras` {list(self.crop_cameras)} names cameras that are not inputs: {unknown}. "
                    f"Cameras: {list(images)}."
                )
            _, h, w = first_ft.shape
            if self.crop_shape is not None and any(k in images for k in self.crop_camera_keys):
                if self.crop_shape[0] > h or self.crop_shape[1] > w:
                    raise ValueError(
                        f"`crop_shape` {self.crop_shape} does not fit in the {h}x{w} images of {list(self.crop_camera_keys)}: "
                        "set --policy.crop_shape (and --policy.crop_region_shape) for this image size."
                    )
        if self.state_noise and self.robot_state_feature.shape[0] < 9:  # type: ignore[attr-defined]
            raise ValueError(
                "`state_noise` perturbs observation.state[0:3] (position) and [3:9] (6-D rotation); "
                f"observation.state has only {self.robot_state_feature.shape[0]} dimensions."  # type: ignore[attr-defined]
            )


def _default_normalization() -> dict[str, NormalizationMode]:
    # Images are fed as [0, 1] floats: the encoder augments them and applies the ImageNet mean/std itself,
    # as JUICER did. State, environment state and action: min-max to [-1, 1].
    return {
        FeatureType.VISUAL.value: NormalizationMode.IDENTITY,
        FeatureType.STATE.value: NormalizationMode.MIN_MAX,
        FeatureType.ENV.value: NormalizationMode.MIN_MAX,
        FeatureType.ACTION.value: NormalizationMode.MIN_MAX,
    }


@PreTrainedConfig.register_subclass("juicer_diffusion")
@dataclass
class JuicerDiffusionConfig(JuicerObservationConfig, DiffusionConfig):
    """JUICER's diffusion policy (`--policy.type=juicer_diffusion`): upstream Diffusion Policy with the paper's
    configuration (T_o 1, T_p 32, T_a 8; U-Net [256, 512, 1024] with FiLM; DDPM 100 steps for training,
    DDIM 8 steps for inference; two ResNet-18 + GroupNorm + average pooling + 512->128 projections).

    Options that differ from upstream `diffusion` (the shared ones are in `JuicerObservationConfig`):
        noise_scheduler_type: the sampler used at inference ("DDIM", JUICER). Training always uses the DDPM
            forward process: DDPM and DDIM share `add_noise` for the same betas, so a model trained through
            either scheduler object is the same DDPM-trained model.
        num_inference_steps: 8 (JUICER evaluates with DDIM 8).
        diffusion_step_embed_dim: 256 (sinusoidal 256 -> 1024 -> 256 as in JUICER's U-Net).
        drop_n_last_frames: null computes horizon - n_action_steps - n_obs_steps + 1 (24 at the defaults), like
            JUICER's sampler; set 0 for very short episodes.
        resize_shape / crop_ratio: not used (see `crop_shape`); setting them is an error.
    """

    n_obs_steps: int = 1
    horizon: int = 32
    n_action_steps: int = 8
    drop_n_last_frames: int | None = None

    normalization_mapping: dict[str, NormalizationMode] = field(default_factory=_default_normalization)

    down_dims: tuple[int, ...] = (256, 512, 1024)
    kernel_size: int = 5
    n_groups: int = 8
    diffusion_step_embed_dim: int = 256
    use_film_scale_modulation: bool = True

    noise_scheduler_type: str = "DDIM"
    num_train_timesteps: int = 100
    beta_schedule: str = "squaredcos_cap_v2"
    prediction_type: str = "epsilon"
    clip_sample: bool = True
    clip_sample_range: float = 1.0
    num_inference_steps: int | None = 8

    def __post_init__(self) -> None:
        if self.resize_shape is not None or self.crop_ratio != 1.0:
            raise ValueError(
                "`juicer_diffusion` does not use `resize_shape` / `crop_ratio` "
                f"(got resize_shape={self.resize_shape}, crop_ratio={self.crop_ratio}): cameras in `crop_cameras` "
                "are cropped to `crop_shape` and the others resized to it."
            )
        if self.crop_shape is not None:
            self.crop_shape = tuple(self.crop_shape)  # DiffusionConfig checks its entries
        super().__post_init__()  # DiffusionConfig: backbone, prediction type, scheduler, horizon vs down_dims
        self._validate_juicer_options()
        if self.num_train_timesteps < 1:
            raise ValueError(f"`num_train_timesteps` must be >= 1. Got {self.num_train_timesteps}.")
        if self.num_inference_steps is not None and not (1 <= self.num_inference_steps <= self.num_train_timesteps):
            raise ValueError(
                f"`num_inference_steps` must be in [1, num_train_timesteps={self.num_train_timesteps}]. "
                f"Got {self.num_inference_steps}."
            )
        if not self.down_dims or any(int(d) < 1 for d in self.down_dims):
            raise ValueError(f"`down_dims` must be positive integers. Got {self.down_dims!r}.")
        if any(int(d) % self.n_groups for d in self.down_dims):
            raise ValueError(
                f"Every entry of `down_dims` {tuple(self.down_dims)} must be divisible by n_groups={self.n_groups} "
                "(GroupNorm in the U-Net)."
            )
        if self.kernel_size < 1 or self.kernel_size % 2 == 0:
            raise ValueError(f"`kernel_size` must be a positive odd integer. Got {self.kernel_size}.")
        if self.diffusion_step_embed_dim < 2 or self.diffusion_step_embed_dim % 2:
            raise ValueError(
                f"`diffusion_step_embed_dim` must be an even integer >= 2. Got {self.diffusion_step_embed_dim}."
            )
