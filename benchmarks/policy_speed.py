#!/usr/bin/env python
"""Inference and training speed of `juicer_diffusion` against upstream LeRobot `diffusion`, on the CPU.

Both policies get the same inputs: two 240x320 cameras (`front`, `wrist`), a 16-D state, 10-D actions, random
weights (no ImageNet download). `juicer_diffusion` runs at the paper configuration (T_o 1, T_p 32, T_a 8,
U-Net [256, 512, 1024], DDIM 8 steps, 224x224 encoder inputs); upstream `diffusion` at its own defaults
(T_o 2, horizon 64, 32 executed actions, U-Net [512, 1024, 2048], 100 denoising steps, full-size images,
spatial softmax).

Measured:
- `*_chunk_ms` (median; `_min`, `_all`): one `predict_action_chunk` at batch 1, i.e. what `select_action` costs when it replans (image
  encoders + all denoising steps; the pre/post-processors are not included, they take microseconds);
- `*_encoder_ms` / `*_unet_step_ms`: where that time goes (observation encoding once, one U-Net evaluation per
  denoising step);
- `*_train_step_ms`: forward + backward + optimiser step at batch 8 (training mode, with JUICER's augmentation).

Prints one JSON object. The default run is short (juicer: 1 warm-up + 3 timed chunks; upstream: 1 chunk; 1 warm-up
+ 1 timed training step each); `--repeats`, `--upstream-repeats` and `--train-steps` give more. Threads: torch's
default unless `--threads` is given. On a shared 2-core machine other processes inflate the figures a lot (with
2 OpenMP threads and the other core busy, threads wait at barriers), so the JSON records the load average.

    python benchmarks/policy_speed.py [--repeats 5] [--train-steps 5] [--threads N] [--skip-upstream]
"""

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from lerobot.configs.types import FeatureType, PolicyFeature  # noqa: E402
from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig  # noqa: E402
from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy  # noqa: E402

from lerobot_juicer.policies import JuicerDiffusionConfig, JuicerDiffusionPolicy  # noqa: E402

H, W, STATE_DIM, ACTION_DIM = 240, 320, 16, 10
CAMERAS = ("observation.images.front", "observation.images.wrist")


def _features():
    inputs = {cam: PolicyFeature(FeatureType.VISUAL, (3, H, W)) for cam in CAMERAS}
    inputs["observation.state"] = PolicyFeature(FeatureType.STATE, (STATE_DIM,))
    return inputs, {"action": PolicyFeature(FeatureType.ACTION, (ACTION_DIM,))}


def _obs(batch: int, n_obs: int, gen: torch.Generator) -> dict:
    obs = {cam: torch.rand(batch, n_obs, 3, H, W, generator=gen) for cam in CAMERAS}
    obs["observation.state"] = torch.randn(batch, n_obs, STATE_DIM, generator=gen)
    return obs


def _timeit(fn, repeats: int, warmup: int = 1) -> list[float]:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1000.0)
    return times


def _stacked(policy, obs: dict) -> dict:
    batch = dict(obs)
    batch["observation.images"] = torch.stack([batch[c] for c in CAMERAS], dim=-4)
    return batch


