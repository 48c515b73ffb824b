"""`juicer_diffusion`: JUICER's diffusion policy as an upstream `DiffusionPolicy` subclass."""

from lerobot_juicer.policies._lazy import lazy_getattr

from .configuration_juicer_diffusion import JUICER_TASKS, JuicerDiffusionConfig, JuicerObservationConfig

__getattr__ = lazy_getattr(__name__, {
    "JuicerDiffusionPolicy": "modeling_juicer_diffusion",
    "JuicerObservationEncoder": "modeling_juicer_diffusion",
    "JuicerRgbEncoder": "modeling_juicer_diffusion",
    "make_juicer_diffusion_pre_post_processors": "processor_juicer_diffusion",
})

__all__ = [
    "JUICER_TASKS",
    "JuicerDiffusionConfig",
    "JuicerDiffusionPolicy",
    "JuicerObservationConfig",
    "JuicerObservationEncoder",
    "JuicerRgbEncoder",
    "make_juicer_diffusion_pre_post_processors",
]
