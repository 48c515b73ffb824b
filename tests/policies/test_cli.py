"""Both policies through the real `lerobot-train` / `lerobot-eval` command lines, in subprocesses (tiny sizes).

No plugin flag is passed when the package is installed: LeRobot imports the `lerobot_env_juicer` distribution,
which registers the policies and the env. From a bare checkout the tests add the repository to PYTHONPATH and
pass `--policy.discover_packages_path=lerobot_juicer`.
"""

import importlib.metadata
import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from lerobot_juicer.policies import JuicerDiffusionPolicy, JuicerMLPPolicy
from tests.policies._helpers import (
    IMG_H,
    IMG_W,
    REPO_ROOT,
    TINY_DIFFUSION_FLAGS,
    TINY_MLP_FLAGS,
    juicer_env_available,
)

BIN = Path(sys.executable).parent
ENV_AVAILABLE = juicer_env_available()
EPISODE_LENGTH = 6


def _installed() -> bool:
    """True when the `lerobot_env_juicer` distribution is installed (LeRobot then imports it by itself)."""
    try:
        importlib.metadata.distribution("lerobot_env_juicer")
        return True
    except importlib.metadata.PackageNotFoundError:
        return False


def _run(args: list[str], cwd: Path, timeout: int = 240) -> str:
    if importlib.util.find_spec("accelerate") is None:
        pytest.fail(
            "lerobot-train needs `accelerate` (LeRobot's `training` extra): declare lerobot[training] in pyproject.toml"
        )
    env = dict(os.environ)
    env.update(HF_HUB_OFFLINE="1", MUJOCO_GL="egl", OMP_NUM_THREADS="1", TOKENIZERS_PARALLELISM="false")
    env["PYTHONPATH"] = os.pathsep.join([str(REPO_ROOT), *filter(None, [env.get("PYTHONPATH")])])
    extra = [] if _installed() else ["--policy.discover_packages_path=lerobot_juicer"]
    proc = subprocess.run(
        [str(BIN / args[0]), *args[1:], *extra], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout
    )
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, f"{' '.join(args)} failed ({proc.returncode}):\n{out[-6000:]}"
    return out


def _env_flags(prefix: str = "--env") -> list[str]:
    return [
        f"{prefix}.type=juicer",
        f"{prefix}.task=one_leg",
        f"{prefix}.image_height={IMG_H}",
        f"{prefix}.image_width={IMG_W}",
        f"{prefix}.episode_length={EPISODE_LENGTH}",
    ]


def _train_flags(root: Path, repo_id: str, out: Path, policy_type: str, steps: int, save_freq: int) -> list[str]:
    return [
        "lerobot-train",
        f"--dataset.repo_id={repo_id}",
        f"--dataset.root={root}",
        "--dataset.video_backend=pyav",
        f"--policy.type={policy_type}",
        f"--output_dir={out}",
        f"--steps={steps}",
        "--batch_size=2",
        f"--save_freq={save_freq}",
        "--log_freq=1",
        "--num_workers=0",
        "--policy.drop_n_last_frames=0",
        "--wandb.enable=false",
    ]


@pytest.fixture(scope="module")
def diffusion_run(tiny_dataset_root, tmp_path_factory):
    """4 steps (checkpoints at 2 and 4), in-training env eval when the env exists, then resume to 6 steps."""
    work = tmp_path_factory.mktemp("cli_diffusion")
    out = work / "train"
    args = _train_flags(tiny_dataset_root, "local/tiny_juicer", out, "juicer_diffusion", 4, 2) + TINY_DIFFUSION_FLAGS
    if ENV_AVAILABLE:
        args += [*_env_flags(), "--env_eval_freq=4", "--eval.n_episodes=1", "--eval.batch_size=1"]
    else:
        args += ["--env_eval_freq=0"]
    first = _run(args, work)
    resume = _run(
        [
            "lerobot-train",
            "--resume=true",
            f"--config_path={out / 'checkpoints' / 'last' / 'pretrained_model' / 'train_config.json'}",
            "--steps=6",
        ],
        work,
    )
    return out, first, resume


