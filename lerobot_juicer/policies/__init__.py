"""Policies: `juicer_diffusion` (JUICER's diffusion policy) and the `juicer_mlp` baselines.

Importing this package registers `--policy.type=juicer_diffusion` and `--policy.type=juicer_mlp` with LeRobot;
the models load on first use.
"""

from lerobot_juicer.policies._lazy import lazy_getattr

from . import juicer_diffusion, juicer_mlp  # noqa: F401  (registrations)
from .juicer_diffusion import JuicerDiffusionConfig
from .juicer_mlp import JuicerMLPConfig

__getattr__ = lazy_getattr(__name__, {
    "JuicerDiffusionPolicy": "juicer_diffusion.modeling_juicer_diffusion",
    "JuicerMLPPolicy": "juicer_mlp.modeling_juicer_mlp",
})

__all__ = ["JuicerDiffusionConfig", "JuicerDiffusionPolicy", "JuicerMLPConfig", "JuicerMLPPolicy"]
