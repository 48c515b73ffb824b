"""`juicer-augment backward`: accepted trajectories go from away from a bottleneck back to it and on along the
demo; impossible perturbations are rejected; interrupt + --resume (with workers) gives the same dataset;
cameras are rendered for kept trajectories only; bad input gets an error that names it."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

import gymnasium as gym
import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_juicer.augment.backward import BackwardParams, check_index, pick_origin
from lerobot_juicer.augment.cli import main as augment_main
from lerobot_juicer.augment.episodes import load_episode
from lerobot_juicer.augment.merge import feature_differences
from lerobot_juicer.augment.shards import read_sidecar, work_dir_for
from tests.augment._sources import BACKWARD_N, REPO, backward_args, backward_dataset, cli_env, run_demos_pixels

SIDECAR = "juicer_backward.json"


@pytest.fixture(scope="module")
def backward_ds(tmp_path_factory, expert_dataset):
    return backward_dataset(tmp_path_factory, expert_dataset)


def _env():
    return gym.make("lerobot_juicer/OneLeg-v0", obs_type="state")


def test_requested_number_accepted_each_from_away_back_to_its_bottleneck(backward_ds, expert_dataset):
    ds = LeRobotDataset("local/backward", root=backward_ds, video_backend="pyav")
    demos = LeRobotDataset("local/one_leg_expert", root=expert_dataset, video_backend="pyav")
    assert ds.meta.total_episodes == BACKWARD_N
    assert feature_differences(ds.meta.features, demos.meta.features) == []
    sc = read_sidecar(backward_ds, SIDECAR)
    assert len(sc["episodes"]) == BACKWARD_N and len(sc["tried"]) >= BACKWARD_N
    assert sum(r["tried"] for r in sc["per_bottleneck"]) >= BACKWARD_N
    assert not work_dir_for(backward_ds).exists()
    env = _env()
    env.reset(seed=0)
    u = env.unwrapped
    for k in range(BACKWARD_N):
        ep = load_episode(backward_ds, k)
        origin, frame = int(ep["origin_episode"][0]), int(ep["origin_frame"][0])
        demo = load_episode(expert_dataset, origin)
        assert set(ep["source"]) == {"augmentation"} and ep["episode_success"].all()
        assert demo["bottleneck"][frame], "origin_frame is not a bottleneck of the origin demo"
        assert (ep["seed"] == demo["seed"][0]).all()
        assert (ep["origin_episode"] == origin).all() and (ep["origin_frame"] == frame).all()
        assert sc["episodes"][k]["origin_episode"] == origin and sc["episodes"][k]["origin_frame"] == frame
        # one bottleneck frame: where the way back ends; from there on, the demo's own actions to the check point
        flagged = np.nonzero(ep["bottleneck"])[0]
        assert len(flagged) == 1
        b = int(flagged[0])
        check = check_index(demo["action"], frame, BackwardParams().check_offset)
        assert len(ep["action"]) - b == check - frame
        np.testing.assert_array_equal(ep["action"][b:], demo["action"][frame:check])
        # it starts away from the bottleneck end-effector pose and ends back at it
        ee_demo = demo["observation.state"][frame, :3]
        assert np.linalg.norm(ep["observation.state"][0, :3] - ee_demo) > 0.02
        assert np.linalg.norm(ep["observation.state"][b, :3] - ee_demo) < 0.015
        parts = ep["observation.environment_state"][b].reshape(-1, 7)[:, :3]
        demo_parts = demo["observation.environment_state"][frame].reshape(-1, 7)[:, :3]
        assert np.abs(parts - demo_parts).max() < 0.017
        # the recorded sim_state replays the trajectory exactly
        for t in (0, b - 1, len(ep["action"]) - 2):
            u.set_state(ep["sim_state"][t])
            obs, *_ = env.step(ep["action"][t])
            assert np.array_equal(u.get_state(), ep["sim_state"][t + 1])
            np.testing.assert_array_equal(obs["agent_pos"], ep["observation.state"][t + 1])


def test_impossible_perturbation_is_rejected_not_kept(tmp_path, expert_dataset, capsys):
    # straight down into the table with the leg in hand, then any orientation: the leg cannot stay in place
    root = tmp_path / "impossible"
    args = backward_args(expert_dataset, root, 1)
    args = args[: args.index("--radius")] + ["--radius", "0.3", "0.5", "--cone-deg", "175", "180", "--max-lifts",
                                             "0", "--max-candidates", "3"]
    assert augment_main(args) == 1
    captured = capsys.readouterr()
    assert "only 0 of 1 trajectories were accepted after 3 candidates" in captured.err
    summary = json.loads(captured.out.strip().splitlines()[-1])
    assert summary["status"] == "capped" and summary["tried"] == 3 and summary["accepted"] == 0
    assert all(row["kept"] == 0 for row in summary["per_bottleneck"])
    assert not root.exists() and not work_dir_for(root).exists()


def test_interrupt_then_resume_with_two_workers_gives_the_uninterrupted_dataset(tmp_path, expert_dataset,
                                                                             backward_ds):
    root, n = tmp_path / "resumed", 6
    cmd = [sys.executable, "-m", "lerobot_juicer.augment.cli", *backward_args(expert_dataset, root, n)]
    proc = subprocess.Popen(cmd, cwd=REPO, env=cli_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    t0 = time.time()
    while not (root / "meta" / SIDECAR).exists():
        assert proc.poll() is None, proc.stderr.read()[-3000:]
        assert time.time() - t0 < 240, "nothing was published"
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err[-3000:]
    assert "--resume" in err
    first = read_sidecar(root, SIDECAR)["episodes"]
    assert 1 <= len(first) < n
    assert LeRobotDataset("local/backward", root=root, video_backend="pyav").meta.total_episodes == len(first)
    assert work_dir_for(root).exists()
    assert augment_main(backward_args(expert_dataset, root, n, "--resume", "--num-workers", "2")) == 0
    sc = read_sidecar(root, SIDECAR)
    assert len(sc["episodes"]) == n and not work_dir_for(root).exists()
    assert [e["candidate"] for e in sc["episodes"][: len(first)]] == [e["candidate"] for e in first]
    # the first trajectories are those of the uninterrupted single-worker run, bit for bit
    ref = read_sidecar(backward_ds, SIDECAR)["episodes"]
    assert [e["candidate"] for e in sc["episodes"][:BACKWARD_N]] == [e["candidate"] for e in ref]
    for k in range(BACKWARD_N):
        a, b = load_episode(root, k), load_episode(backward_ds, k)
        for key in ("action", "sim_state", "observation.state", "origin_frame"):
            np.testing.assert_array_equal(a[key], b[key], err_msg=f"episode {k} {key}")


def test_cameras_are_rendered_from_the_exact_states(tmp_path):
    demos = run_demos_pixels(tmp_path / "pixel_demos")
    root = tmp_path / "pixel_backward"
    args = backward_args(demos, root, 1)
    args[args.index("--dataset-repo-id") + 1] = "local/pixel_demos"
    assert augment_main(args) == 0
    ds = LeRobotDataset("local/backward", root=root, video_backend="pyav")
    base = LeRobotDataset("local/pixel_demos", root=demos, video_backend="pyav")
    assert feature_differences(ds.meta.features, base.meta.features, "augmentation", "demos") == []
    assert ds.meta.video_keys == base.meta.video_keys
    ep = load_episode(root, 0)
    env = gym.make("lerobot_juicer/OneLeg-v0", obs_type="pixels_state", image_height=48, image_width=64)
    env.reset(seed=0)
    for t in (1, len(ep["action"]) // 2, len(ep["action"]) - 1):
        # frame t is what the env returned after stepping into sim_state[t]: re-step it from frame t-1
        env.unwrapped.set_state(ep["sim_state"][t - 1])
        obs, *_ = env.step(ep["action"][t - 1])
        for cam in ("front", "wrist"):
            decoded = (ds[t][f"observation.images.{cam}"].permute(1, 2, 0).numpy() * 255).astype(np.float32)
            err = np.abs(decoded - obs["pixels"][cam].astype(np.float32)).mean()
            assert err < 12.0, f"{cam} frame {t}: {err:.1f}"


def test_bottleneck_choice_favours_the_less_successful_ordinal():
    rng = np.random.default_rng(0)
    picks = [pick_origin({0: [10, 20], 1: [11, 21]}, {0: 9}, rng) for _ in range(2000)]
    ordinals = np.array([p[2] for p in picks])
    assert abs((ordinals == 1).mean() - 10 / 11) < 0.03  # weights 1/10 : 1/1
    assert {p[0] for p in picks} == {0, 1}
    assert all(p[1] == {0: [10, 20], 1: [11, 21]}[p[0]][p[2]] for p in picks)


@pytest.mark.parametrize("extra, message", [
    (["--radius", "0.5", "0.2"], "--radius: radius must be 0 <= min <= max"),
    (["--cone-deg", "10", "200"], "--cone-deg: cone_deg must be within [0, 180]"),
    (["--rot-deg", "-1"], "--rot-deg: rot_deg must be within [0, 180]"),
    (["--episodes", "7"], "--episodes [7]: not in the dataset"),
])
def test_bad_flags_are_named(tmp_path, expert_dataset, capsys, extra, message):
    assert augment_main(backward_args(expert_dataset, tmp_path / "out", 1) + extra) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "out").exists() and not work_dir_for(tmp_path / "out").exists()


def test_missing_dataset_and_one_without_bottlenecks_are_named(tmp_path, pixel_dataset, expert_dataset, capsys):
    missing = tmp_path / "nowhere"
    args = backward_args(missing, tmp_path / "out", 1)
    assert augment_main(args) == 2
    assert f"no dataset at {missing}" in capsys.readouterr().err
    args = backward_args(pixel_dataset, tmp_path / "out", 1)  # 12-step episodes: no bottleneck reached
    assert augment_main(args) == 2
    assert "no bottleneck frames" in capsys.readouterr().err
    assert augment_main(backward_args(expert_dataset, expert_dataset, 1)) == 2
    assert "is the demo dataset itself" in capsys.readouterr().err
    assert not (tmp_path / "out").exists() and not work_dir_for(tmp_path / "out").exists()
