"""Pre/post-processors of `juicer_mlp`: LeRobot's default pipeline (as `juicer_diffusion`)."""

from typing import Any

import torch
from lerobot.processor import PolicyAction, PolicyProcessorPipeline, make_default_pre_post_processors

from .configuration_juicer_mlp import JuicerMLPConfig


def make_juicer_mlp_pre_post_processors(
    config: JuicerMLPConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    return make_default_pre_post_processors(config, dataset_stats)
