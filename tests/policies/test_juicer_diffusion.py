"""`juicer_diffusion`: paper configuration, parameter count, save/load, queues, training, options, errors."""

import json

import pytest
import torch
from tests.policies._helpers import (
    OUTPUTS,
    PAPER_INPUTS,
    STATE_ONLY_INPUTS,
    TINY_INPUTS,
    random_obs,
    tiny_diffusion_config,
)
from lerobot.configs import NormalizationMode, PreTrainedConfig
from lerobot.policies.diffusion.modeling_diffusion import DiffusionModel, DiffusionPolicy, DiffusionRgbEncoder

from lerobot_juicer.policies import JuicerDiffusionConfig, JuicerDiffusionPolicy
from lerobot_juicer.policies.juicer_diffusion.modeling_juicer_diffusion import TASK_ID_KEY, JuicerRgbEncoder

PAPER_PARAMS = 91_607_946  # U-Net 69,123,594 + 2 x (ResNet-18 trunk 11,176,512 + Linear 512->128 65,664)
PAPER_UNET_PARAMS = 69_123_594


def _params(module) -> int:
    return sum(p.numel() for p in module.parameters())


@pytest.fixture(scope="module")
def paper_policy():
    cfg = JuicerDiffusionConfig(
        input_features=dict(PAPER_INPUTS), output_features=dict(OUTPUTS), pretrained_backbone_weights=None, device="cpu"
    )
    return JuicerDiffusionPolicy(cfg)


def test_paper_configuration_defaults():
    cfg = JuicerDiffusionConfig()
    assert (cfg.n_obs_steps, cfg.horizon, cfg.n_action_steps) == (1, 32, 8)
    assert cfg.observation_delta_indices == [0]
    assert cfg.action_delta_indices == list(range(32))  # a_t .. a_{t+31}
    assert cfg.drop_n_last_frames == 24
    assert tuple(cfg.down_dims) == (256, 512, 1024) and cfg.kernel_size == 5 and cfg.use_film_scale_modulation
    assert cfg.diffusion_step_embed_dim == 256 and cfg.n_groups == 8
    assert cfg.num_train_timesteps == 100 and cfg.beta_schedule == "squaredcos_cap_v2"
    assert cfg.prediction_type == "epsilon" and cfg.clip_sample
    assert cfg.noise_scheduler_type == "DDIM" and cfg.num_inference_steps == 8
    assert cfg.vision_backbone == "resnet18" and cfg.pretrained_backbone_weights == "ResNet18_Weights.IMAGENET1K_V1"
    assert cfg.use_group_norm and cfg.image_pooling == "avg" and cfg.image_projection_dim == 128
    assert cfg.crop_shape == (224, 224) and cfg.crop_region_shape == (240, 280)
    assert cfg.crop_camera_keys == ("observation.images.front",)
    assert cfg.color_jitter_strengths == (0.3, 0.3, 0.3, 0.3)
    assert cfg.blur_kernel_size == 5 and cfg.blur_sigma == (0.01, 2.0)
    assert cfg.normalization_mapping["STATE"] == NormalizationMode.MIN_MAX
    assert cfg.normalization_mapping["ACTION"] == NormalizationMode.MIN_MAX
    assert not cfg.use_environment_state and not cfg.task_conditioning and not cfg.state_noise
    opt, sched = cfg.get_optimizer_preset(), cfg.get_scheduler_preset()
    assert type(opt).__name__ == "AdamWConfig" and opt.lr == 1e-4 and opt.weight_decay == 1e-6
    assert opt.grad_clip_norm == 0.0  # JUICER: no clipping
    assert sched.name == "cosine" and sched.num_warmup_steps == 500
    assert isinstance(cfg, PreTrainedConfig.get_choice_class("diffusion"))  # a DiffusionConfig subclass
    assert PreTrainedConfig.get_choice_class("juicer_diffusion") is JuicerDiffusionConfig


