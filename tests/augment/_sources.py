"""Shared, once-per-session inputs of the backward / harvest / merge tests (each written through the real CLI).

The demos are helper fixtures of conftest.py (`expert_dataset`: 2 real successful one_leg expert episodes,
state mode). On top of them: a small backward-augmentation dataset (small perturbations, so that candidates
are short and accepted), a tiny juicer_mlp checkpoint trained for two optimizer steps on the demos, and a
harvest of it (`--keep all`, 8-step episodes). Each is written under the session's base temp dir the first
time a test module asks for it.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from lerobot_juicer.augment.cli import main as augment_main

REPO = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
# Small perturbations: candidates of ~40 steps, all accepted on the expert demos.
SMALL = ["--radius", "0.03", "0.06", "--rot-deg", "15", "--max-lifts", "1"]
BACKWARD_N = 3
HARVEST_N, HARVEST_LEN = 2, 8


def shared_dir(tmp_path_factory, name: str) -> Path:
    return tmp_path_factory.getbasetemp() / "shared_datasets" / name


def run_demos_pixels(root: Path) -> Path:
    """One expert episode with 48x64 cameras, cut at 330 steps (after its bottleneck, ~frame 300)."""
    assert augment_main(["demos", "--task", "one_leg", "--num-episodes", "1", "--obs-type", "pixels_state",
                         "--image-height", "48", "--image-width", "64", "--episode-length", "330", "--keep", "all",
                         "--repo-id", "local/pixel_demos", "--root", str(root)]) == 0
    return root


def backward_args(demos: Path, root: Path, n: int = BACKWARD_N, *extra: str) -> list[str]:
    return ["backward", "--dataset-repo-id", "local/one_leg_expert", "--dataset-root", str(demos),
            "--num-trajectories", str(n), "--repo-id", "local/backward", "--root", str(root),
            "--publish-every", "0", *SMALL, *extra]


def backward_dataset(tmp_path_factory, demos: Path) -> Path:
    root = shared_dir(tmp_path_factory, "one_leg_backward")
    if not (root / "meta" / "juicer_backward.json").exists():
        assert augment_main(backward_args(demos, root)) == 0
    return root


def train_tiny_policy(dataset: Path, out: Path, steps: int = 2) -> Path:
    """A juicer_mlp checkpoint (config, weights, processors: what lerobot-train saves as pretrained_model)
    after `steps` optimizer steps on `dataset`, trained in this process through LeRobot's factories."""
    import torch
    from lerobot.datasets.factory import resolve_delta_timestamps
    from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata
    from lerobot.policies.factory import make_policy, make_policy_config, make_pre_post_processors

    import lerobot_juicer.policies  # noqa: F401

    torch.manual_seed(0)
    cfg = make_policy_config("juicer_mlp", mlp_width=64, mlp_num_blocks=2, device="cpu",
                             pretrained_backbone_weights=None, push_to_hub=False)
    meta = LeRobotDatasetMetadata("local/train", root=dataset)
    ds = LeRobotDataset("local/train", root=dataset, delta_timestamps=resolve_delta_timestamps(cfg, meta),
                        video_backend="pyav")
    policy = make_policy(cfg, ds_meta=meta)
    pre, post = make_pre_post_processors(cfg, dataset_stats=meta.stats)
    opt = torch.optim.Adam(policy.parameters(), 1e-3)
    loader = torch.utils.data.DataLoader(ds, batch_size=2, shuffle=True, generator=torch.Generator().manual_seed(0))
    for step, batch in enumerate(loader):
        loss, _ = policy.forward(pre(batch))
        opt.zero_grad()
        loss.backward()
        opt.step()
        if step + 1 >= steps:
            break
    out.mkdir(parents=True, exist_ok=True)
    policy.save_pretrained(out)
    pre.save_pretrained(out)
    post.save_pretrained(out)
    return out


def tiny_policy(tmp_path_factory, demos: Path) -> Path:
    out = shared_dir(tmp_path_factory, "tiny_mlp")
    if not (out / "model.safetensors").exists():
        train_tiny_policy(demos, out)
    return out


def cli_env() -> dict:
    env = dict(os.environ)
    env.update(HF_HUB_OFFLINE="1", MUJOCO_GL="egl", OMP_NUM_THREADS="1", TOKENIZERS_PARALLELISM="false")
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), *filter(None, [env.get("PYTHONPATH")])])
    return env


def run_cli(args: list[str], cwd: Path, timeout: int = 300) -> subprocess.CompletedProcess:
    """`juicer-augment ARGS` (or another console script when args[0] is one) in a subprocess."""
    if args[0].startswith("lerobot-"):
        cmd = [str(BIN / args[0]), *args[1:]]
    else:
        cmd = [sys.executable, "-m", "lerobot_juicer.augment.cli", *args]
    return subprocess.run(cmd, cwd=cwd, env=cli_env(), capture_output=True, text=True, timeout=timeout)


def harvest_args(policies: list[Path], root: Path, *extra: str) -> list[str]:
    return ["harvest", *[f"--policy.path={p}" for p in policies], "--task", "one_leg",
            "--num-episodes", str(HARVEST_N), "--episode-length", str(HARVEST_LEN), "--keep", "all",
            "--repo-id", "local/harvest", "--root", str(root), *extra]


def harvest_dataset(tmp_path_factory, demos: Path) -> tuple[Path, list[Path], subprocess.CompletedProcess | None]:
    """Two checkpoints (the tiny policy under two names), 2 episodes each, 2 async envs, via the real CLI."""
    import shutil

    root = shared_dir(tmp_path_factory, "one_leg_harvest")
    policy = tiny_policy(tmp_path_factory, demos)
    second = shared_dir(tmp_path_factory, "tiny_mlp_copy")
    if not second.exists():
        shutil.copytree(policy, second)
    proc = None
    if not (root / "meta" / "juicer_harvest.json").exists():
        proc = run_cli(harvest_args([policy, second], root, "--num-envs", "2"), REPO)
        assert proc.returncode == 0, proc.stderr[-4000:]
    return root, [policy, second], proc
