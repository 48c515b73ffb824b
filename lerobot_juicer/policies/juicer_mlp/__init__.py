"""`juicer_mlp`: JUICER's residual-MLP baselines (MLP-C / MLP-NC)."""

from .configuration_juicer_mlp import JuicerMLPConfig
from .modeling_juicer_mlp import JuicerMLPPolicy
from .processor_juicer_mlp import make_juicer_mlp_pre_post_processors

__all__ = ["JuicerMLPConfig", "JuicerMLPPolicy", "make_juicer_mlp_pre_post_processors"]
