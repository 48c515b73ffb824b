"""`juicer_diffusion`: upstream LeRobot Diffusion Policy, subclassed where JUICER differs.

What is reused unchanged from `lerobot.policies.diffusion.modeling_diffusion`: the 1-D conditional U-Net with
FiLM (`DiffusionConditionalUnet1d`), the loss (`DiffusionModel.compute_loss`), sampling
(`DiffusionModel.conditional_sample` / `generate_actions`), the observation and action queues
(`DiffusionPolicy.select_action` / `predict_action_chunk` / `reset`), the ResNet trunk construction and forward
of `DiffusionRgbEncoder`, `SpatialSoftmax` and `_replace_submodules`.

What differs (the classes below):
- `JuicerRgbEncoder(DiffusionRgbEncoder)`: ImageNet weights *then* BatchNorm -> GroupNorm (upstream refuses the
  combination), global average pooling and a Linear 512 -> 128 projection; JUICER's training augmentation
  (colour jitter + Gaussian blur per sample) and per-camera geometry (random crop of the front view, resize of
  the wrist view), ImageNet mean/std normalisation inside the encoder.
- `JuicerObservationEncoder`: the conditioning vector [state, camera features, (environment state)] x T_o
  (+ task embedding). Shared with `juicer_mlp` (one module, imported there).
- `StateNoise`: the state-noise baseline in physical units.
- `JuicerDiffusionModel(DiffusionModel)` / `JuicerDiffusionPolicy(DiffusionPolicy)`: wire these in.
"""

from collections import deque
from types import SimpleNamespace

import torch
import torch.nn.functional as F  # noqa: N812
import torchvision.transforms.functional as TF  # noqa: N812
from lerobot.configs import NormalizationMode
from lerobot.policies.diffusion.modeling_diffusion import (
    DiffusionConditionalUnet1d,
    DiffusionModel,
    DiffusionPolicy,
    DiffusionRgbEncoder,
    _make_noise_scheduler,
    _replace_submodules,
)
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import OBS_ENV_STATE, OBS_IMAGES, OBS_STATE
from lerobot.utils.import_utils import require_package
from torch import Tensor, nn

from .configuration_juicer_diffusion import JuicerDiffusionConfig, JuicerObservationConfig, match_task

# Batch key holding the index of the task string in `config.known_tasks` (B,) or (B, n_obs_steps).
TASK_ID_KEY = "juicer_task_id"

_IMAGENET_MEAN = (0.485, 0.456, 0.406)
_IMAGENET_STD = (0.229, 0.224, 0.225)


# ================================================================================================ images
def _grayscale(x: Tensor) -> Tensor:
    """(B, 3, H, W) -> (B, 1, H, W), ITU-R 601-2 luma as torchvision."""
    r, g, b = x.unbind(dim=-3)
    return (0.2989 * r + 0.587 * g + 0.114 * b).unsqueeze(-3)


def _rgb_to_hsv(x: Tensor) -> Tensor:
    r, g, b = x.unbind(dim=-3)
    maxc = x.amax(dim=-3)
    minc = x.amin(dim=-3)
    eqc = maxc == minc
    cr = maxc - minc
    ones = torch.ones_like(maxc)
    s = cr / torch.where(eqc, ones, maxc)
    cr_div = torch.where(eqc, ones, cr)
    rc, gc, bc = (maxc - r) / cr_div, (maxc - g) / cr_div, (maxc - b) / cr_div
    hr = (maxc == r) * (bc - gc)
    hg = ((maxc == g) & (maxc != r)) * (2.0 + rc - bc)
    hb = ((maxc != g) & (maxc != r)) * (4.0 + gc - rc)
    h = torch.fmod((hr + hg + hb) / 6.0 + 1.0, 1.0)
    return torch.stack((h, s, maxc), dim=-3)