def bench(policy, n_obs: int, repeats: int, train_steps: int, train_batch: int, gen, chunk_warmup: int = 1) -> dict:
    cfg = policy.config
    model = policy.diffusion
    policy.eval()
    obs = _obs(1, n_obs, gen)
    chunk_ms = _timeit(lambda: policy.predict_action_chunk(dict(obs)), repeats, warmup=chunk_warmup)
    with torch.no_grad():
        batch = _stacked(policy, obs)
        enc_ms = _timeit(lambda: model._prepare_global_conditioning(batch), repeats)
        cond = model._prepare_global_conditioning(batch)
        x = torch.randn(1, cfg.horizon, ACTION_DIM, generator=gen)
        t = torch.full((1,), 10, dtype=torch.long)
        unet_ms = _timeit(lambda: model.unet(x, t, global_cond=cond), max(repeats, 3))
    steps = model.num_inference_steps

    policy.train()
    opt = torch.optim.AdamW(policy.get_optim_params(), lr=1e-4, weight_decay=1e-6)
    tb = _obs(train_batch, n_obs, gen)
    tb["action"] = torch.rand(train_batch, cfg.horizon, ACTION_DIM, generator=gen) * 2 - 1
    tb["action_is_pad"] = torch.zeros(train_batch, cfg.horizon, dtype=torch.bool)

    def train_step():
        loss, _ = policy.forward(dict(tb))
        opt.zero_grad()
        loss.backward()
        opt.step()

    train_ms = _timeit(train_step, train_steps)
    med = statistics.median
    return {
        "chunk_ms": round(med(chunk_ms), 1),
        "chunk_ms_min": round(min(chunk_ms), 1),
        "chunk_ms_all": [round(v, 1) for v in chunk_ms],
        "actions_per_chunk": cfg.n_action_steps,
        "ms_per_executed_action": round(med(chunk_ms) / cfg.n_action_steps, 1),
        "denoising_steps": steps,
        "encoder_ms": round(med(enc_ms), 1),
        "encoder_ms_min": round(min(enc_ms), 1),
        "unet_step_ms": round(med(unet_ms), 1),
        "unet_step_ms_min": round(min(unet_ms), 1),
        "unet_total_ms": round(med(unet_ms) * steps, 1),
        "train_step_ms": round(med(train_ms), 1),
        "train_batch": train_batch,
        "params": sum(p.numel() for p in policy.parameters()),
        "unet_params": sum(p.numel() for p in model.unet.parameters()),
    }


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3, help="timed juicer chunks (after one warm-up)")
    ap.add_argument("--upstream-repeats", type=int, default=1, help="timed upstream chunks (each takes seconds)")
    ap.add_argument("--train-steps", type=int, default=1, help="timed training steps per policy (after one warm-up)")
    ap.add_argument("--train-batch", type=int, default=8)
    ap.add_argument("--threads", type=int, default=None, help="torch.set_num_threads (default: torch's default)")
    ap.add_argument("--skip-upstream", action="store_true", help="only time juicer_diffusion")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    if min(args.repeats, args.upstream_repeats, args.train_steps, args.train_batch) < 1:
        ap.error("--repeats, --upstream-repeats, --train-steps and --train-batch must be >= 1")
    if args.threads is not None:
        if args.threads < 1:
            ap.error(f"--threads must be >= 1, got {args.threads}")
        torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    gen = torch.Generator().manual_seed(args.seed)
    inputs, outputs = _features()

    juicer = JuicerDiffusionPolicy(
        JuicerDiffusionConfig(
            input_features=dict(inputs), output_features=dict(outputs), pretrained_backbone_weights=None, device="cpu"
        )
    )
    result = {
        "device": "cpu",
        "cpu": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "loadavg_1min_at_start": round(os.getloadavg()[0], 2),
        "cameras": f"2 x {H}x{W}",
    }
    j = bench(juicer, 1, args.repeats, args.train_steps, args.train_batch, gen)
    del juicer
    result.update({f"juicer_{k}": v for k, v in j.items()})
    if not args.skip_upstream:
        upstream = DiffusionPolicy(
            DiffusionConfig(
                input_features=dict(inputs), output_features=dict(outputs), pretrained_backbone_weights=None, device="cpu"
            )
        )
        # No warm-up chunk for upstream: its 100 denoising steps dwarf the first-call overhead.
        u = bench(
            upstream, upstream.config.n_obs_steps, args.upstream_repeats, args.train_steps, args.train_batch, gen, 0
        )
        del upstream
        result.update({f"upstream_diffusion_{k}": v for k, v in u.items()})
        result["chunk_speedup"] = round(u["chunk_ms"] / j["chunk_ms"], 1)
        result["per_action_speedup"] = round(u["ms_per_executed_action"] / j["ms_per_executed_action"], 1)
        result["train_step_speedup"] = round(u["train_step_ms"] / j["train_step_ms"], 2)
    result["juicer_chunk_within_800ms"] = j["chunk_ms"] <= 800.0
    result["juicer_fastest_chunk_within_800ms"] = j["chunk_ms_min"] <= 800.0
    result["loadavg_1min_at_end"] = round(os.getloadavg()[0], 2)
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
