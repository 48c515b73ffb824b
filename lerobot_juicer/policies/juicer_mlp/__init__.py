"""`juicer_mlp`: JUICER's residual-MLP baselines (MLP-C / MLP-NC)."""

from lerobot_juicer.policies._lazy import lazy_getattr

from .configuration_juicer_mlp import JuicerMLPConfig

__getattr__ = lazy_getattr(__name__, {
    "JuicerMLPPolicy": "modeling_juicer_mlp",
    "make_juicer_mlp_pre_post_processors": "processor_juicer_mlp",
})

__all__ = ["JuicerMLPConfig", "JuicerMLPPolicy", "make_juicer_mlp_pre_post_processors"]
