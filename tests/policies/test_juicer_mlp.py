"""`juicer_mlp`: MLP-C / MLP-NC shapes, parameter counts, shared encoder, queues, save/load."""

import pytest
import torch
from lerobot.configs import PreTrainedConfig

from lerobot_juicer.policies import JuicerMLPConfig, JuicerMLPPolicy
from lerobot_juicer.policies.juicer_diffusion.modeling_juicer_diffusion import JuicerObservationEncoder
from tests.policies._helpers import OUTPUTS, PAPER_INPUTS, STATE_ONLY_INPUTS, TINY_INPUTS, random_obs, tiny_mlp_config


def _params(module) -> int:
    return sum(p.numel() for p in module.parameters())


@pytest.mark.parametrize(
    "horizon, n_action_steps, head_params, total_params",
    [(32, 8, 11_103_552, 33_587_904), (1, 1, 10_785_802, 33_270_154)],  # MLP-C, MLP-NC (paper: ~10M / 32M)
)
def test_paper_mlp_parameter_counts(horizon, n_action_steps, head_params, total_params):
    cfg = JuicerMLPConfig(
        input_features=dict(PAPER_INPUTS),
        output_features=dict(OUTPUTS),
        pretrained_backbone_weights=None,
        device="cpu",
        horizon=horizon,
        n_action_steps=n_action_steps,
    )
    policy = JuicerMLPPolicy(cfg)
    assert isinstance(policy.obs_encoder, JuicerObservationEncoder)  # the diffusion policy's encoder module
    assert policy.obs_encoder.output_dim == 272
    assert _params(policy.mlp) == head_params
    assert _params(policy) == total_params
    assert len(policy.mlp.blocks) == 5 and policy.mlp.blocks[0].net[2].p == 0.1
    policy.eval()
    assert policy.predict_action_chunk(random_obs(1, PAPER_INPUTS)).shape == (1, n_action_steps, 10)


def test_mlp_defaults_and_registration():
    cfg = JuicerMLPConfig()
    assert (cfg.n_obs_steps, cfg.horizon, cfg.n_action_steps, cfg.drop_n_last_frames) == (1, 32, 8, 24)
    assert (cfg.mlp_width, cfg.mlp_num_blocks, cfg.mlp_dropout) == (1024, 5, 0.1)
    assert cfg.pretrained_backbone_weights == "ResNet18_Weights.IMAGENET1K_V1" and cfg.use_group_norm
    assert cfg.get_optimizer_preset().lr == 1e-4
    assert PreTrainedConfig.get_choice_class("juicer_mlp") is JuicerMLPConfig
    nc = JuicerMLPConfig(horizon=1, n_action_steps=1)
    assert nc.action_delta_indices == [0] and nc.drop_n_last_frames == 0


def test_mlp_loss_is_mse_on_normalised_actions():
    policy = JuicerMLPPolicy(tiny_mlp_config(mlp_dropout=0.0, image_augmentation=False, crop_is_random=False)).train()
    batch = random_obs(3, TINY_INPUTS, n_obs_steps=1)
    batch["action"] = torch.rand(3, 32, 10)
    loss, info = policy.forward(batch)
    policy.eval()
    with torch.no_grad():
        pred = policy._predict(policy._with_time_dim(policy._stack_images(batch)))
    torch.testing.assert_close(loss, torch.mean((pred - batch["action"]) ** 2), atol=1e-5, rtol=1e-5)
    per_sample, _ = policy.forward(batch, reduction="none")
    assert per_sample.shape == (3,)


def test_mlp_select_action_chunked_and_not_chunked():
    chunked = JuicerMLPPolicy(tiny_mlp_config()).eval()
    calls = []
    real = chunked._predict
    chunked._predict = lambda b: calls.append(1) or real(b)
    obs = random_obs(1, TINY_INPUTS)
    for _ in range(9):
        assert chunked.select_action(dict(obs)).shape == (1, 10)
    assert len(calls) == 2  # steps 0 and 8

    single = JuicerMLPPolicy(tiny_mlp_config(horizon=1, n_action_steps=1)).eval()
    calls2 = []
    real2 = single._predict
    single._predict = lambda b: calls2.append(1) or real2(b)
    for _ in range(3):
        single.select_action(dict(obs))
    assert len(calls2) == 3  # MLP-NC replans every step


def test_mlp_save_load_round_trip(tmp_path):
    policy = JuicerMLPPolicy(tiny_mlp_config(STATE_ONLY_INPUTS)).eval()
    policy.save_pretrained(tmp_path)
    loaded = JuicerMLPPolicy.from_pretrained(tmp_path).eval()
    obs = random_obs(2, STATE_ONLY_INPUTS)
    torch.testing.assert_close(policy.predict_action_chunk(obs), loaded.predict_action_chunk(obs))


def test_mlp_bad_values():
    with pytest.raises(ValueError, match="mlp_dropout"):
        tiny_mlp_config(mlp_dropout=1.0)
    with pytest.raises(ValueError, match="n_action_steps=4"):
        tiny_mlp_config(horizon=1, n_action_steps=4)
