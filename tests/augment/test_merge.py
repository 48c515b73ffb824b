"""`juicer-augment merge`: demos + augmentation + rollouts -> one dataset that loads, keeps provenance, has
statistics over the union and trains with upstream `lerobot-train`; mismatched inputs are refused by name."""

from __future__ import annotations

import importlib.util
import json
import shutil

import numpy as np
import pyarrow.parquet as pq
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_juicer.augment.cli import main as augment_main
from lerobot_juicer.augment.episodes import load_episode
from lerobot_juicer.augment.shards import read_sidecar
from tests.augment._sources import BACKWARD_N, HARVEST_N, backward_dataset, harvest_dataset, run_cli


@pytest.fixture(scope="module")
def sources(tmp_path_factory, expert_dataset):
    bw = backward_dataset(tmp_path_factory, expert_dataset)
    hv, _, _ = harvest_dataset(tmp_path_factory, expert_dataset)
    return expert_dataset, bw, hv


@pytest.fixture(scope="module")
def merged(sources, tmp_path_factory):
    root = tmp_path_factory.mktemp("merge") / "merged"
    assert augment_main(["merge", "--inputs", *map(str, sources), "--repo-id", "local/merged", "--root", str(root),
                         "--max-episodes", "augmentation=2"]) == 0
    return root


def test_merge_of_the_three_sources_keeps_provenance_and_recomputes_stats(merged, sources):
    demos, bw, hv = sources
    ds = LeRobotDataset("local/merged", root=merged, video_backend="pyav")
    n_rollouts = 2 * HARVEST_N
    assert ds.meta.total_episodes == 2 + 2 + n_rollouts
    sc = read_sidecar(merged, "juicer_merge.json")
    assert sc["episodes_by_source"] == {"scripted": 2, "augmentation": 2, "rollout": n_rollouts}
    assert [e["source"] for e in sc["episodes"]] == ["scripted"] * 2 + ["augmentation"] * 2 + ["rollout"] * n_rollouts
    assert [i["episodes_kept"] for i in sc["inputs"]] == [2, 2, n_rollouts]
    assert sc["inputs"][1]["episodes"] == BACKWARD_N
    assert "juicer_backward.json" in sc["inputs"][1]["provenance"]
    assert "juicer_demos.json" in sc["inputs"][0]["provenance"]
    # each output episode is its input episode, columns and all
    for e in sc["episodes"]:
        src = [demos, bw, hv][e["input"]]
        a, b = load_episode(merged, e["episode_index"]), load_episode(src, e["input_episode_index"])
        assert set(a["source"]) == {e["source"]}
        for key in ("action", "sim_state", "seed", "origin_episode", "origin_frame", "bottleneck"):
            np.testing.assert_array_equal(a[key], b[key])
    assert ds[0]["source"] == "scripted" and ds[len(ds) - 1]["source"] == "rollout"
    # the augmentation episodes point at demo episodes that are in the merged dataset too (demos came first)
    aug = [load_episode(merged, e["episode_index"]) for e in sc["episodes"] if e["source"] == "augmentation"]
    for ep in aug:
        demo = load_episode(merged, int(ep["origin_episode"][0]))
        assert demo["bottleneck"][int(ep["origin_frame"][0])] and demo["seed"][0] == ep["seed"][0]
    # statistics over every frame of the union
    actions = np.concatenate([np.stack(pq.read_table(p, columns=["action"])["action"].to_numpy(zero_copy_only=False))
                              for p in sorted((merged / "data").glob("*/*.parquet"))])
    assert len(actions) == ds.meta.total_frames
    stats = ds.meta.stats["action"]
    exact = actions.astype(np.float64)
    np.testing.assert_allclose(stats["mean"], exact.mean(0), rtol=1e-5, atol=1e-6)
    # upstream's compute_episode_stats computes the variance in float32: ~1e-4 relative off the exact value
    np.testing.assert_allclose(stats["std"], exact.std(0), rtol=5e-4, atol=1e-6)
    np.testing.assert_allclose(stats["min"], actions.min(0))
    np.testing.assert_allclose(stats["max"], actions.max(0))
    assert int(np.asarray(stats["count"]).ravel()[0]) == ds.meta.total_frames


def test_merged_dataset_trains_with_upstream_lerobot_train(merged, tmp_path):
    if importlib.util.find_spec("accelerate") is None:
        pytest.fail("lerobot-train needs `accelerate` (LeRobot's `training` extra), which is not installed: "
                    "declare lerobot[training] in pyproject.toml")
    out = tmp_path / "train"
    proc = run_cli(["lerobot-train", "--dataset.repo_id=local/merged", f"--dataset.root={merged}",
                    "--dataset.video_backend=pyav", "--policy.type=juicer_mlp", f"--output_dir={out}", "--steps=2",
                    "--batch_size=4", "--save_freq=2", "--log_freq=1", "--num_workers=0",
                    "--policy.drop_n_last_frames=0", "--wandb.enable=false", "--policy.device=cpu",
                    "--policy.push_to_hub=false", "--policy.mlp_width=64", "--policy.mlp_num_blocks=2",
                    "--policy.pretrained_backbone_weights=null", "--env_eval_freq=0"], tmp_path, timeout=300)
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-5000:]
    assert "step:2" in proc.stdout + proc.stderr
    assert (out / "checkpoints" / "000002" / "pretrained_model" / "model.safetensors").exists()


def _copy_with(src, dst, fps=None, task=None):
    shutil.copytree(src, dst)
    if fps is not None:
        info = json.loads((dst / "meta" / "info.json").read_text())
        info["fps"] = fps
        (dst / "meta" / "info.json").write_text(json.dumps(info))
    if task is not None:
        t = pq.read_table(dst / "meta" / "tasks.parquet").to_pandas()
        t.index = [task] * len(t)
        t.index.name = "task"
        t.to_parquet(dst / "meta" / "tasks.parquet")
    return dst


def test_mismatched_inputs_are_refused_with_the_difference_named(sources, pixel_dataset, tmp_path, capsys):
    demos, _, hv = sources
    out = tmp_path / "out"

    def refused(*inputs):
        rc = augment_main(["merge", "--inputs", *map(str, inputs), "--repo-id", "local/out", "--root", str(out)])
        assert rc == 2 and not out.exists() and not list(tmp_path.glob(".out.merge-tmp-*"))
        return capsys.readouterr().err

    err = refused(demos, pixel_dataset)
    assert "features ['observation.images.front', 'observation.images.wrist'] are in" in err
    assert str(pixel_dataset) in err and "Nothing was written" in err
    err = refused(hv, _copy_with(hv, tmp_path / "fps20", fps=20))
    assert "fps: 10 in" in err and "20 in" in err
    err = refused(hv, _copy_with(hv, tmp_path / "other_task", task="Put the lamp together."))
    assert "task:" in err and "Put the lamp together." in err
    err = refused(hv, tmp_path / "missing")
    assert f"--inputs {tmp_path / 'missing'}: no such dataset directory" in err
    err = refused(hv, hv)
    assert "given more than once" in err
    rc = augment_main(["merge", "--inputs", str(hv), "--repo-id", "local/out", "--root", str(out),
                       "--max-episodes", "rollouts=3"])
    assert rc == 2 and "unknown source 'rollouts'" in capsys.readouterr().err
    rc = augment_main(["merge", "--inputs", str(hv), "--repo-id", "local/out", "--root", str(out),
                       "--max-episodes", "rollout=0"])
    assert rc == 2 and "no episode left to merge" in capsys.readouterr().err
    assert not out.exists()