def test_lerobot_train_juicer_diffusion_checkpoints_and_resumes(diffusion_run):
    out, first, resume = diffusion_run
    ckpts = out / "checkpoints"
    assert {p.name for p in ckpts.iterdir()} >= {"000002", "000004", "000006", "last"}
    model_dir = ckpts / "000006" / "pretrained_model"
    cfg = json.loads((model_dir / "config.json").read_text())
    assert cfg["type"] == "juicer_diffusion" and cfg["pretrained_backbone_weights"] is None
    assert cfg["down_dims"] == [32, 64, 128] and cfg["crop_shape"] == [56, 56]
    assert "Resuming" in resume or "resum" in resume.lower()
    step = json.loads((ckpts / "000006" / "training_state" / "training_step.json").read_text())
    assert step["step"] == 6
    preproc = json.loads((model_dir / "policy_preprocessor.json").read_text())
    names = [s.get("registry_name") for s in preproc["steps"]]
    assert "rename_observations_processor" in names and "device_processor" in names
    assert "normalizer_processor" in names
    if ENV_AVAILABLE:
        assert "eval" in first.lower() and (out / "eval").exists()
    # The checkpoint loads back as our subclass.
    policy = JuicerDiffusionPolicy.from_pretrained(model_dir)
    assert isinstance(policy, JuicerDiffusionPolicy) and policy.config.horizon == 32


@pytest.fixture(scope="module")
def mlp_run(tiny_dataset_root, tmp_path_factory):
    work = tmp_path_factory.mktemp("cli_mlp")
    out = work / "train"
    args = _train_flags(tiny_dataset_root, "local/tiny_juicer", out, "juicer_mlp", 2, 2) + TINY_MLP_FLAGS
    _run(args + ["--env_eval_freq=0"], work)
    return out


def test_lerobot_train_juicer_mlp(mlp_run):
    model_dir = mlp_run / "checkpoints" / "000002" / "pretrained_model"
    assert json.loads((model_dir / "config.json").read_text())["type"] == "juicer_mlp"
    policy = JuicerMLPPolicy.from_pretrained(model_dir)
    assert policy.config.mlp_width == 64 and policy.config.horizon == 32


def test_lerobot_train_state_only_dataset(state_only_dataset_root, tmp_path):
    out = tmp_path / "train"
    args = _train_flags(state_only_dataset_root, "local/tiny_juicer_state", out, "juicer_diffusion", 2, 2) + [
        "--policy.pretrained_backbone_weights=null",
        "--policy.device=cpu",
        "--policy.push_to_hub=false",
        "--policy.down_dims=[32,64,128]",
        "--policy.diffusion_step_embed_dim=32",
        "--env_eval_freq=0",
    ]
    log = _run(args, tmp_path)
    assert "step:2" in log
    model_dir = out / "checkpoints" / "000002" / "pretrained_model"
    policy = JuicerDiffusionPolicy.from_pretrained(model_dir)
    assert policy.config.image_features == {} and policy.diffusion.obs_encoder.use_env_state
    with torch.no_grad():
        action = policy.select_action(
            {"observation.state": torch.zeros(1, 16), "observation.environment_state": torch.zeros(1, 35)}
        )
    assert action.shape == (1, 10)


@pytest.mark.skipif(not ENV_AVAILABLE, reason="lerobot_juicer.envs does not provide --env.type=juicer yet")
@pytest.mark.parametrize("which", ["juicer_diffusion", "juicer_mlp"])
def test_lerobot_eval_on_the_juicer_env(which, request, tmp_path):
    train_out = request.getfixturevalue("diffusion_run")[0] if which == "juicer_diffusion" else request.getfixturevalue("mlp_run")
    model_dir = train_out / "checkpoints" / "last" / "pretrained_model"
    out = tmp_path / "eval"
    _run(
        [
            "lerobot-eval",
            f"--policy.path={model_dir}",
            "--policy.device=cpu",
            *_env_flags(),
            "--eval.n_episodes=1",
            "--eval.batch_size=1",
            f"--output_dir={out}",
        ],
        tmp_path,
    )
    info = json.loads((out / "eval_info.json").read_text())
    assert info["overall"]["n_episodes"] == 1 and "pc_success" in info["overall"]
    assert list(out.rglob("*.mp4")), "lerobot-eval wrote no video"
