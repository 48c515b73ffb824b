"""Dataset-writing cost: recording one_leg scripted demos with both cameras vs bare env stepping.

    MUJOCO_GL=egl python benchmarks/dataset_write.py [--frames 200] [--reps 2] [--vcodec h264] [--encoding streaming]

Each rep runs the scripted expert for `--frames` steps (episode_length = frames, seed = rep) twice, in turn:
bare (`run_episode` on a `pixels_state` env with both cameras) and recorded through the exact path of
`juicer-augment demos` (`make_demo_job`: frames -> per-episode LeRobotDataset shard, video encoding,
`save_episode`, `finalize`, atomic commit). At the end the shards are merged into one dataset with the CLI's
`publish` (upstream `aggregate_datasets`), which is counted in the recording time. Bare and recorded reps
alternate so that load from other processes hits both alike; the figures are medians over reps.

Prints one JSON object: `env_pixels_steps_per_s`, `demo_frames_per_s` (recording incl. encoding, finalize and
the merge), `overhead_ratio` = recording time / stepping time - 1 (the aim: <= 0.25), the same ratio in
process CPU time (`cpu_overhead_ratio`: all threads of this process, so it counts the encoder threads even
when they run on an otherwise idle core), and the context (load average, cores, video size).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--frames", type=int, default=200, help="steps per rep")
    p.add_argument("--reps", type=int, default=2)
    p.add_argument("--image-height", type=int, default=240)
    p.add_argument("--image-width", type=int, default=320)
    p.add_argument("--vcodec", default="h264", choices=["h264", "libsvtav1", "hevc"])
    p.add_argument("--encoding", default="streaming", choices=["streaming", "png"])
    args = p.parse_args(argv)

    import datasets
    import gymnasium as gym

    import lerobot_juicer  # noqa: F401
    from lerobot_juicer.augment.demos import _config, make_demo_job
    from lerobot_juicer.augment.shards import SeedPlan, WorkDir, publish
    from lerobot_juicer.envs.expert import make_expert, run_episode

    datasets.disable_progress_bars()
    tmp = Path(tempfile.mkdtemp(prefix="juicer_bench_"))
    root = tmp / "bench_ds"
    ns = argparse.Namespace(task="one_leg", randomness="low", obs_type="pixels_state", image_height=args.image_height,
                            image_width=args.image_width, episode_length=args.frames, noise=1.0, keep="all", seed=0,
                            vcodec=args.vcodec, crf=30)
    cfg = {**_config(ns), "root": str(root), "repo_id": "local/bench", "image_height": args.image_height,
           "image_width": args.image_width, "encoding": args.encoding}
    work = WorkDir(root)
    work.create()
    load0 = os.getloadavg()[0]
    try:
        env = gym.make("lerobot_juicer/OneLeg-v0", obs_type="pixels_state", image_height=args.image_height,
                       image_width=args.image_width, episode_length=args.frames)
        expert = make_expert("one_leg")
        job = make_demo_job(cfg)
        run_episode(env, expert, 99)  # warm up both renderers, caches and the encoder path
        shutil.rmtree(work.shard(99), ignore_errors=True)
        job(99)
        shutil.rmtree(work.shard(99), ignore_errors=True)

        bare_wall, bare_cpu, rec_wall, rec_cpu, bare_frames, rec_frames, results = [], [], [], [], [], [], []
        for rep in range(args.reps):
            w0, c0 = time.perf_counter(), time.process_time()
            r = run_episode(env, expert, rep)
            bare_wall.append(time.perf_counter() - w0)
            bare_cpu.append(time.process_time() - c0)
            bare_frames.append(r["steps"])
            w0, c0 = time.perf_counter(), time.process_time()
            res = job(rep)
            rec_wall.append(time.perf_counter() - w0)
            rec_cpu.append(time.process_time() - c0)
            rec_frames.append(res["frames"])
            results.append(res)
        plan = SeedPlan(0, args.reps, args.reps, {r["seed"]: r for r in results})
        w0, c0 = time.perf_counter(), time.process_time()
        publish(work, "local/bench", {"config": cfg, "episodes": plan.kept_prefix(), "tried": []},
                [work.shard(r["seed"]) for r in results])
        merge_wall, merge_cpu = time.perf_counter() - w0, time.process_time() - c0

        mp4 = sum(f.stat().st_size for f in (root / "videos").rglob("*.mp4"))
        # per rep: stepping and recording run the same seed, so the same trajectory and frame count
        bare_fps = statistics.median(f / t for f, t in zip(bare_frames, bare_wall))
        rec_per_frame = [t / f for f, t in zip(rec_frames, rec_wall)]
        merge_per_frame = merge_wall / sum(rec_frames)
        demo_fps = 1.0 / (statistics.median(rec_per_frame) + merge_per_frame)
        cpu_ratio = statistics.median((rc + merge_cpu / args.reps) / bc for rc, bc in zip(rec_cpu, bare_cpu)) - 1
        out = {
            "benchmark": "dataset_write", "task": "one_leg", "cameras": 2,
            "image_size": [args.image_height, args.image_width], "vcodec": args.vcodec, "encoding": args.encoding,
            "frames_per_rep": args.frames, "reps": args.reps,
            "env_pixels_steps_per_s": round(bare_fps, 2),
            "demo_frames_per_s": round(demo_fps, 2),
            "overhead_ratio": round(bare_fps / demo_fps - 1, 3),
            "cpu_overhead_ratio": round(cpu_ratio, 3),
            "merge_s": round(merge_wall, 2),
            "record_wall_s": [round(t, 2) for t in rec_wall], "bare_wall_s": [round(t, 2) for t in bare_wall],
            "mp4_kib_per_frame_2cams": round(mp4 / 1024 / sum(rec_frames), 2),
            "cpu_count": os.cpu_count(), "loadavg_1min_start": round(load0, 2),
            "loadavg_1min_end": round(os.getloadavg()[0], 2),
        }
        env.close()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
