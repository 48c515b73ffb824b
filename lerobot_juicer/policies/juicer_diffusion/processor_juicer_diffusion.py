"""Pre/post-processors of `juicer_diffusion`: LeRobot's default pipeline.

Rename -> AddBatch -> Device -> Normalize (state, environment state and action min-max to [-1, 1]; images pass
unchanged as [0, 1] floats, the encoder applies ImageNet statistics itself), and Unnormalize -> Device(cpu).
"""

from typing import Any

import torch
from lerobot.processor import PolicyAction, PolicyProcessorPipeline, make_default_pre_post_processors

from .configuration_juicer_diffusion import JuicerDiffusionConfig


def make_juicer_diffusion_pre_post_processors(
    config: JuicerDiffusionConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    return make_default_pre_post_processors(config, dataset_stats)
