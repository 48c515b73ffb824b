"""`juicer-augment demos`: the dataset it writes, exact replay, refusal to overwrite, the CLI surface."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_juicer.augment.cli import main as augment_main
from lerobot_juicer.augment.episodes import load_episode, replay_errors
from lerobot_juicer.augment.features import ACTION_NAMES, STATE_NAMES, environment_state_names
from lerobot_juicer.augment.shards import read_sidecar, work_dir_for
from tests.augment.conftest import PIXEL_H, PIXEL_LEN, PIXEL_W, run_demos

CHUNK = 32


def _env(**kw):
    return gym.make("lerobot_juicer/OneLeg-v0", **kw)


def test_pixel_dataset_has_every_feature_and_loads_with_action_chunks(pixel_dataset):
    ds = LeRobotDataset("local/one_leg_pixels", root=pixel_dataset, video_backend="pyav",
                        delta_timestamps={"action": [i / 10 for i in range(CHUNK)]})
    assert ds.meta.fps == 10 and ds.meta.total_episodes == 2 and ds.meta.total_frames == 2 * PIXEL_LEN
    assert ds.meta.info.codebase_version == "v3.0"
    parts = _env(obs_type="state").unwrapped.task.parts
    f = ds.meta.features
    for cam in ("front", "wrist"):
        assert f[f"observation.images.{cam}"]["dtype"] == "video"
        assert tuple(f[f"observation.images.{cam}"]["shape"]) == (PIXEL_H, PIXEL_W, 3)
        assert f[f"observation.images.{cam}"]["names"] == ["height", "width", "channels"]
    assert f["observation.state"]["names"] == STATE_NAMES and tuple(f["observation.state"]["shape"]) == (16,)
    assert f["action"]["names"] == ACTION_NAMES and tuple(f["action"]["shape"]) == (10,)
    assert f["observation.environment_state"]["names"] == environment_state_names(parts)
    assert tuple(f["observation.environment_state"]["shape"]) == (35,)
    assert f["bottleneck"]["dtype"] == "bool" and f["source"]["dtype"] == "string"
    assert f["sim_state"]["dtype"] == "float64" and f["seed"]["dtype"] == "int64"
    assert f["episode_success"]["dtype"] == "bool"

    item = ds[3]
    assert item["observation.images.front"].shape == (3, PIXEL_H, PIXEL_W)
    assert item["observation.images.wrist"].shape == (3, PIXEL_H, PIXEL_W)
    assert float(item["observation.images.front"].std()) > 0.01  # a real render, not a blank frame
    assert item["observation.state"].shape == (16,) and item["observation.state"].dtype == torch.float32
    assert item["observation.environment_state"].shape == (35,)
    assert item["action"].shape == (CHUNK, 10)
    assert item["action_is_pad"].shape == (CHUNK,) and bool(item["action_is_pad"][-1])  # 12-step episode
    assert item["bottleneck"].dtype == torch.bool and item["bottleneck"].shape == ()
    assert item["source"] == "scripted"
    assert item["task"] == _env(obs_type="state").unwrapped.task_description
    # stored at full precision (read through pyarrow; LeRobotDataset.__getitem__ would give float32)
    ep = load_episode(pixel_dataset, 1)
    assert ep["sim_state"].dtype == np.float64 and ep["sim_state"].shape == (PIXEL_LEN, _env().unwrapped.state_dim)
    assert list(ep["seed"]) == [1] * PIXEL_LEN
    # video and data stay in step through encoding and the merge: frame t of the video is the scene restored
    # from sim_state[t], rendered again (up to compression)
    env = _env(obs_type="pixels_state", image_height=PIXEL_H, image_width=PIXEL_W)
    env.reset(seed=1)
    first = ds.meta.episodes[1]["dataset_from_index"]
    for t in (0, PIXEL_LEN // 2, PIXEL_LEN - 1):
        env.unwrapped.set_state(ep["sim_state"][t])
        rendered = {cam: env.unwrapped.render_camera(cam).astype(np.float32) for cam in ("front", "wrist")}
        for cam, other in (("front", "wrist"), ("wrist", "front")):
            decoded = (ds[first + t][f"observation.images.{cam}"].permute(1, 2, 0).numpy() * 255).astype(np.float32)
            err = np.abs(decoded - rendered[cam]).mean()  # crf-30 compression at 48x64: ~6 of 255
            assert err < 12.0, f"{cam} frame {t} does not match its sim_state ({err:.1f})"
            assert np.abs(decoded - rendered[other]).mean() > 2 * err, f"{cam} frame {t} looks like {other}"
    sidecar = read_sidecar(pixel_dataset)
    assert [e["seed"] for e in sidecar["episodes"]] == [0, 1]
    assert sidecar["config"]["obs_type"] == "pixels_state"
    assert not work_dir_for(pixel_dataset).exists()


def test_expert_episodes_succeed_with_one_bottleneck_each_and_no_cameras(expert_dataset):
    ds = LeRobotDataset("local/one_leg_expert", root=expert_dataset, video_backend="pyav",
                        delta_timestamps={"action": [i / 10 for i in range(CHUNK)]})
    assert ds.meta.total_episodes == 2
    assert not ds.meta.video_keys and "observation.images.front" not in ds.meta.features
    assert ds[0]["action"].shape == (CHUNK, 10)
    for k in range(2):
        ep = load_episode(expert_dataset, k)
        assert ep["episode_success"].all()
        assert ep["bottleneck"].sum() >= 1
        assert set(ep["source"]) == {"scripted"}
        assert len(set(ep["seed"])) == 1
    assert all(e["success"] for e in read_sidecar(expert_dataset)["episodes"])


def test_sim_state_replays_exactly(expert_dataset):
    env = _env(obs_type="state")
    env.reset(seed=0)
    for k, stride in ((0, 1), (1, 7)):
        ep = load_episode(expert_dataset, k)
        idx = np.arange(0, len(ep["sim_state"]) - 1, stride)
        sims = np.stack([ep["sim_state"][idx], ep["sim_state"][idx + 1]], axis=1)
        for (s0, s1), t in zip(sims, idx):
            errors = replay_errors(env, np.stack([s0, s1]), ep["action"][t:t + 1])
            assert errors[0] == 0.0, f"episode {k} frame {t}: replay differs by {errors[0]}"
        # and the observation after the replayed step is the next recorded observation
        t = int(idx[len(idx) // 2])
        env.unwrapped.set_state(ep["sim_state"][t])
        obs, *_ = env.step(ep["action"][t])
        np.testing.assert_array_equal(obs["agent_pos"], ep["observation.state"][t + 1])
        np.testing.assert_array_equal(obs["environment_state"], ep["observation.environment_state"][t + 1])


def test_existing_output_is_refused_without_resume(pixel_dataset, capsys):
    info = pixel_dataset / "meta" / "info.json"
    before = info.read_bytes()
    rc = run_demos(pixel_dataset, "--obs-type", "state", "--episode-length", "5", "--keep", "all")
    assert rc == 2
    err = capsys.readouterr().err
    assert "already holds a dataset" in err and "--resume" in err
    assert info.read_bytes() == before and not work_dir_for(pixel_dataset).exists()


def test_resume_with_other_settings_is_refused(pixel_dataset, capsys):
    rc = run_demos(pixel_dataset, "--resume", "--obs-type", "pixels_state", "--image-height", str(PIXEL_H),
                   "--image-width", str(PIXEL_W), "--episode-length", str(PIXEL_LEN), "--keep", "all",
                   "--randomness", "med", num_episodes=3)
    assert rc == 2
    assert "randomness: 'low' there, 'med' now" in capsys.readouterr().err
    assert read_sidecar(pixel_dataset)["episodes"][-1]["seed"] == 1


def test_try_cap_gives_a_clear_error(tmp_path, capsys):
    root = tmp_path / "capped"
    rc = run_demos(root, "--obs-type", "state", "--episode-length", "3", "--max-tries", "2", num_episodes=1)
    assert rc == 1
    err = capsys.readouterr().err
    assert "only 0 of 1 episodes were kept after 2 tries" in err and "--max-tries" in err
    assert not root.exists() and not work_dir_for(root).exists()


def test_already_complete_resume_records_nothing(pixel_dataset, capsys):
    rc = run_demos(pixel_dataset, "--resume", "--obs-type", "pixels_state", "--image-height", str(PIXEL_H),
                   "--image-width", str(PIXEL_W), "--episode-length", str(PIXEL_LEN), "--keep", "all", num_episodes=2)
    assert rc == 0
    assert "nothing to record" in capsys.readouterr().err


def test_cli_lists_working_subcommands_and_says_what_is_not_implemented(capsys):
    from lerobot_juicer.augment import cli

    with pytest.raises(SystemExit) as e:
        augment_main(["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    names = [m.NAME for m in cli.SUBCOMMANDS]
    assert "demos" in names and all(n in out for n in names)
    for planned in cli.PLANNED:  # listed as planned, refused with a clear message
        assert planned in out and "not implemented yet" in out
        assert augment_main([planned]) == 2
        assert "is not implemented yet" in capsys.readouterr().err
    for name in names:
        with pytest.raises(SystemExit) as e:
            augment_main([name, "--help"])
        assert e.value.code == 0
    assert "--num-episodes" in capsys.readouterr().out


@pytest.mark.parametrize("bad", ["no_slash", "a/b/c", "/x"])
def test_bad_repo_id_is_named(tmp_path, capsys, bad):
    rc = augment_main(["demos", "--num-episodes", "1", "--repo-id", bad, "--root", str(tmp_path / "x")])
    assert rc == 2 and repr(bad) in capsys.readouterr().err


def test_summary_is_printed_as_json(tmp_path, capsys):
    rc = run_demos(tmp_path / "s", "--obs-type", "state", "--episode-length", "4", "--keep", "all", num_episodes=1)
    assert rc == 0
    captured = capsys.readouterr()
    summary = json.loads(captured.out.strip().splitlines()[-1])
    assert summary["status"] == "done" and summary["episodes"] == 1 and summary["frames"] == 4
    assert summary["tried"] == 1 and summary["success_rate"] == 0.0
    assert "kept 1/1 episodes" in captured.err


def test_policies_see_only_observations_and_action_and_batches_collate(pixel_dataset):
    """What upstream training derives from the dataset: the metadata columns are not policy features."""
    from lerobot.configs.types import FeatureType
    from lerobot.utils.feature_utils import dataset_to_policy_features

    ds = LeRobotDataset("local/one_leg_pixels", root=pixel_dataset, video_backend="pyav",
                        delta_timestamps={"observation.state": [-0.1, 0.0], "action": [i / 10 for i in range(CHUNK)]})
    feats = dataset_to_policy_features(ds.meta.features)
    assert {k: v.type for k, v in feats.items()} == {
        "observation.images.front": FeatureType.VISUAL, "observation.images.wrist": FeatureType.VISUAL,
        "observation.state": FeatureType.STATE, "observation.environment_state": FeatureType.ENV,
        "action": FeatureType.ACTION}
    batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=4, shuffle=True, num_workers=0)))
    assert batch["action"].shape == (4, CHUNK, 10) and batch["observation.state"].shape == (4, 2, 16)
    assert batch["observation.images.front"].shape == (4, 3, PIXEL_H, PIXEL_W)
    assert batch["sim_state"].shape[0] == 4 and batch["bottleneck"].shape == (4,) and len(batch["source"]) == 4
