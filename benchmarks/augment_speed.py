"""Dataset-expansion throughput on one_leg: backward augmentation and collect-and-infer harvesting.

    MUJOCO_GL=egl python benchmarks/augment_speed.py [--trajectories 10] [--obs-type state|pixels_state]
        [--image-height 240 --image-width 320] [--dataset-root DEMOS] [--num-workers 1]
        [--harvest-episodes 4] [--harvest-length 100] [--num-envs 1] [--policy-type juicer_mlp|juicer_diffusion]

Everything runs through the real CLI entry points, in this process:
1. `juicer-augment demos` records `--demos` scripted demos (unless `--dataset-root` gives some; not timed);
2. `juicer-augment backward --num-trajectories N` with the original's parameters (the defaults) on them:
   `accepted_per_min` (accepted trajectories per minute of the whole command: simulation, rendering of the
   accepted ones, writing, merging), `candidates_per_min`, `acceptance_rate`;
3. `juicer-augment harvest --keep all` of a freshly initialised policy of `--policy-type` built for the demo
   dataset (untrained, so every rollout runs its full `--harvest-length`): `harvest_env_steps_per_s` = recorded
   env steps per second of the whole command (policy loading, env start, inference, recording, merging).

Prints one JSON object with these and the context (obs type, image size, load average, cores).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")


def _cli(args: list[str]) -> dict:
    """Run `juicer-augment ARGS` in this process; return the JSON summary it prints last."""
    from lerobot_juicer.augment.cli import main

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        rc = main(args)
    lines = [ln for ln in out.getvalue().splitlines() if ln.startswith("{")]
    if rc not in (0,) or not lines:
        raise SystemExit(f"juicer-augment {args[0]} failed (rc {rc}): {out.getvalue()[-2000:]}")
    return json.loads(lines[-1])


def make_checkpoint(dataset: Path, out: Path, policy_type: str) -> Path:
    """An untrained policy for the dataset's features, saved as lerobot-train saves `pretrained_model`."""
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata
    from lerobot.policies.factory import make_policy, make_policy_config, make_pre_post_processors

    import lerobot_juicer.policies  # noqa: F401

    cfg = make_policy_config(policy_type, device="cpu", pretrained_backbone_weights=None, push_to_hub=False)
    meta = LeRobotDatasetMetadata("local/bench", root=dataset)
    policy = make_policy(cfg, ds_meta=meta)
    pre, post = make_pre_post_processors(cfg, dataset_stats=meta.stats)
    policy.save_pretrained(out)
    pre.save_pretrained(out)
    post.save_pretrained(out)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--trajectories", type=int, default=10, help="accepted backward trajectories to produce")
    p.add_argument("--demos", type=int, default=2, help="scripted demos to record when --dataset-root is not given")
    p.add_argument("--dataset-root", default=None, help="existing demo dataset (from `juicer-augment demos`)")
    p.add_argument("--obs-type", default="state", choices=["state", "pixels_state"])
    p.add_argument("--image-height", type=int, default=240)
    p.add_argument("--image-width", type=int, default=320)
    p.add_argument("--num-workers", type=int, default=1, help="backward workers")
    p.add_argument("--harvest-episodes", type=int, default=4)
    p.add_argument("--harvest-length", type=int, default=100)
    p.add_argument("--num-envs", type=int, default=1, help="harvest vector envs")
    p.add_argument("--policy-type", default="juicer_mlp", choices=["juicer_mlp", "juicer_diffusion"])
    p.add_argument("--skip-harvest", action="store_true")
    args = p.parse_args(argv)

    import lerobot_juicer  # noqa: F401

    px = ["--image-height", str(args.image_height), "--image-width", str(args.image_width)] \
        if args.obs_type != "state" else []
    with tempfile.TemporaryDirectory(prefix="juicer-augment-bench-") as tmp:
        tmp = Path(tmp)
        demos = Path(args.dataset_root) if args.dataset_root else tmp / "demos"
        if not args.dataset_root:
            _cli(["demos", "--task", "one_leg", "--num-episodes", str(args.demos), "--obs-type", args.obs_type,
                  *px, "--repo-id", "local/bench_demos", "--root", str(demos)])
        bw = _cli(["backward", "--dataset-repo-id", "local/bench_demos", "--dataset-root", str(demos),
                   "--num-trajectories", str(args.trajectories), "--repo-id", "local/bench_backward",
                   "--root", str(tmp / "backward"), "--num-workers", str(args.num_workers)])
        result = {
            "task": "one_leg", "obs_type": args.obs_type,
            "image_size": [args.image_height, args.image_width] if args.obs_type != "state" else None,
            "accepted_per_min": bw["accepted_per_min"], "candidates_per_min": bw["candidates_per_min"],
            "acceptance_rate": bw["acceptance_rate"], "backward_trajectories": bw["episodes"],
            "backward_candidates": bw["tried"], "backward_frames": bw["frames"], "backward_wall_s": bw["wall_s"],
            "backward_workers": args.num_workers,
        }
        if not args.skip_harvest:
            ckpt = make_checkpoint(demos, tmp / "policy", args.policy_type)
            hv = _cli(["harvest", f"--policy.path={ckpt}", "--task", "one_leg",
                       "--num-episodes", str(args.harvest_episodes), "--episode-length", str(args.harvest_length),
                       "--keep", "all", "--num-envs", str(args.num_envs), "--repo-id", "local/bench_harvest",
                       "--root", str(tmp / "harvest"), "--obs-type", args.obs_type, *px])
            result.update({"harvest_env_steps_per_s": hv["env_steps_per_s"], "harvest_env_steps": hv["env_steps"],
                           "harvest_wall_s": hv["wall_s"], "harvest_num_envs": args.num_envs,
                           "harvest_policy": args.policy_type + " (untrained)"})
    result.update({"cpu_count": os.cpu_count(), "load_avg_1m": round(os.getloadavg()[0], 2),
                   "time": time.strftime("%Y-%m-%dT%H:%M:%S")})
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