def _hsv_to_rgb(x: Tensor) -> Tensor:
    h, s, v = x.unbind(dim=-3)
    i = torch.floor(h * 6.0)
    f = h * 6.0 - i
    i = i.to(torch.int64) % 6
    p = (v * (1.0 - s)).clamp(0.0, 1.0)
    q = (v * (1.0 - s * f)).clamp(0.0, 1.0)
    t = (v * (1.0 - s * (1.0 - f))).clamp(0.0, 1.0)
    r = torch.stack((v, q, p, p, t, v), dim=-3)
    g = torch.stack((t, v, v, q, p, p), dim=-3)
    b = torch.stack((p, p, t, v, v, q), dim=-3)
    idx = i.unsqueeze(-3)
    return torch.cat((r.gather(-3, idx), g.gather(-3, idx), b.gather(-3, idx)), dim=-3)


class JuicerImageAugmentation(nn.Module):
    """JUICER's training-time photometric augmentation, with parameters drawn per sample.

    ColorJitter(brightness, contrast, saturation, hue) as torchvision (the four adjustments in a random order)
    followed by GaussianBlur(kernel, sigma ~ U[sigma_min, sigma_max]) with reflect padding. Input and output:
    (B, 3, H, W) floats in [0, 1]. No learnable parameters.
    """

    def __init__(self, color_jitter: tuple[float, float, float, float], blur_kernel_size: int, blur_sigma):
        super().__init__()
        self.brightness, self.contrast, self.saturation, self.hue = (float(v) for v in color_jitter)
        self.blur_kernel_size = int(blur_kernel_size)
        self.blur_sigma = (float(blur_sigma[0]), float(blur_sigma[1]))

    @staticmethod
    def _factor(b: int, strength: float, ref: Tensor) -> Tensor:
        lo = max(0.0, 1.0 - strength)
        return torch.empty(b, 1, 1, 1, device=ref.device, dtype=ref.dtype).uniform_(lo, 1.0 + strength)

    def color_jitter(self, x: Tensor) -> Tensor:
        b = x.shape[0]
        for op in torch.randperm(4).tolist():
            if op == 0 and self.brightness > 0:
                x = (x * self._factor(b, self.brightness, x)).clamp(0.0, 1.0)
            elif op == 1 and self.contrast > 0:
                mean = _grayscale(x).mean(dim=(-3, -2, -1), keepdim=True)
                f = self._factor(b, self.contrast, x)
                x = (f * x + (1.0 - f) * mean).clamp(0.0, 1.0)
            elif op == 2 and self.saturation > 0:
                f = self._factor(b, self.saturation, x)
                x = (f * x + (1.0 - f) * _grayscale(x)).clamp(0.0, 1.0)
            elif op == 3 and self.hue > 0:
                shift = torch.empty(b, 1, 1, device=x.device, dtype=x.dtype).uniform_(-self.hue, self.hue)
                hsv = _rgb_to_hsv(x)
                h = torch.remainder(hsv[:, 0] + shift, 1.0)
                x = _hsv_to_rgb(torch.stack((h, hsv[:, 1], hsv[:, 2]), dim=1))
        return x

    def gaussian_blur(self, x: Tensor) -> Tensor:
        k = self.blur_kernel_size
        if k <= 1:
            return x
        b, c, h, w = x.shape
        sigma = torch.empty(b, device=x.device, dtype=x.dtype).uniform_(*self.blur_sigma)
        half = (k - 1) * 0.5
        t = torch.linspace(-half, half, k, device=x.device, dtype=x.dtype)
        kernel = torch.exp(-0.5 * (t[None, :] / sigma[:, None]) ** 2)
        kernel = (kernel / kernel.sum(dim=1, keepdim=True)).repeat_interleave(c, dim=0)  # (B*C, k)
        pad = k // 2
        y = F.pad(x.reshape(1, b * c, h, w), (pad, pad, pad, pad), mode="reflect")
        y = F.conv2d(y, kernel[:, None, None, :], groups=b * c)
        y = F.conv2d(y, kernel[:, None, :, None], groups=b * c)
        return y.reshape(b, c, h, w)

    def forward(self, x: Tensor) -> Tensor:
        return self.gaussian_blur(self.color_jitter(x))


