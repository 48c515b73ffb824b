"""Configuration of `juicer_mlp`: JUICER's residual-MLP baselines (MLP-C chunked by default, MLP-NC by flag).

Same cameras, encoders, augmentation, observation options and field names as `juicer_diffusion`
(`JuicerObservationConfig`); only the action head differs.
"""

from dataclasses import dataclass, field

from lerobot.configs import NormalizationMode, PreTrainedConfig

from ..juicer_diffusion.configuration_juicer_diffusion import JuicerObservationConfig, _default_normalization


@PreTrainedConfig.register_subclass("juicer_mlp")
@dataclass
class JuicerMLPConfig(JuicerObservationConfig, PreTrainedConfig):
    """Residual MLP policy (`--policy.type=juicer_mlp`).

    Linear(obs -> mlp_width), `mlp_num_blocks` residual blocks x = relu(x + Linear(Dropout(relu(Linear(x))))),
    Linear(mlp_width -> action_dim * horizon); trained with MSE on normalised actions.

        n_obs_steps / horizon / n_action_steps: T_o / T_p / T_a. Defaults 1 / 32 / 8 (MLP-C). MLP-NC (no
            chunking): --policy.horizon=1 --policy.n_action_steps=1.
        mlp_width (1024), mlp_num_blocks (5), mlp_dropout (0.1): as the paper.
        drop_n_last_frames: null computes horizon - n_action_steps - n_obs_steps + 1.
        do_mask_loss_for_padding: exclude copy-padded actions past an episode's end from the loss (JUICER: no).
    The other options are those of `JuicerObservationConfig` (see `juicer_diffusion`).
    """

    n_obs_steps: int = 1
    horizon: int = 32
    n_action_steps: int = 8
    drop_n_last_frames: int | None = None

    normalization_mapping: dict[str, NormalizationMode] = field(default_factory=_default_normalization)

    mlp_width: int = 1024
    mlp_num_blocks: int = 5
    mlp_dropout: float = 0.1
    do_mask_loss_for_padding: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()  # PreTrainedConfig: device / AMP
        self._validate_juicer_options()
        if self.mlp_width < 1:
            raise ValueError(f"`mlp_width` must be >= 1. Got {self.mlp_width}.")
        if self.mlp_num_blocks < 0:
            raise ValueError(f"`mlp_num_blocks` must be >= 0. Got {self.mlp_num_blocks}.")
        if not (0.0 <= self.mlp_dropout < 1.0):
            raise ValueError(f"`mlp_dropout` must be in [0, 1). Got {self.mlp_dropout}.")