def test_paper_parameter_count_and_shapes(paper_policy):
    policy = paper_policy
    assert isinstance(policy, DiffusionPolicy) and isinstance(policy.diffusion, DiffusionModel)
    total = _params(policy)
    print(f"juicer_diffusion parameters at the paper configuration: {total:,}")
    assert total == PAPER_PARAMS
    assert _params(policy.diffusion.unet) == PAPER_UNET_PARAMS
    enc = policy.diffusion.obs_encoder
    assert enc.output_dim == 16 + 2 * 128 == 272  # observation.environment_state is ignored by default
    assert len(enc.rgb_encoder) == 2 and enc.rgb_encoder[0] is not enc.rgb_encoder[1]
    assert enc.camera_crop == [True, False]  # front cropped, wrist resized
    for rgb in enc.rgb_encoder:
        assert isinstance(rgb, DiffusionRgbEncoder)
        assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in rgb.modules())
        assert sum(isinstance(m, torch.nn.GroupNorm) for m in rgb.modules()) == 20
        assert isinstance(rgb.pool, torch.nn.AdaptiveAvgPool2d)
        assert (rgb.out.in_features, rgb.out.out_features) == (512, 128)

    policy.eval()
    obs = random_obs(1, PAPER_INPUTS)
    chunk = policy.predict_action_chunk({k: v.unsqueeze(1) if k.endswith("state") else v for k, v in obs.items()})
    assert chunk.shape == (1, 8, 10)
    assert chunk.abs().max() <= 1.0 + 1e-5  # clip_sample
    # Encoder input is 224x224 for both views.
    x = torch.rand(2, 3, 240, 320)
    assert enc.rgb_encoder[0].preprocess(x).shape == (2, 3, 224, 224)
    assert enc.rgb_encoder[1].preprocess(x).shape == (2, 3, 224, 224)


