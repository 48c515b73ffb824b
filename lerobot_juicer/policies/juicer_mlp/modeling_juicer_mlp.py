"""`juicer_mlp`: JUICER's residual-MLP baselines on the same observation encoder as `juicer_diffusion`."""

from collections import deque

import torch
import torch.nn.functional as F  # noqa: N812
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.policies.utils import populate_queues
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_IMAGES, OBS_STATE
from torch import Tensor, nn

from ..juicer_diffusion.modeling_juicer_diffusion import (
    TASK_ID_KEY,
    JuicerObservationEncoder,
    StateNoise,
    add_task_ids,
    check_dataset_fits,
)
from .configuration_juicer_mlp import JuicerMLPConfig


class ResidualBlock(nn.Module):
    """x -> relu(x + Linear(Dropout(relu(Linear(x)))))."""

    def __init__(self, width: int, dropout: float):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(width, width), nn.ReLU(), nn.Dropout(dropout), nn.Linear(width, width))

    def forward(self, x: Tensor) -> Tensor:
        return F.relu(x + self.net(x))


class ResidualMLP(nn.Module):
    """Linear(in -> width), `num_blocks` residual blocks, Linear(width -> out)."""

    def __init__(self, in_dim: int, width: int, num_blocks: int, dropout: float, out_dim: int):
        super().__init__()
        self.inp = nn.Linear(in_dim, width)
        self.blocks = nn.Sequential(*[ResidualBlock(width, dropout) for _ in range(num_blocks)])
        self.out = nn.Linear(width, out_dim)

    def forward(self, x: Tensor) -> Tensor:
        return self.out(self.blocks(self.inp(x)))


class JuicerMLPPolicy(PreTrainedPolicy):
    """Residual MLP predicting a chunk of `horizon` normalised actions; executes `n_action_steps` of them."""

    config_class = JuicerMLPConfig
    name = "juicer_mlp"

    def __init__(self, config: JuicerMLPConfig, dataset_stats: dict | None = None, **kwargs):
        super().__init__(config)
        config.validate_features()
        check_dataset_fits(config, kwargs.get("dataset_meta"))
        self.config = config
        self.obs_encoder = JuicerObservationEncoder(config)
        self.action_dim = config.action_feature.shape[0]
        self.mlp = ResidualMLP(
            self.obs_encoder.output_dim,
            config.mlp_width,
            config.mlp_num_blocks,
            config.mlp_dropout,
            self.action_dim * config.horizon,
        )
        self.state_noise = StateNoise(config, dataset_stats) if config.state_noise else None
        self._queues: dict[str, deque] = {}
        self.reset()

    def get_optim_params(self) -> dict:
        return self.parameters()

    def reset(self):
        """Clear the observation and action queues (called by lerobot-eval at every episode start)."""
        n_obs = self.config.n_obs_steps
        self._queues = {OBS_STATE: deque(maxlen=n_obs), ACTION: deque(maxlen=self.config.n_action_steps)}
        if self.config.image_features:
            self._queues[OBS_IMAGES] = deque(maxlen=n_obs)
        if self.config.env_state_feature:
            self._queues[OBS_ENV_STATE] = deque(maxlen=n_obs)
        if self.config.task_conditioning:
            self._queues[TASK_ID_KEY] = deque(maxlen=n_obs)

    def _stack_images(self, batch: dict[str, Tensor]) -> dict[str, Tensor]:
        batch = add_task_ids(dict(batch), self.config)
        if self.config.image_features:
            batch[OBS_IMAGES] = torch.stack([batch[key] for key in self.config.image_features], dim=-4)
        return batch

    def _with_time_dim(self, batch: dict[str, Tensor]) -> dict[str, Tensor]:
        """Add the n_obs_steps dimension to single-step inputs: state (B, D) and images (B, N, C, H, W)."""
        batch = dict(batch)
        if batch[OBS_STATE].ndim == 2:
            batch[OBS_STATE] = batch[OBS_STATE].unsqueeze(1)
        if OBS_IMAGES in batch and batch[OBS_IMAGES].ndim == 5:
            batch[OBS_IMAGES] = batch[OBS_IMAGES].unsqueeze(1)
        if OBS_ENV_STATE in batch and batch[OBS_ENV_STATE].ndim == 2:
            batch[OBS_ENV_STATE] = batch[OBS_ENV_STATE].unsqueeze(1)
        return batch

    def _predict(self, batch: dict[str, Tensor]) -> Tensor:
        cond = self.obs_encoder(batch)
        return self.mlp(cond).view(cond.shape[0], self.config.horizon, self.action_dim)

    def forward(self, batch: dict[str, Tensor], reduction: str = "mean") -> tuple[Tensor, dict]:
        """MSE between the predicted and the dataset's normalised action chunk."""
        batch = self._with_time_dim(self._stack_images(batch))
        if self.training and self.state_noise is not None:
            batch[OBS_STATE] = self.state_noise(batch[OBS_STATE])
        pred = self._predict(batch)
        target = batch[ACTION]
        if target.ndim == 2:
            target = target.unsqueeze(1)
        if target.shape[1] != self.config.horizon:
            raise ValueError(
                f"The batch has {target.shape[1]} actions per sample but horizon={self.config.horizon}."
            )
        loss = F.mse_loss(pred, target, reduction="none")
        if self.config.do_mask_loss_for_padding and "action_is_pad" in batch:
            valid = (~batch["action_is_pad"]).unsqueeze(-1).to(loss.dtype)
            per_sample = (loss * valid).sum(dim=(1, 2)) / (valid.sum(dim=(1, 2)) * loss.shape[-1]).clamp_min(1)
        else:
            per_sample = loss.mean(dim=(1, 2))
        if reduction == "none":
            return per_sample, {}
        mean = per_sample.mean()
        return mean, {"mse": mean.item()}

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor]) -> Tensor:
        """(B, n_action_steps, action_dim) normalised actions, from the queues or from `batch` directly."""
        if any(len(q) > 0 for q in self._queues.values()):
            batch = {k: torch.stack(list(self._queues[k]), dim=1) for k in batch if k in self._queues}
        else:
            batch = self._with_time_dim(self._stack_images(batch))
        pred = self._predict(batch)
        start = self.config.n_obs_steps - 1
        return pred[:, start : start + self.config.n_action_steps]

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor]) -> Tensor:
        """The next action (B, action_dim); replans a chunk when the `n_action_steps` queue is empty."""
        batch = dict(batch)
        batch.pop(ACTION, None)
        batch = self._stack_images(batch)
        self._queues = populate_queues(self._queues, batch)
        if len(self._queues[ACTION]) == 0:
            actions = self.predict_action_chunk(batch)
            self._queues[ACTION].extend(actions.transpose(0, 1))
        return self._queues[ACTION].popleft()
