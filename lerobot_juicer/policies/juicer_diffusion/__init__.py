"""`juicer_diffusion`: JUICER's diffusion policy as an upstream `DiffusionPolicy` subclass."""

from .configuration_juicer_diffusion import JUICER_TASKS, JuicerDiffusionConfig, JuicerObservationConfig
from .modeling_juicer_diffusion import JuicerDiffusionPolicy, JuicerObservationEncoder, JuicerRgbEncoder
from .processor_juicer_diffusion import make_juicer_diffusion_pre_post_processors

__all__ = [
    "JUICER_TASKS",
    "JuicerDiffusionConfig",
    "JuicerDiffusionPolicy",
    "JuicerObservationConfig",
    "JuicerObservationEncoder",
    "JuicerRgbEncoder",
    "make_juicer_diffusion_pre_post_processors",
]