def random_crop_per_sample(x: Tensor, size: tuple[int, int], region: tuple[int, int] | None = None) -> Tensor:
    """A different random `size` crop for every image of (B, C, H, W), inside the centred `region`."""
    b, _, h_img, w_img = x.shape
    ch, cw = size
    rh, rw = (h_img, w_img) if region is None else (min(region[0], h_img), min(region[1], w_img))
    top0 = int(round((h_img - rh) / 2.0))
    left0 = int(round((w_img - rw) / 2.0))
    oy = top0 + torch.randint(0, rh - ch + 1, (b,), device=x.device)
    ox = left0 + torch.randint(0, rw - cw + 1, (b,), device=x.device)
    rows = (oy[:, None] + torch.arange(ch, device=x.device))[:, :, None]  # (B, ch, 1)
    cols = (ox[:, None] + torch.arange(cw, device=x.device))[:, None, :]  # (B, 1, cw)
    batch_idx = torch.arange(b, device=x.device)[:, None, None]
    return x.permute(0, 2, 3, 1)[batch_idx, rows, cols].permute(0, 3, 1, 2).contiguous()


class JuicerRgbEncoder(DiffusionRgbEncoder):
    """One camera's encoder: [augment] -> crop or resize -> ImageNet normalise -> ResNet trunk -> pool -> Linear.

    Built on upstream `DiffusionRgbEncoder`: its constructor builds the torchvision trunk (loading
    `pretrained_backbone_weights`) and its forward runs trunk -> pool -> out; this class then swaps BatchNorm for
    GroupNorm (allowed after loading weights, as JUICER), replaces the pooling / projection and does JUICER's
    image preprocessing itself (upstream crops the whole batch identically and only by one rule for all cameras).

    `crop=True` (the front view): random crop of `crop_shape` inside the centred `crop_region_shape` while
    training, centre crop at evaluation. `crop=False` (the wrist view): resized to `crop_shape`, never cropped.
    """

    def __init__(self, config: JuicerObservationConfig, crop: bool = True):
        upstream_view = SimpleNamespace(
            resize_shape=None,
            crop_shape=config.crop_shape,  # only sizes upstream's dry run; its crop modules are dropped below
            crop_is_random=False,
            vision_backbone=config.vision_backbone,
            pretrained_backbone_weights=config.pretrained_backbone_weights,
            use_group_norm=False,  # done below, after the weights are loaded
            image_features=config.image_features,
            spatial_softmax_num_keypoints=config.spatial_softmax_num_keypoints,
        )
        super().__init__(upstream_view)
        self.do_crop = False
        for attr in ("center_crop", "maybe_random_crop"):
            if hasattr(self, attr):
                delattr(self, attr)

        if config.use_group_norm:
            self.backbone = _replace_submodules(
                root_module=self.backbone,
                predicate=lambda m: isinstance(m, nn.BatchNorm2d),
                func=lambda m: nn.GroupNorm(num_groups=m.num_features // 16, num_channels=m.num_features),
            )
        feature_channels = self.pool._in_c  # channels of the trunk's last feature map (512 for resnet18)
        if config.image_pooling == "avg":
            self.pool = nn.AdaptiveAvgPool2d(1)
            pooled_dim = feature_channels
        else:  # "spatial_softmax": keep upstream's keypoints
            pooled_dim = 2 * config.spatial_softmax_num_keypoints
        self.out = nn.Linear(pooled_dim, config.image_projection_dim)
        self.relu = nn.Identity()  # JUICER's projection is linear
        self.feature_dim = config.image_projection_dim

        self.crop = crop
        self.crop_shape = config.crop_shape
        self.crop_region_shape = config.crop_region_shape
        self.crop_is_random = config.crop_is_random
        self.augment = (
            JuicerImageAugmentation(config.color_jitter_strengths, config.blur_kernel_size, config.blur_sigma)
            if config.image_augmentation
            else None
        )
        self.register_buffer("image_mean", torch.tensor(_IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("image_std", torch.tensor(_IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    def preprocess(self, x: Tensor, crop: bool | None = None) -> Tensor:
        """[0, 1] images (B, 3, H, W) -> encoder input (B, 3, *crop_shape), normalised with ImageNet statistics."""
        crop = self.crop if crop is None else crop
        if self.training and self.augment is not None:
            x = self.augment(x)
        if self.crop_shape is not None and tuple(x.shape[-2:]) != tuple(self.crop_shape):
            if not crop:
                x = TF.resize(x, list(self.crop_shape), antialias=True)
            elif self.training and self.crop_is_random:
                x = random_crop_per_sample(x, self.crop_shape, self.crop_region_shape)
            else:
                x = TF.center_crop(x, list(self.crop_shape))
        return (x - self.image_mean) / self.image_std

    def forward(self, x: Tensor, crop: bool | None = None) -> Tensor:
        """(B, 3, H, W) in [0, 1] -> (B, image_projection_dim)."""
        return super().forward(self.preprocess(x, crop))


# ================================================================================================ conditioning
def add_task_ids(batch: dict, config: JuicerObservationConfig) -> dict:
    """With task conditioning, add `TASK_ID_KEY` (B,) from `batch["task"]` (a string or a list of strings)."""
    if not config.task_conditioning or TASK_ID_KEY in batch:
        return batch
    tasks = batch.get("task")
    if tasks is None:
        raise ValueError(
            "task_conditioning=True needs the task string in batch['task'] (LeRobot datasets and lerobot-eval "
            "provide it)."
        )
    if isinstance(tasks, str):
        tasks = [tasks]
    state = batch[OBS_STATE]
    if len(tasks) == 1 and state.shape[0] > 1:
        tasks = list(tasks) * state.shape[0]
    ids = [match_task(t, config.known_tasks, config.task_aliases) for t in tasks]
    ids = torch.tensor(ids, dtype=torch.long, device=state.device)
    batch = dict(batch)
    batch[TASK_ID_KEY] = ids
    return batch


class JuicerObservationEncoder(nn.Module):
    """The conditioning vector of both JUICER policies.

    Per observation step: [observation.state (16), camera features (128 per camera), environment state (if
    used)]; flattened over the n_obs_steps, then the task embedding (if used) is appended. JUICER at T_o = 1:
    16 + 2 x 128 = 272. `output_dim` is its size.

    Expects the upstream layout: `observation.state` (B, T_o, D), `observation.images` (B, T_o, N, 3, H, W) with
    the cameras stacked in `config.image_features` order, `observation.environment_state` (B, T_o, E).
    """

    def __init__(self, config: JuicerObservationConfig):
        super().__init__()
        self.camera_keys = list(config.image_features)
        crop_keys = set(config.crop_camera_keys)
        self.camera_crop = [key in crop_keys for key in self.camera_keys]
        self.separate_encoders = bool(config.use_separate_rgb_encoder_per_camera)
        if self.camera_keys:
            if self.separate_encoders:
                self.rgb_encoder = nn.ModuleList([JuicerRgbEncoder(config, crop=c) for c in self.camera_crop])
            else:
                self.rgb_encoder = JuicerRgbEncoder(config)
        self.use_env_state = config.env_state_feature is not None
        per_step = config.robot_state_feature.shape[0]
        per_step += len(self.camera_keys) * config.image_projection_dim
        if self.use_env_state:
            per_step += config.env_state_feature.shape[0]
        self.task_embedding = (
            nn.Embedding(len(config.known_tasks), config.task_embedding_dim) if config.task_conditioning else None
        )
        self.output_dim = per_step * config.n_obs_steps + (config.task_embedding_dim if config.task_conditioning else 0)

    def encode_camera(self, index: int, images: Tensor) -> Tensor:
        encoder = self.rgb_encoder[index] if self.separate_encoders else self.rgb_encoder
        return encoder(images, crop=self.camera_crop[index])

    def forward(self, batch: dict[str, Tensor]) -> Tensor:
        state = batch[OBS_STATE]
        b, s = state.shape[:2]
        feats = [state]
        if self.camera_keys:
            images = batch[OBS_IMAGES]
            for i in range(len(self.camera_keys)):
                feats.append(self.encode_camera(i, images[:, :, i].flatten(0, 1)).reshape(b, s, -1))
        if self.use_env_state:
            feats.append(batch[OBS_ENV_STATE])
        cond = torch.cat(feats, dim=-1).flatten(start_dim=1)
        if self.task_embedding is not None:
            ids = batch[TASK_ID_KEY]
            if ids.ndim == 2:
                ids = ids[:, -1]
            cond = torch.cat([cond, self.task_embedding(ids.to(cond.device))], dim=-1)
        return cond


def check_dataset_fits(config: JuicerObservationConfig, dataset_meta=None) -> None:
    """Fail early, naming the flag, when the dataset cannot train this configuration.

    With task conditioning, every task string of the dataset must map to a known task. `drop_n_last_frames`
    must leave frames to train on.
    """
    if config.task_conditioning and getattr(dataset_meta, "tasks", None) is not None:
        tasks = getattr(dataset_meta.tasks, "index", dataset_meta.tasks)
        for task in list(tasks):
            match_task(task, config.known_tasks, config.task_aliases)
    episodes = getattr(dataset_meta, "episodes", None)
    if episodes is None or config.drop_n_last_frames <= 0:
        return
    try:
        lengths = [int(n) for n in episodes["length"]]
    except (KeyError, TypeError):
        return
    if lengths and max(lengths) <= config.drop_n_last_frames:
        raise ValueError(
            f"drop_n_last_frames={config.drop_n_last_frames} (horizon - n_action_steps - n_obs_steps + 1 by default) "
            f"drops every frame: the longest episode has {max(lengths)} frames. Pass a smaller "
            "--policy.drop_n_last_frames (e.g. 0) for such short episodes."
        )


# ================================================================================================ state noise
def rotation_6d_to_matrix(d6: Tensor) -> Tensor:
    """6-D rotation (first two columns of R) -> R, by Gram-Schmidt (DESIGN section 2)."""
    a1, a2 = d6[..., 0:3], d6[..., 3:6]
    b1 = F.normalize(a1, dim=-1)
    b2 = F.normalize(a2 - (b1 * a2).sum(dim=-1, keepdim=True) * b1, dim=-1)
    b3 = torch.cross(b1, b2, dim=-1)
    return torch.stack((b1, b2, b3), dim=-1)


def matrix_to_rotation_6d(rot: Tensor) -> Tensor:
    return torch.cat((rot[..., :, 0], rot[..., :, 1]), dim=-1)


def euler_xyz_to_matrix(angles: Tensor) -> Tensor:
    """Intrinsic XYZ Euler angles -> Rx @ Ry @ Rz (pytorch3d's "XYZ", as JUICER's noise)."""
    c, s = torch.cos(angles), torch.sin(angles)
    one, zero = torch.ones_like(c[..., 0]), torch.zeros_like(c[..., 0])

    def mat(rows):
        return torch.stack([torch.stack(r, dim=-1) for r in rows], dim=-2)

    rx = mat([(one, zero, zero), (zero, c[..., 0], -s[..., 0]), (zero, s[..., 0], c[..., 0])])
    ry = mat([(c[..., 1], zero, s[..., 1]), (zero, one, zero), (-s[..., 1], zero, c[..., 1])])
    rz = mat([(c[..., 2], -s[..., 2], zero), (s[..., 2], c[..., 2], zero), (zero, zero, one)])
    return rx @ ry @ rz


def _state_affine(stats: dict | None, mode: NormalizationMode, dim: int, eps: float = 1e-8):
    """(scale, offset) such that normalised = physical * scale + offset, as LeRobot's NormalizerProcessorStep."""
    nan = torch.full((dim,), float("nan"))
    if mode == NormalizationMode.IDENTITY:
        return torch.ones(dim), torch.zeros(dim)
    if not stats:
        return nan, nan.clone()

    def get(name):
        return torch.as_tensor(stats[name], dtype=torch.float32).reshape(-1) if name in stats else None

    if mode == NormalizationMode.MEAN_STD:
        mean, std = get("mean"), get("std")
        if mean is None or std is None:
            return nan, nan.clone()
        scale = 1.0 / (std + eps)
        return scale, -mean * scale
    lo_hi = {
        NormalizationMode.MIN_MAX: ("min", "max"),
        NormalizationMode.QUANTILES: ("q01", "q99"),
        NormalizationMode.QUANTILE10: ("q10", "q90"),
    }.get(mode)
    if lo_hi is None:
        raise ValueError(f"state_noise does not support the state normalisation mode {mode}.")
    lo, hi = get(lo_hi[0]), get(lo_hi[1])
    if lo is None or hi is None:
        return nan, nan.clone()
    denom = hi - lo
    denom = torch.where(denom == 0, torch.full_like(denom, eps), denom)
    scale = 2.0 / denom
    return scale, -lo * scale - 1.0


class StateNoise(nn.Module):
    """The paper's state-noise baseline (Ke et al.), in physical units.

    A fraction of the batch gets N(0, pos_std) metres on observation.state[0:3] and a rotation by XYZ Euler
    angles ~ N(0, rot_std) rad (end-effector frame) on the 6-D rotation [3:9]. The normalised state is mapped back
    to physical units with the dataset statistics, perturbed, and normalised again. The statistics are kept as
    buffers so that a checkpoint resumes with them.
    """

    def __init__(self, config: JuicerObservationConfig, dataset_stats: dict | None = None):
        super().__init__()
        dim = config.robot_state_feature.shape[0]
        mode = config.normalization_mapping.get("STATE", NormalizationMode.IDENTITY)
        stats = (dataset_stats or {}).get(OBS_STATE)
        scale, offset = _state_affine(stats, NormalizationMode(mode), dim)
        self.register_buffer("scale", scale)
        self.register_buffer("offset", offset)
        self.fraction = config.state_noise_fraction
        self.pos_std = config.state_noise_pos_std
        self.rot_std = config.state_noise_rot_std

    def forward(self, state: Tensor) -> Tensor:
        if not (torch.isfinite(self.scale).all() and torch.isfinite(self.offset).all()):
            raise RuntimeError(
                "state_noise needs the statistics of observation.state (pass dataset_stats to the policy, as "
                "lerobot-train does)."
            )
        squeeze = state.ndim == 2
        if squeeze:
            state = state.unsqueeze(1)
        mask = torch.rand(state.shape[0], device=state.device) < self.fraction
        if mask.any():
            x = (state[mask] - self.offset) / self.scale  # physical units, (M, T, D)
            pos = x[..., 0:3] + torch.randn_like(x[..., 0:3]) * self.pos_std
            d_rot = euler_xyz_to_matrix(torch.randn_like(x[..., 0:3]) * self.rot_std)
            rot = matrix_to_rotation_6d(rotation_6d_to_matrix(x[..., 3:9]) @ d_rot)
            noisy = torch.cat([pos, rot], dim=-1) * self.scale[:9] + self.offset[:9]
            state = state.clone()
            state[mask, :, :9] = noisy.to(state.dtype)
        return state.squeeze(1) if squeeze else state


# ================================================================================================ policy
class JuicerDiffusionModel(DiffusionModel):
    """Upstream `DiffusionModel` with JUICER's observation encoder.

    Only `__init__` (which upstream hard-wires to its own RGB encoder) and `_prepare_global_conditioning` are
    replaced; `compute_loss`, `conditional_sample` and `generate_actions` are upstream's.
    """

    def __init__(self, config: JuicerDiffusionConfig):
        super(DiffusionModel, self).__init__()  # nn.Module.__init__: upstream's would build its own encoders
        self.config = config
        self.obs_encoder = JuicerObservationEncoder(config)
        self.unet = DiffusionConditionalUnet1d(config, global_cond_dim=self.obs_encoder.output_dim)
        if config.compile_model:
            self.unet = torch.compile(self.unet, mode=config.compile_mode)
        # Training uses this scheduler's `add_noise`, which is the DDPM forward process for both "DDPM" and
        # "DDIM"; sampling uses its `step` (DDIM with 8 steps by default).
        self.noise_scheduler = _make_noise_scheduler(
            config.noise_scheduler_type,
            num_train_timesteps=config.num_train_timesteps,
            beta_start=config.beta_start,
            beta_end=config.beta_end,
            beta_schedule=config.beta_schedule,
            clip_sample=config.clip_sample,
            clip_sample_range=config.clip_sample_range,
            prediction_type=config.prediction_type,
        )
        self.num_inference_steps = (
            config.num_train_timesteps if config.num_inference_steps is None else config.num_inference_steps
        )

    def _prepare_global_conditioning(self, batch: dict[str, Tensor]) -> Tensor:
        return self.obs_encoder(batch)


class JuicerDiffusionPolicy(DiffusionPolicy):
    """JUICER's diffusion policy (`--policy.type=juicer_diffusion`); see `JuicerDiffusionConfig`."""

    config_class = JuicerDiffusionConfig
    name = "juicer_diffusion"

    def __init__(self, config: JuicerDiffusionConfig, dataset_stats: dict | None = None, **kwargs):
        require_package("diffusers", extra="diffusion")
        # PreTrainedPolicy.__init__, not DiffusionPolicy's: the latter hard-wires upstream's DiffusionModel.
        PreTrainedPolicy.__init__(self, config)
        config.validate_features()
        check_dataset_fits(config, kwargs.get("dataset_meta"))
        self.config = config
        self._queues = None
        self.diffusion = JuicerDiffusionModel(config)
        self.state_noise = StateNoise(config, dataset_stats) if config.state_noise else None
        self.reset()

    def reset(self):
        super().reset()
        if self.config.task_conditioning:
            self._queues[TASK_ID_KEY] = deque(maxlen=self.config.n_obs_steps)

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], noise: Tensor | None = None) -> Tensor:
        return super().predict_action_chunk(add_task_ids(batch, self.config), noise=noise)

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], noise: Tensor | None = None) -> Tensor:
        return super().select_action(add_task_ids(batch, self.config), noise=noise)

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, None]:
        batch = add_task_ids(batch, self.config)
        if self.training and self.state_noise is not None:
            batch = dict(batch)
            batch[OBS_STATE] = self.state_noise(batch[OBS_STATE])
        return super().forward(batch)


def count_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


__all__ = [
    "TASK_ID_KEY",
    "JuicerDiffusionModel",
    "JuicerDiffusionPolicy",
    "JuicerImageAugmentation",
    "JuicerObservationEncoder",
    "JuicerRgbEncoder",
    "StateNoise",
    "add_task_ids",
    "check_dataset_fits",
    "count_parameters",
    "euler_xyz_to_matrix",
    "matrix_to_rotation_6d",
    "random_crop_per_sample",
    "rotation_6d_to_matrix",
]
