"""`juicer-augment harvest`: a tiny trained policy's rollouts (two checkpoints, two async envs, --keep all) are
recorded with exact states and a correct summary; successful episodes end at success; nothing kept -> no
dataset but a summary; bad checkpoints are named."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_juicer.augment.cli import main as augment_main
from lerobot_juicer.augment.episodes import load_episode
from lerobot_juicer.augment.harvest import run_batch, summary_path
from lerobot_juicer.augment.merge import feature_differences
from lerobot_juicer.augment.shards import read_sidecar, work_dir_for
from tests.augment._sources import HARVEST_LEN, HARVEST_N, harvest_args, harvest_dataset, tiny_policy


@pytest.fixture(scope="module")
def harvest(tmp_path_factory, expert_dataset):
    return harvest_dataset(tmp_path_factory, expert_dataset)


def test_harvest_keep_all_writes_every_rollout_and_a_correct_summary(harvest, expert_dataset):
    root, policies, proc = harvest
    ds = LeRobotDataset("local/harvest", root=root, video_backend="pyav")
    demos = LeRobotDataset("local/one_leg_expert", root=expert_dataset, video_backend="pyav")
    assert feature_differences(ds.meta.features, demos.meta.features) == []
    n = 2 * HARVEST_N
    assert ds.meta.total_episodes == n and ds.meta.total_frames == n * HARVEST_LEN  # no success in 8 steps
    summary = json.loads(summary_path(root).read_text())
    if proc is not None:
        assert json.loads(proc.stdout.strip().splitlines()[-1])["rollouts"] == n
        assert "0/2 successes" in proc.stderr
    assert summary["status"] == "done" and summary["keep"] == "all" and summary["dataset_written"]
    assert summary["rollouts"] == n and summary["episodes"] == n and summary["successes"] == 0
    assert summary["success_rate"] == 0.0 and summary["frames"] == n * HARVEST_LEN
    assert summary["env_steps"] == n * HARVEST_LEN and summary["env_steps_per_s"] > 0
    assert [(r["path"], r["episodes"], r["successes"], r["kept"]) for r in summary["per_policy"]] == \
        [(str(p), HARVEST_N, 0, HARVEST_N) for p in policies]
    sc = read_sidecar(root, "juicer_harvest.json")
    assert [e["rollout"] for e in sc["episodes"]] == list(range(n))
    assert [e["policy"] for e in sc["episodes"]] == [0] * HARVEST_N + [1] * HARVEST_N
    assert not work_dir_for(root).exists()
    env = gym.make("lerobot_juicer/OneLeg-v0", obs_type="state")
    u = env.unwrapped
    for k in range(n):
        ep = load_episode(root, k)
        seed = 1000 + k % HARVEST_N  # the same env seeds for each checkpoint
        assert set(ep["source"]) == {"rollout"} and (ep["seed"] == seed).all()
        assert not ep["episode_success"].any() and not ep["bottleneck"].any()
        assert (ep["origin_episode"] == -1).all()
        obs, _ = env.reset(seed=seed)
        assert np.array_equal(u.get_state(), ep["sim_state"][0])
        np.testing.assert_array_equal(obs["agent_pos"], ep["observation.state"][0])
        for t in range(HARVEST_LEN - 1):  # the recorded states, observations and actions replay exactly
            obs, *_ = env.step(ep["action"][t])
            assert np.array_equal(u.get_state(), ep["sim_state"][t + 1]), f"episode {k} frame {t + 1}"
            np.testing.assert_array_equal(obs["environment_state"], ep["observation.environment_state"][t + 1])
    # the same seeds give the same rollouts for the same weights
    np.testing.assert_array_equal(load_episode(root, 0)["action"], load_episode(root, HARVEST_N)["action"])


class _ExpertPolicy:
    """The scripted expert behind harvest's policy interface (reset / act on a batch of raw observations)."""

    def __init__(self, vec):
        self.vec, self.experts = vec, None

    def reset(self):
        self.experts = None

    def act(self, raw_obs, task, n):
        from lerobot_juicer.envs.expert import make_expert

        if self.experts is None:
            self.experts = [make_expert("one_leg") for _ in self.vec.envs]
            for ex, env in zip(self.experts, self.vec.envs):
                ex.reset(env, np.random.default_rng(0))
        return np.stack([ex.act() for ex in self.experts])


