"""Training on a tiny LeRobotDataset through LeRobot's own factory and processors; state noise."""

import math

import numpy as np
import pytest
import torch
from lerobot.datasets.factory import resolve_delta_timestamps
from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata
from lerobot.policies.factory import get_policy_class, make_policy, make_pre_post_processors

from lerobot_juicer.policies import JuicerDiffusionPolicy
from lerobot_juicer.policies.juicer_diffusion.modeling_juicer_diffusion import (
    StateNoise,
    rotation_6d_to_matrix,
)
from tests.policies._helpers import (
    STATE_ONLY_INPUTS,
    TINY_DIFFUSION,
    TINY_MLP,
    random_obs,
    tiny_diffusion_config,
)


LR = 3e-3


def _setup(root, repo_id, policy_type, **overrides):
    from lerobot.policies.factory import make_policy_config

    cfg = make_policy_config(policy_type, **overrides)
    meta = LeRobotDatasetMetadata(repo_id, root=root)
    ds = LeRobotDataset(repo_id, root=root, delta_timestamps=resolve_delta_timestamps(cfg, meta), video_backend="pyav")
    policy = make_policy(cfg, ds_meta=meta)
    pre, _ = make_pre_post_processors(cfg, dataset_stats=meta.stats)
    return ds, policy, pre


def _batches(ds, pre, n, batch_size, seed=0):
    loader = torch.utils.data.DataLoader(
        ds, batch_size=batch_size, shuffle=True, generator=torch.Generator().manual_seed(seed), num_workers=0
    )
    out = []
    for batch in loader:
        for key in ds.meta.camera_keys:
            if batch[key].dtype == torch.uint8:
                batch[key] = batch[key].float() / 255.0
        out.append(pre(batch))
        if len(out) == n:
            break
    return out


def _fixed_seed_loss(policy, batches):
    losses = []
    for i, batch in enumerate(batches):
        torch.manual_seed(1000 + i)
        with torch.no_grad():
            losses.append(policy.forward(batch)[0].item())
    return float(np.mean(losses))


@pytest.mark.parametrize(
    "policy_type, overrides, steps",
    [
        ("juicer_diffusion", {**TINY_DIFFUSION, "horizon": 16, "n_action_steps": 8}, 20),
        ("juicer_mlp", {**TINY_MLP, "horizon": 16, "n_action_steps": 8}, 10),
    ],
)
def test_a_few_training_steps_lower_the_loss(tiny_dataset_root, policy_type, overrides, steps):
    torch.manual_seed(0)  # deterministic initialisation, whatever ran before
    ds, policy, pre = _setup(tiny_dataset_root, "local/tiny_juicer", policy_type, **overrides)
    assert type(policy) is get_policy_class(policy_type)
    assert policy.config.env_state_feature is None  # ignored: image policy
    step_names = [type(s).__name__ for s in pre.steps]
    assert "RenameObservationsProcessorStep" in step_names and "DeviceProcessorStep" in step_names
    batches = _batches(ds, pre, 4, 8)
    b0 = batches[0]
    assert b0["observation.images.front"].shape[-3:] == (3, 64, 80)  # (B, 3, H, W) for a single frame
    assert b0["observation.state"].shape == (8, 1, 16) and b0["action"].shape == (8, 16, 10)
    assert b0["action"].abs().max() <= 1.0 + 1e-5  # min-max normalised
    policy.train()
    before = _fixed_seed_loss(policy, batches)
    opt = torch.optim.AdamW(policy.get_optim_params(), lr=LR, weight_decay=1e-6)
    for step in range(steps):
        loss, _ = policy.forward(batches[step % len(batches)])
        opt.zero_grad()
        loss.backward()
        opt.step()
    after = _fixed_seed_loss(policy, batches)
    print(f"{policy_type}: loss {before:.4f} -> {after:.4f}")
    assert after < 0.9 * before


def test_state_only_dataset_trains_in_process(state_only_dataset_root):
    ds, policy, pre = _setup(
        state_only_dataset_root, "local/tiny_juicer_state", "juicer_diffusion", **TINY_DIFFUSION, horizon=8,
        n_action_steps=4, drop_n_last_frames=0,
    )
    assert policy.config.image_features == {}
    assert policy.diffusion.obs_encoder.output_dim == 16 + 35  # the environment state is used
    batches = _batches(ds, pre, 2, 8)
    policy.train()
    opt = torch.optim.AdamW(policy.get_optim_params(), lr=1e-3)
    before = _fixed_seed_loss(policy, batches)
    for step in range(30):
        loss, _ = policy.forward(batches[step % 2])
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert _fixed_seed_loss(policy, batches) < before


# -------------------------------------------------------------------------------------------- state noise
def _stats(lo, hi, dim=16):
    return {"observation.state": {"min": np.full(dim, lo, np.float32), "max": np.full(dim, hi, np.float32)}}


def _normalised_states(n, noise_module):
    rot = torch.tensor([0.0, 0.0, 1.0, 0.0, 1.0, 0.0])  # a valid 6-D rotation (columns e3, e2... orthonormal)
    phys = torch.zeros(n, 1, 16)
    phys[..., 0:3] = torch.rand(n, 1, 3) * 0.2
    phys[..., 3:9] = rot
    phys[..., 9:] = torch.rand(n, 1, 7)
    return phys * noise_module.scale + noise_module.offset


