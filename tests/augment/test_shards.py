"""Interrupt safety, --resume, workers, the seed plan and the publish swap."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_juicer.augment.episodes import load_episode
from lerobot_juicer.augment.shards import SeedPlan, WorkDir, read_sidecar, work_dir_for
from tests.augment.conftest import run_demos

REPO = Path(__file__).resolve().parents[2]
STATE_ARGS = ["--obs-type", "state", "--keep", "all", "--publish-every", "0"]


def _spawn(root: Path, n: int, length: int, *extra: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "lerobot_juicer.augment.cli", "demos", "--num-episodes", str(n), "--repo-id",
           "local/interrupt", "--root", str(root), "--episode-length", str(length), *STATE_ARGS, *extra]
    env = {**os.environ, "MUJOCO_GL": "egl", "HF_HUB_OFFLINE": "1"}
    return subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_episodes(root: Path, proc: subprocess.Popen, at_least: int, timeout: float = 240.0) -> int:
    t0 = time.time()
    while time.time() - t0 < timeout:
        sc = root / "meta" / "juicer_demos.json"
        if sc.exists():
            n = len(json.loads(sc.read_text())["episodes"])
            if n >= at_least:
                return n
        if proc.poll() is not None:
            raise AssertionError(f"run ended early (rc {proc.returncode}): {proc.stderr.read()[-2000:]}")
        time.sleep(0.05)
    proc.kill()
    raise AssertionError("no episode was published in time")


def _assert_complete(root: Path, length: int) -> list[int]:
    """The dataset loads and holds only complete episodes; returns their seeds."""
    ds = LeRobotDataset("local/interrupt", root=root, video_backend="pyav")
    sc = read_sidecar(root)
    assert ds.meta.total_episodes == len(sc["episodes"]) >= 1
    assert ds.meta.total_frames == length * ds.meta.total_episodes == len(ds)
    seeds = []
    for k in range(ds.meta.total_episodes):
        ep = load_episode(root, k, ["seed", "frame_index"])
        assert list(ep["frame_index"]) == list(range(length))
        seeds.append(int(ep["seed"][0]))
    assert seeds == [e["seed"] for e in sc["episodes"]]
    return seeds


def test_ctrl_c_then_kill_then_resume_completes_without_duplicates(tmp_path):
    root, n, length = tmp_path / "ds", 7, 25
    # 1. Ctrl-C (SIGINT) after the first published episode: a clean stop with a hint to --resume.
    proc = _spawn(root, n, length)
    _wait_for_episodes(root, proc, 1)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err[-2000:]
    assert "--resume" in err
    seeds = _assert_complete(root, length)
    assert seeds == list(range(len(seeds))) and len(seeds) < n
    # 2. --resume, then SIGKILL (no handler runs) once more episodes are in.
    proc = _spawn(root, n, length, "--resume")
    _wait_for_episodes(root, proc, len(seeds) + 1)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    seeds = _assert_complete(root, length)
    assert seeds == list(range(len(seeds)))
    assert work_dir_for(root).exists()  # an unfinished run: its work dir stays for --resume
    # 3. --resume completes to exactly n episodes, each seed once, and cleans up.
    assert run_demos(root, "--resume", "--episode-length", str(length), *STATE_ARGS, num_episodes=n,
                     repo_id="local/interrupt") == 0
    assert _assert_complete(root, length) == list(range(n))
    assert not work_dir_for(root).exists()


def test_two_workers_write_the_same_episodes_as_one(tmp_path):
    # 100 steps (~1 s): the worker left without a seed at the end idles for longer than its 1-s queue poll
    args = ["--episode-length", "100", *STATE_ARGS]
    assert run_demos(tmp_path / "one", *args, num_episodes=3) == 0
    assert run_demos(tmp_path / "two", *args, "--num-workers", "2", num_episodes=3) == 0
    for k in range(3):
        a, b = load_episode(tmp_path / "one", k), load_episode(tmp_path / "two", k)
        assert a["seed"][0] == b["seed"][0] == k
        for key in ("sim_state", "action", "observation.state", "observation.environment_state", "bottleneck"):
            np.testing.assert_array_equal(a[key], b[key], err_msg=f"episode {k} {key}")


def _simulate(workers: int, outcomes: dict[int, bool], target: int, rng: random.Random, keep="success"):
    """Drive a SeedPlan like the pool does, finishing in-flight seeds in random order."""
    plan = SeedPlan(seed0=0, target=target, max_tries=3 * target + 10)
    dispatched = []
    while True:
        while len(plan.in_flight) < workers and (s := plan.next_seed()) is not None:
            plan.start(s)
            dispatched.append(s)
        if not plan.in_flight:
            break
        s = rng.choice(sorted(plan.in_flight))
        ok = outcomes[s]
        plan.finish(s, {"seed": s, "success": ok, "kept": keep == "all" or ok})
    assert len(dispatched) == len(set(dispatched)), "a seed was tried twice"
    return [r["seed"] for r in plan.kept_prefix()], plan


def test_seed_plan_keeps_the_same_episodes_for_any_worker_count_and_order():
    rng = random.Random(0)
    outcomes = {s: rng.random() > 0.3 for s in range(200)}
    expected = [s for s in range(200) if outcomes[s]][:20]
    for workers in (1, 2, 3, 7):
        for trial in range(5):
            kept, plan = _simulate(workers, outcomes, 20, random.Random(trial))
            assert kept == expected and plan.finished()
            assert all(s < expected[-1] + workers for s in plan.done), "tried far past what was needed"
    kept, plan = _simulate(2, {s: False for s in range(100)}, 5, random.Random(1))
    assert kept == [] and plan.capped() and plan.tried() == 25


def test_recover_completes_or_rolls_back_an_interrupted_swap(tmp_path):
    root = tmp_path / "ds"
    work = WorkDir(root)
    work.create()
    # killed between `ROOT -> publish/old` and `publish/next -> ROOT`, after next.complete: take next
    (work.publish / "old").mkdir()
    (work.publish / "old" / "v").write_text("old")
    (work.publish / "next").mkdir()
    (work.publish / "next" / "v").write_text("next")
    (work.publish / "next.complete").write_text("complete\n")
    work.recover()
    assert (root / "v").read_text() == "next" and not (work.publish / "old").exists()
    # killed while building next (no marker), ROOT already moved away: roll back to old
    os.rename(root, work.publish / "old")
    (work.publish / "next").mkdir()
    work.recover()
    assert (root / "v").read_text() == "next" and not (work.publish / "next").exists()
    # ROOT in place, a half-built next: ROOT stays, next goes
    (work.publish / "next").mkdir()
    work.recover()
    assert (root / "v").read_text() == "next" and not (work.publish / "next").exists()