def test_imagenet_weights_are_loaded_before_groupnorm_replaces_batchnorm(monkeypatch):
    """Upstream refuses use_group_norm with pretrained weights; JUICER loads them, then swaps BN for GN."""
    import torchvision

    real = torchvision.models.resnet18
    requested = []

    def fake_resnet18(weights=None, **kw):  # no network: mark the "pretrained" conv weights instead
        requested.append(weights)
        model = real(weights=None, **kw)
        with torch.no_grad():
            model.conv1.weight.fill_(0.125)
        return model

    monkeypatch.setattr(torchvision.models, "resnet18", fake_resnet18)
    cfg = tiny_diffusion_config(pretrained_backbone_weights="ResNet18_Weights.IMAGENET1K_V1")
    enc = JuicerRgbEncoder(cfg, crop=True)
    assert requested == ["ResNet18_Weights.IMAGENET1K_V1"]
    assert torch.all(enc.backbone[0].weight == 0.125)  # the loaded weights survived
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in enc.modules())
    gn = [m for m in enc.modules() if isinstance(m, torch.nn.GroupNorm)]
    assert gn and all(m.num_groups == m.num_channels // 16 for m in gn)


def test_save_load_round_trip_same_outputs(tmp_path):
    cfg = tiny_diffusion_config(task_conditioning=True)
    policy = JuicerDiffusionPolicy(cfg).eval()
    policy.save_pretrained(tmp_path)
    saved = json.loads((tmp_path / "config.json").read_text())
    assert saved["type"] == "juicer_diffusion"
    loaded = JuicerDiffusionPolicy.from_pretrained(tmp_path).eval()
    assert isinstance(loaded, JuicerDiffusionPolicy) and loaded.config.task_conditioning
    assert loaded.config.crop_shape == cfg.crop_shape

    obs = random_obs(2, TINY_INPUTS, n_obs_steps=1)
    obs["task"] = ["one_leg", "lamp"]
    noise = torch.randn(2, cfg.horizon, 10, generator=torch.Generator().manual_seed(3))
    a = policy.predict_action_chunk(dict(obs), noise=noise.clone())
    b = loaded.predict_action_chunk(dict(obs), noise=noise.clone())
    torch.testing.assert_close(a, b)
    # Same seed without explicit noise, through select_action.
    policy.reset(), loaded.reset()
    single = {k: v[:, 0] if v.ndim >= 3 else v for k, v in obs.items() if k != "task"}
    single["task"] = ["one_leg", "lamp"]
    torch.manual_seed(7)
    a1 = policy.select_action(dict(single))
    torch.manual_seed(7)
    b1 = loaded.select_action(dict(single))
    torch.testing.assert_close(a1, b1)


def test_select_action_queues_eight_actions_then_replans():
    cfg = tiny_diffusion_config()
    policy = JuicerDiffusionPolicy(cfg).eval()
    calls = []
    real = policy.diffusion.generate_actions

    def spy(batch, noise=None):
        out = real(batch, noise=noise)
        calls.append(out.clone())
        return out

    policy.diffusion.generate_actions = spy
    obs = random_obs(1, TINY_INPUTS)
    actions = [policy.select_action(dict(obs)) for _ in range(17)]
    assert len(calls) == 3  # steps 0, 8 and 16 plan a chunk
    assert calls[0].shape == (1, 8, 10)
    for i in range(8):
        torch.testing.assert_close(actions[i], calls[0][:, i])
        torch.testing.assert_close(actions[8 + i], calls[1][:, i])
    assert len(policy._queues["action"]) == 7
    policy.reset()
    assert len(policy._queues["action"]) == 0


def test_environment_state_is_ignored_unless_asked():
    assert JuicerDiffusionPolicy(tiny_diffusion_config()).diffusion.obs_encoder.output_dim == 16 + 2 * 16
    with_env = JuicerDiffusionPolicy(tiny_diffusion_config(use_environment_state=True))
    assert with_env.diffusion.obs_encoder.output_dim == 16 + 2 * 16 + 35
    state_only = JuicerDiffusionPolicy(tiny_diffusion_config(STATE_ONLY_INPUTS))
    assert state_only.diffusion.obs_encoder.output_dim == 16 + 35
    assert not hasattr(state_only.diffusion.obs_encoder, "rgb_encoder")


def test_state_only_policy_trains_in_process():
    cfg = tiny_diffusion_config(STATE_ONLY_INPUTS, horizon=8, n_action_steps=4)
    policy = JuicerDiffusionPolicy(cfg).train()
    batch = random_obs(4, STATE_ONLY_INPUTS, n_obs_steps=1)
    batch["action"] = torch.rand(4, 8, 10) * 2 - 1
    batch["action_is_pad"] = torch.zeros(4, 8, dtype=torch.bool)
    loss, _ = policy.forward(batch)
    loss.backward()
    assert torch.isfinite(loss)
    policy.eval()
    assert policy.select_action({k: v[:, 0] for k, v in random_obs(1, STATE_ONLY_INPUTS, 1).items()}).shape == (1, 10)


def test_ddpm_training_equals_ddim_scheduler_forward_process():
    """Training uses the scheduler's add_noise: identical for DDPM and DDIM with JUICER's arguments."""
    from diffusers import DDIMScheduler, DDPMScheduler

    kw = dict(num_train_timesteps=100, beta_schedule="squaredcos_cap_v2", clip_sample=True, prediction_type="epsilon")
    x, n = torch.randn(5, 32, 10), torch.randn(5, 32, 10)
    t = torch.tensor([0, 1, 42, 77, 99])
    torch.testing.assert_close(DDPMScheduler(**kw).add_noise(x, n, t), DDIMScheduler(**kw).add_noise(x, n, t))
    policy = JuicerDiffusionPolicy(tiny_diffusion_config())
    sched = policy.diffusion.noise_scheduler
    assert type(sched).__name__ == "DDIMScheduler" and sched.config.num_train_timesteps == 100
    assert policy.diffusion.num_inference_steps == 8


def test_task_conditioning():
    from lerobot_juicer.policies.juicer_diffusion.configuration_juicer_diffusion import match_task

    tasks = ("one_leg", "lamp", "round_table", "square_table")
    assert match_task("one_leg", tasks) == 0
    assert match_task("Square Table", tasks) == 3
    assert match_task("assemble the round_table", tasks) == 2
    assert match_task("push the square tabletop", tasks, {"push the square tabletop": "one_leg"}) == 0
    with pytest.raises(ValueError, match="cabinet"):
        match_task("cabinet", tasks)
    with pytest.raises(ValueError, match="tabletop"):  # "square tabletop" is not the square_table task
        match_task("push the square tabletop", tasks)
    try:  # the env's task sentence (what lerobot-eval passes as the task) maps to its task
        from lerobot_juicer.envs.furniture import make_task

        assert match_task(make_task("one_leg").task_description, tasks) == 0
    except ImportError:
        pass
    with pytest.raises(ValueError, match="cabinet"):
        tiny_diffusion_config(task_conditioning=True, task_aliases={"x": "cabinet"})
    from types import SimpleNamespace

    import pandas as pd

    meta = SimpleNamespace(tasks=pd.DataFrame({"task_index": [0]}, index=["build a cabinet"]), episodes=None)
    with pytest.raises(ValueError, match="build a cabinet"):
        JuicerDiffusionPolicy(tiny_diffusion_config(task_conditioning=True), dataset_meta=meta)
    policy = JuicerDiffusionPolicy(tiny_diffusion_config(task_conditioning=True)).train()
    assert policy.diffusion.obs_encoder.output_dim == 16 + 2 * 16 + 128
    batch = random_obs(2, TINY_INPUTS, n_obs_steps=1)
    batch.update(action=torch.zeros(2, 32, 10), action_is_pad=torch.zeros(2, 32, dtype=torch.bool))
    batch["task"] = ["lamp", "one_leg"]
    loss, _ = policy.forward(batch)
    assert torch.isfinite(loss)
    with pytest.raises(ValueError, match="task string"):
        policy.forward({k: v for k, v in batch.items() if k != "task"})
    policy.eval()
    obs = random_obs(1, TINY_INPUTS)
    obs["task"] = ["square_table"]
    assert policy.select_action(obs).shape == (1, 10)
    assert policy._queues[TASK_ID_KEY][-1].tolist() == [3]


@pytest.mark.parametrize(
    "overrides, match",
    [
        ({"horizon": 30}, "horizon"),
        ({"n_action_steps": 40}, "n_action_steps=40"),
        ({"image_pooling": "max"}, "'max'"),
        ({"color_jitter": (0.3, 0.3, 0.3, 0.7)}, "0.7"),
        ({"blur_kernel_size": 4}, "blur_kernel_size"),
        ({"blur_sigma": (2.0, 1.0)}, r"\(2.0, 1.0\)"),
        ({"crop_region_shape": (40, 40)}, r"\(40, 40\)"),
        ({"resize_shape": (96, 96)}, "resize_shape"),
        ({"num_inference_steps": 500}, "500"),
        ({"noise_scheduler_type": "Euler"}, "Euler"),
        ({"state_noise_fraction": 1.5}, "1.5"),
        ({"down_dims": (30, 60, 120)}, "n_groups"),
        ({"vision_backbone": "vit_b_16"}, "vit_b_16"),
    ],
)
def test_bad_config_values_raise_clear_errors(overrides, match):
    with pytest.raises(ValueError, match=match):
        tiny_diffusion_config(**overrides)


@pytest.mark.parametrize(
    "overrides, inputs, match",
    [
        ({"crop_cameras": ("top",)}, None, "observation.images.top"),
        ({"crop_shape": (100, 100), "crop_region_shape": None}, None, r"\(100, 100\)"),
        ({}, {k: v for k, v in STATE_ONLY_INPUTS.items() if k != "observation.environment_state"}, "at least one camera"),
        ({}, {k: v for k, v in TINY_INPUTS.items() if k != "observation.state"}, "observation.state"),
    ],
)
def test_bad_features_raise_clear_errors(overrides, inputs, match):
    cfg = tiny_diffusion_config(inputs, **overrides)
    with pytest.raises(ValueError, match=match):
        JuicerDiffusionPolicy(cfg)


def test_drop_n_last_frames_that_empties_the_dataset_is_a_clear_error():
    from types import SimpleNamespace

    meta = SimpleNamespace(episodes={"length": [12, 10]})
    with pytest.raises(ValueError, match="drop_n_last_frames=24"):
        JuicerDiffusionPolicy(tiny_diffusion_config(), dataset_meta=meta)
    JuicerDiffusionPolicy(tiny_diffusion_config(drop_n_last_frames=0), dataset_meta=meta)  # fine