def test_state_noise_is_in_physical_units():
    cfg = tiny_diffusion_config(state_noise=True, state_noise_fraction=1.0, state_noise_rot_std=0.0)
    noise = StateNoise(cfg, _stats(-1.0, 3.0))  # normalised = 0.5 * physical - 0.5
    torch.testing.assert_close(noise.scale, torch.full((16,), 0.5))
    x = _normalised_states(4000, noise)
    torch.manual_seed(0)
    y = noise(x)
    d_phys = (y - x) / noise.scale
    assert abs(d_phys[..., 0:3].std().item() - 0.01) < 0.001  # 1 cm, whatever the normalisation range
    torch.testing.assert_close(y[..., 3:], x[..., 3:], atol=1e-5, rtol=0)  # rotation noise off, rest untouched


def test_state_noise_rotation_and_fraction():
    cfg = tiny_diffusion_config(state_noise=True, state_noise_fraction=0.2, state_noise_pos_std=0.0)
    noise = StateNoise(cfg, _stats(-2.0, 2.0))
    x = _normalised_states(5000, noise)
    torch.manual_seed(1)
    y = noise(x)
    changed = (y - x).abs().amax(dim=(1, 2)) > 1e-6
    assert 0.17 < changed.float().mean().item() < 0.23
    r0 = rotation_6d_to_matrix(((x[changed] - noise.offset) / noise.scale)[..., 3:9])
    r1 = rotation_6d_to_matrix(((y[changed] - noise.offset) / noise.scale)[..., 3:9])
    rel = r0.transpose(-1, -2) @ r1
    angle = torch.arccos(((rel.diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2).clamp(-1, 1))
    # Three N(0, 0.1) Euler angles: the rotation angle is ~ 0.1 * chi(3), mean 0.16 rad.
    assert 0.12 < angle.mean().item() < 0.2
    torch.testing.assert_close(y[..., 9:], x[..., 9:])


def test_state_noise_only_in_training_and_saved_with_the_policy(tmp_path):
    cfg = tiny_diffusion_config(STATE_ONLY_INPUTS, horizon=8, n_action_steps=4, state_noise=True)
    with pytest.raises(RuntimeError, match="statistics"):
        p = JuicerDiffusionPolicy(cfg).train()
        b = random_obs(2, STATE_ONLY_INPUTS, n_obs_steps=1)
        b.update(action=torch.zeros(2, 8, 10), action_is_pad=torch.zeros(2, 8, dtype=torch.bool))
        p.forward(b)
    policy = JuicerDiffusionPolicy(cfg, dataset_stats=_stats(-1.0, 1.0))
    calls = []
    real = policy.state_noise.forward
    policy.state_noise.forward = lambda s: calls.append(1) or real(s)
    b = random_obs(2, STATE_ONLY_INPUTS, n_obs_steps=1)
    b.update(action=torch.zeros(2, 8, 10), action_is_pad=torch.zeros(2, 8, dtype=torch.bool))
    policy.train().forward(b)
    policy.eval().forward(b)
    policy.eval().select_action({k: v[:, 0] for k, v in random_obs(1, STATE_ONLY_INPUTS, 1).items()})
    assert len(calls) == 1
    policy.save_pretrained(tmp_path)
    loaded = JuicerDiffusionPolicy.from_pretrained(tmp_path)  # no dataset_stats: buffers come from the file
    torch.testing.assert_close(loaded.state_noise.scale, torch.ones(16))
    assert math.isfinite(loaded.state_noise.offset.sum().item())


def test_rotation_helpers_match_the_package_convention():
    """The torch 6-D helpers of the state noise follow lerobot_juicer.geometry (first two columns)."""
    geometry = pytest.importorskip("lerobot_juicer.geometry")
    from lerobot_juicer.policies.juicer_diffusion.modeling_juicer_diffusion import (
        euler_xyz_to_matrix,
        matrix_to_rotation_6d,
    )

    rot = euler_xyz_to_matrix(torch.randn(20, 3, dtype=torch.float64))
    d6 = matrix_to_rotation_6d(rot)
    np.testing.assert_allclose(geometry.mat_to_rot6d(rot.numpy()), d6.numpy(), atol=1e-12)
    noisy = d6 + 0.05 * torch.randn_like(d6)
    np.testing.assert_allclose(geometry.rot6d_to_mat(noisy.numpy()), rotation_6d_to_matrix(noisy).numpy(), atol=1e-9)


def test_task_string_reaches_the_policy_through_the_processors(tiny_dataset_root):
    ds, policy, pre = _setup(
        tiny_dataset_root, "local/tiny_juicer", "juicer_mlp", **TINY_MLP, horizon=16, task_conditioning=True
    )
    batch = _batches(ds, pre, 1, 4)[0]
    assert batch["task"] == ["one_leg"] * 4
    loss, _ = policy.train().forward(batch)
    assert torch.isfinite(loss)
