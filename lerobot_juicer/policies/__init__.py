"""Policies: `juicer_diffusion` (JUICER's diffusion policy) and the `juicer_mlp` baselines.

Importing this package registers `--policy.type=juicer_diffusion` and `--policy.type=juicer_mlp` with LeRobot.
"""

from . import juicer_diffusion, juicer_mlp  # noqa: F401  (registrations)
from .juicer_diffusion import JuicerDiffusionConfig, JuicerDiffusionPolicy
from .juicer_mlp import JuicerMLPConfig, JuicerMLPPolicy

__all__ = ["JuicerDiffusionConfig", "JuicerDiffusionPolicy", "JuicerMLPConfig", "JuicerMLPPolicy"]