def test_successful_rollouts_end_at_the_successful_step(tmp_path):
    from lerobot.envs.factory import make_env

    from lerobot_juicer.augment.features import env_features
    from lerobot_juicer.augment.writer import EpisodeShardWriter
    from lerobot_juicer.envs import JuicerEnvConfig

    vec = make_env(JuicerEnvConfig(task="one_leg", obs_type="state"), n_envs=1)["juicer"][0]
    features = env_features(vec.envs[0])
    try:
        out = run_batch(vec, _ExpertPolicy(vec), [0], [0], 1000, "task",
                        lambda g, s: EpisodeShardWriter(tmp_path / "tmp", tmp_path / "ep", "local/x", features,
                                                        "task", g, source="rollout", episode_columns={"seed": s}))
    finally:
        vec.close()
    assert out[0]["success"] and 100 < out[0]["frames"] < 1000
    out[0]["writer"].commit(True)
    ep = load_episode(tmp_path / "ep", 0)
    env = gym.make("lerobot_juicer/OneLeg-v0", obs_type="state")
    env.reset(seed=0)
    u = env.unwrapped
    for t in (len(ep["action"]) - 2, len(ep["action"]) - 1):
        u.set_state(ep["sim_state"][t])
        _, _, terminated, _, info = env.step(ep["action"][t])
        assert terminated == (t == len(ep["action"]) - 1) == info["is_success"]


def test_nothing_kept_writes_no_dataset_but_the_summary(tmp_path, tmp_path_factory, expert_dataset, capsys):
    policy = tiny_policy(tmp_path_factory, expert_dataset)
    root = tmp_path / "none"
    args = harvest_args([policy], root)
    args[args.index("--keep") + 1] = "success"
    args[args.index("--num-episodes") + 1] = "1"
    args[args.index("--episode-length") + 1] = "3"
    assert augment_main(args) == 1
    assert "no rollout was kept" in capsys.readouterr().err
    assert not root.exists() and not work_dir_for(root).exists()
    summary = json.loads(summary_path(root).read_text())
    assert summary["rollouts"] == 1 and summary["successes"] == 0 and summary["episodes"] == 0
    assert summary["success_rate"] == 0.0 and not summary["dataset_written"]


def test_bad_checkpoints_are_named(tmp_path, tmp_path_factory, expert_dataset, capsys):
    policy = tiny_policy(tmp_path_factory, expert_dataset)
    root = tmp_path / "out"
    assert augment_main(harvest_args([tmp_path / "nope"], root)) == 2
    assert f"--policy.path {tmp_path / 'nope'}: no such checkpoint directory" in capsys.readouterr().err
    assert augment_main(harvest_args([policy.parent], root)) == 2
    assert "has no config.json" in capsys.readouterr().err
    assert augment_main(harvest_args([policy, policy], root)) == 2
    assert "given twice" in capsys.readouterr().err
    assert augment_main(harvest_args([policy], root, "--obs-type", "pixels_agent_pos")) == 2
    assert "observation.environment_state" in capsys.readouterr().err
    assert not root.exists() and not work_dir_for(root).exists()


def test_interrupted_harvest_resumes_without_repeating_a_rollout(tmp_path, tmp_path_factory, expert_dataset):
    import signal
    import subprocess
    import sys
    import time

    from tests.augment._sources import REPO, cli_env

    policy = tiny_policy(tmp_path_factory, expert_dataset)
    root, n = tmp_path / "resumed", 4
    args = harvest_args([policy], root, "--publish-every", "0")
    args[args.index("--num-episodes") + 1] = str(n)
    args[args.index("--episode-length") + 1] = "25"
    proc = subprocess.Popen([sys.executable, "-m", "lerobot_juicer.augment.cli", *args], cwd=REPO, env=cli_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    t0 = time.time()
    while not (root / "meta" / "juicer_harvest.json").exists():
        assert proc.poll() is None, proc.stderr.read()[-3000:]
        assert time.time() - t0 < 240, "nothing was published"
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err[-3000:]
    first = [e["rollout"] for e in read_sidecar(root, "juicer_harvest.json")["episodes"]]
    assert first == list(range(len(first))) and 1 <= len(first) < n
    assert augment_main(args + ["--resume"]) == 0
    sc = read_sidecar(root, "juicer_harvest.json")
    assert [e["rollout"] for e in sc["episodes"]] == list(range(n))
    assert [int(load_episode(root, k)["seed"][0]) for k in range(n)] == [1000 + k for k in range(n)]
    assert LeRobotDataset("local/harvest", root=root, video_backend="pyav").meta.total_frames == 25 * n
    assert json.loads(summary_path(root).read_text())["rollouts"] == n
    assert not work_dir_for(root).exists()
