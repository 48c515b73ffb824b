"""`juicer-augment harvest`: collect-and-infer -- record a policy's own rollouts in the env as a LeRobotDataset.

    juicer-augment harvest --policy.path=CKPT [--policy.path=CKPT2 ...] --task one_leg [--randomness low] \\
        --num-episodes N [--episode-length T] [--keep success|all] [--num-envs K] --repo-id OUT [--root DIR] \\
        [--seed S] [--obs-type auto|state|pixels_state|pixels_agent_pos] [--policy.device DEV] [--resume] \\
        [--summary PATH] [--push-to-hub] [--private]

Every checkpoint (ours or upstream LeRobot's, a directory or a Hub repo id, loaded as `lerobot-eval` loads it)
runs N episodes with env seeds S, S+1, ..., S+N-1 (the same seeds for each checkpoint, as lerobot-eval's),
K envs at a time in a LeRobot vector env (async for K > 1). Each episode is recorded with the demos' features
(`source` = `rollout`, `seed` = its env seed, the raw camera images, `sim_state`); a successful episode ends at
the step that succeeds. With `--keep success` (default, as JUICER) only the successful episodes are kept,
with `--keep all` every one (`episode_success` tells them apart). The success rate and counts, per checkpoint
and overall, go to a JSON summary next to the dataset (`ROOT.harvest_summary.json`, also written when nothing
succeeded and no dataset exists) and into `meta/juicer_harvest.json`. With `--obs-type auto` the recording
has cameras (at the policy's image size) if a policy uses images, else it is state-only. Episodes are keyed
by checkpoint and seed; Ctrl-C or a kill leaves complete episodes, `--resume` finishes the rest.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

NAME = "harvest"
SIDECAR_NAME = "juicer_harvest.json"
SIDECAR_FORMAT = "juicer-augment harvest"


def _error(msg: str):
    from lerobot_juicer.augment.shards import JuicerDataError

    return JuicerDataError(msg)


def summary_path(root: Path) -> Path:
    return Path(root).parent / f"{Path(root).name}.harvest_summary.json"


# --- policies ---------------------------------------------------------------------------------------------------


def _normalise_path(spec: str) -> str:
    p = Path(spec).expanduser()
    return str(p.absolute()) if p.exists() else spec


def load_policy_config(spec: str):
    """The checkpoint's PreTrainedConfig (a directory with config.json, or a Hub repo id)."""
    from lerobot.configs.policies import PreTrainedConfig

    p = Path(spec).expanduser()
    if p.exists():
        if not (p / "config.json").exists():
            hint = " (use its pretrained_model/ folder)" if (p / "pretrained_model" / "config.json").exists() else ""
            raise _error(f"--policy.path {spec}: {p} has no config.json{hint}")
    elif spec.startswith((".", "/", "~")) or spec.count("/") != 1:
        raise _error(f"--policy.path {spec}: no such checkpoint directory")
    try:
        cfg = PreTrainedConfig.from_pretrained(str(p) if p.exists() else spec)
    except Exception as e:  # noqa: BLE001
        raise _error(f"--policy.path {spec}: could not load its config ({type(e).__name__}: {str(e)[:300]})") from e
    cfg.pretrained_path = p.absolute() if p.exists() else spec
    return cfg


def needs(cfg) -> tuple[set[str], tuple[int, int] | None]:
    """(the observation keys a policy reads, its image (H, W) or None)."""
    from lerobot.configs.types import FeatureType

    keys, size = set(), None
    for key, ft in (cfg.input_features or {}).items():
        keys.add(key)
        if ft.type is FeatureType.VISUAL:
            size = (int(ft.shape[-2]), int(ft.shape[-1]))
    return keys, size


def choose_obs(cfgs: list, specs: list[str], obs_type: str, height: int | None, width: int | None):
    """The env's obs_type and image size for recording: what every policy needs (see the module doc)."""
    sizes = {}
    uses_images = False
    for spec, cfg in zip(specs, cfgs):
        keys, size = needs(cfg)
        if size is not None:
            uses_images = True
            sizes[spec] = size
    if len(set(sizes.values())) > 1:
        raise _error(f"--policy.path: the checkpoints expect different image sizes: {sizes}; harvest them "
                     "separately (or give --image-height/--image-width)")
    if obs_type == "auto":
        obs_type = "pixels_state" if uses_images else "state"
    if obs_type != "state":
        size = next(iter(sizes.values()), (240, 320))
        height, width = height or size[0], width or size[1]
    else:
        height = width = None
    provided = {"observation.state"}
    if obs_type != "state":
        provided |= {"observation.images.front", "observation.images.wrist"}
    if obs_type != "pixels_agent_pos":
        provided.add("observation.environment_state")
    for spec, cfg in zip(specs, cfgs):
        missing = sorted(needs(cfg)[0] - provided)
        if missing:
            raise _error(f"--policy.path {spec}: the policy reads {missing}, which the env does not give with "
                         f"--obs-type {obs_type} (it gives {sorted(provided)})")
    return obs_type, height, width


class LoadedPolicy:
    """A checkpoint with its processors, built as lerobot-eval builds them."""

    def __init__(self, cfg, env_cfg, device: str | None):
        import torch
        from lerobot.envs.factory import make_env_pre_post_processors
        from lerobot.policies.factory import make_policy, make_pre_post_processors

        if device:
            cfg.device = device
        elif getattr(cfg, "device", None) == "cuda" and not torch.cuda.is_available():
            cfg.device = "cpu"
        self.policy = make_policy(cfg=cfg, env_cfg=env_cfg)
        self.policy.eval()
        overrides = {"device_processor": {"device": str(self.policy.config.device)},
                     "rename_observations_processor": {"rename_map": {}}}
        self.pre, self.post = make_pre_post_processors(policy_cfg=cfg, pretrained_path=cfg.pretrained_path,
                                                       preprocessor_overrides=overrides)
        self.env_pre, self.env_post = make_env_pre_post_processors(env_cfg=env_cfg, policy_cfg=cfg)

    def reset(self) -> None:
        self.policy.reset()

    def act(self, raw_obs: dict, task: str, n: int):
        import torch
        from lerobot.envs.utils import preprocess_observation
        from lerobot.utils.constants import ACTION

        obs = preprocess_observation(raw_obs)
        obs["task"] = [task] * n
        obs = self.pre(self.env_pre(obs))
        with torch.inference_mode():
            action = self.policy.select_action(obs)
        action = self.env_post({ACTION: self.post(action)})[ACTION]
        out = action.to("cpu").numpy()
        if out.ndim != 2:
            raise RuntimeError(f"the policy returned actions of shape {tuple(out.shape)}, expected (batch, dim)")
        return out


# --- rollouts ---------------------------------------------------------------------------------------------------


def _obs_i(obs: dict, i: int) -> dict:
    out = {}
    for k, v in obs.items():
        out[k] = {c: a[i] for c, a in v.items()} if isinstance(v, dict) else v[i]
    return out


def run_batch(vec, lp: LoadedPolicy, keys: list[int], seeds: list[int], max_steps: int, task: str,
              make_writer, on_step=None) -> list[dict]:
    """Roll out `len(keys)` episodes (the vector env may have more envs: their steps are not recorded).
    `make_writer(key, seed)` returns an EpisodeShardWriter. Returns one result per key (the writers are left
    open: the caller commits or discards them)."""
    import numpy as np

    n_envs = vec.num_envs
    active = len(keys)
    env_seeds = list(seeds) + [int(seeds[-1]) + 1 + j for j in range(n_envs - active)]
    lp.reset()
    obs, _ = vec.reset(seed=env_seeds)
    writers = [make_writer(k, s) for k, s in zip(keys, seeds)]
    done = np.zeros(n_envs, dtype=bool)
    done[active:] = True
    success = np.zeros(n_envs, dtype=bool)
    steps = 0
    try:
        for _ in range(max_steps):
            states = vec.call("get_state")
            action = lp.act(obs, task, n_envs)
            for i in np.nonzero(~done)[0]:
                writers[i].add(_obs_i(obs, i), action[i], states[i], False)
            obs, _, terminated, truncated, info = vec.step(action)
            live = int((~done).sum())
            steps += live
            final = info.get("final_info") if isinstance(info, dict) else None
            for i in np.nonzero(~done)[0]:
                if terminated[i] or truncated[i]:
                    done[i] = True
                    ok = bool(terminated[i])
                    if isinstance(final, dict) and "is_success" in final:
                        ok = ok and bool(np.asarray(final["is_success"])[i])
                    success[i] = ok
            if on_step is not None:
                on_step(live)
            if done.all():
                break
    except BaseException:
        for w in writers:
            w.discard()
        raise
    return [{"writer": writers[i], "success": bool(success[i]), "frames": writers[i].n} for i in range(active)]


# --- CLI --------------------------------------------------------------------------------------------------------


def add_parser(sub) -> argparse.ArgumentParser:
    from lerobot_juicer.augment.demos import _positive
    from lerobot_juicer.envs import GYM_IDS

    p = sub.add_parser(NAME, help="collect-and-infer: record a policy's rollouts (successful ones by default)",
                       description=" ".join(__doc__.split("\n\n")[2].split()),
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--policy.path", dest="policy_paths", action="extend", nargs="+", required=True,
                   metavar="CKPT", help="checkpoint(s): a pretrained_model directory or a Hub repo id; repeat "
                                        "the flag or list several")
    p.add_argument("--policy.device", dest="policy_device", default=None,
                   help="torch device (default: the checkpoint's, cpu if that one is unavailable)")
    p.add_argument("--task", default="one_leg", choices=sorted(GYM_IDS), help="furniture task")
    p.add_argument("--randomness", default="low", choices=["low", "med", "high"], help="initial-pose randomness")
    p.add_argument("--num-episodes", type=_positive("--num-episodes"), required=True,
                   help="rollouts per checkpoint")
    p.add_argument("--episode-length", type=_positive("--episode-length"), default=None,
                   help="step limit per episode (default: the task's, 1000 for one_leg)")
    p.add_argument("--keep", default="success", choices=["success", "all"], help="which rollouts are kept")
    p.add_argument("--num-envs", type=_positive("--num-envs"), default=1,
                   help="envs stepped together (AsyncVectorEnv processes for K > 1)")
    p.add_argument("--repo-id", required=True, help="output dataset name '<user_or_org>/<name>'")
    p.add_argument("--root", default=None, help="output directory (default: $HF_LEROBOT_HOME/REPO_ID)")
    p.add_argument("--seed", type=int, default=1000, help="env seed of each checkpoint's first episode "
                                                          "(lerobot-eval's default)")
    p.add_argument("--obs-type", default="auto", choices=["auto", "state", "pixels_state", "pixels_agent_pos"],
                   help="what is recorded (auto: cameras if a policy uses images, plus the part poses)")
    p.add_argument("--image-height", type=_positive("--image-height"), default=None,
                   help="camera height (default: the policy's)")
    p.add_argument("--image-width", type=_positive("--image-width"), default=None,
                   help="camera width (default: the policy's)")
    p.add_argument("--summary", default=None, help="summary JSON path (default: ROOT.harvest_summary.json)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted harvest at --root")
    p.add_argument("--push-to-hub", action="store_true", help="push the finished dataset to the Hub as --repo-id")
    p.add_argument("--private", action="store_true", help="with --push-to-hub: create a private repo")
    p.add_argument("--vcodec", default="h264", choices=["h264", "libsvtav1", "hevc"], help="camera video codec")
    p.add_argument("--crf", type=int, default=30, help="video quality (lower: better, bigger)")
    p.add_argument("--encoding", default="streaming", choices=["streaming", "png"], help="as for `demos`")
    p.add_argument("--publish-every", type=float, default=60.0,
                   help="seconds between merges of finished episodes into --root (0: after each batch)")
    p.set_defaults(run=run)  # JuicerDataError -> exit 2: handled once in cli.main
    return p


def per_policy(results: list[dict], paths: list[str], n: int) -> list[dict]:
    rows = []
    for p, path in enumerate(paths):
        rs = [r for r in results if int(r["policy"]) == p]
        succ = sum(bool(r["success"]) for r in rs)
        lengths = [r["frames"] for r in rs if r["success"]]
        rows.append({"policy": p, "path": path, "episodes": len(rs), "requested": n, "successes": succ,
                     "success_rate": round(succ / len(rs), 4) if rs else None,
                     "kept": sum(bool(r["kept"]) for r in rs),
                     "mean_success_length": round(sum(lengths) / len(lengths), 1) if lengths else None})
    return rows


def run(args) -> int:
    import gymnasium as gym
    from lerobot.envs.factory import make_env
    from lerobot.utils.import_utils import register_third_party_plugins
    from tqdm import tqdm

    import lerobot_juicer.policies  # noqa: F401  (our policy types)
    from lerobot_juicer import __version__
    from lerobot_juicer.augment import hub
    from lerobot_juicer.augment.demos import _quiet_hf
    from lerobot_juicer.augment.features import env_features
    from lerobot_juicer.augment.runs import KeyedRun, output_root
    from lerobot_juicer.augment.shards import SeedPlan
    from lerobot_juicer.augment.writer import EpisodeShardWriter, write_json_atomic
    from lerobot_juicer.envs import GYM_IDS, JuicerEnvConfig

    hub.check_repo_id(args.repo_id)
    _quiet_hf()
    if args.private and not args.push_to_hub:
        raise _error("--private only makes sense with --push-to-hub")
    if args.crf < 0:
        raise _error(f"--crf must be >= 0, got {args.crf}")
    for h in (args.image_height, args.image_width):
        if h is not None and h < 16:
            raise _error(f"image size must be at least 16x16, got {args.image_height}x{args.image_width}")
    register_third_party_plugins()
    paths = [_normalise_path(s) for s in args.policy_paths]
    if len(set(paths)) != len(paths):
        raise _error(f"--policy.path: a checkpoint is given twice: {paths}")
    cfgs = [load_policy_config(s) for s in paths]
    obs_type, height, width = choose_obs(cfgs, paths, args.obs_type, args.image_height, args.image_width)
    try:
        env_cfg = JuicerEnvConfig(task=args.task, randomness=args.randomness, obs_type=obs_type,
                                  image_height=height or 240, image_width=width or 320,
                                  episode_length=args.episode_length)
    except (ValueError, NotImplementedError) as e:
        raise _error(f"--task {args.task}: {e}") from None
    probe = gym.make(GYM_IDS[args.task], obs_type=obs_type, image_height=height or 240, image_width=width or 320,
                     episode_length=args.episode_length)
    features, task_description = env_features(probe), probe.unwrapped.task_description
    max_steps = int(probe.unwrapped._max_episode_steps)
    probe.close()

    root = output_root(args.root, args.repo_id)
    n, n_pol = args.num_episodes, len(paths)
    config = {"policies": paths, "task": args.task, "randomness": args.randomness, "obs_type": obs_type,
              "image_height": height, "image_width": width, "episode_length": max_steps, "keep": args.keep,
              "seed": args.seed, "num_episodes": n, "vcodec": args.vcodec if obs_type != "state" else None,
              "crf": args.crf if obs_type != "state" else None}
    total = n * n_pol
    run_ = KeyedRun(NAME, root, args.repo_id, config, SIDECAR_NAME, "rollout", args.resume, args.publish_every)
    done = run_.open()
    plan = SeedPlan(0, total, total, done)
    counters = {"env_steps": 0, "episodes": 0}
    t0 = time.perf_counter()
    status = "done"

    def make_sidecar(episodes, tried):
        return {"format": SIDECAR_FORMAT, "lerobot_juicer_version": __version__, "repo_id": args.repo_id,
                "config": config, "per_policy": per_policy(list(plan.done.values()), paths, n),
                "episodes": episodes, "tried": tried}

    try:
        bar = tqdm(total=total, initial=plan.tried(), unit="ep", desc=f"harvest {args.task}", file=sys.stderr,
                   dynamic_ncols=True)

        def work_fn():
            vec = None
            try:
                for p, (spec, cfg) in enumerate(zip(paths, cfgs)):
                    pending = [g for g in range(p * n, (p + 1) * n) if g not in plan.done]
                    if not pending:
                        continue
                    lp = LoadedPolicy(cfg, env_cfg, args.policy_device)
                    if vec is None:
                        k = min(args.num_envs, max(len([g for g in range(total) if g not in plan.done]), 1))
                        vec = make_env(env_cfg, n_envs=k, use_async_envs=k > 1)[env_cfg.type][0]
                    for b in range(0, len(pending), vec.num_envs):
                        keys = pending[b: b + vec.num_envs]
                        for g in keys:
                            plan.start(g)

                        def make_writer(g, s):
                            return EpisodeShardWriter(run_.work.tmp, run_.work.shard(g), args.repo_id, features,
                                                      task_description, g, source="rollout", vcodec=args.vcodec,
                                                      crf=args.crf, encoding=args.encoding,
                                                      episode_columns={"seed": s})

                        def on_step(live):
                            counters["env_steps"] += live

                        try:
                            outs = run_batch(vec, lp, keys, [args.seed + g % n for g in keys], max_steps,
                                             task_description, make_writer, on_step)
                        except BaseException:
                            for g in keys:
                                plan.abandon(g)
                            raise
                        for g, o in zip(keys, outs):
                            w = o.pop("writer")
                            kept = args.keep == "all" or o["success"]
                            info = {"policy": p, "policy_path": spec, "env_seed": args.seed + g % n}
                            r = {"seed": g, "success": o["success"], "frames": o["frames"], "bottleneck_frames": 0,
                                 **info}
                            if kept:
                                w.commit(o["success"], info)
                            else:
                                w.discard()
                                run_.work.write_rejected(g, r)
                            plan.finish(g, {**r, "kept": kept})
                            counters["episodes"] += 1
                        bar.n = plan.tried()
                        res = [r for r in plan.done.values()]
                        bar.set_postfix(success=f"{sum(r['success'] for r in res) / max(len(res), 1):.0%}",
                                        refresh=False)
                        bar.refresh()
                        run_.publish(plan, make_sidecar)
                    del lp
            finally:
                if vec is not None:
                    vec.close()

        try:
            status = run_.drive(plan, make_sidecar, work_fn)
        finally:
            bar.close()
        if status == "capped" and plan.tried() >= total:
            status = "done"  # every rollout ran; not all were kept
        published = run_.finish(status)
    except BaseException:
        run_.close()
        raise
    elapsed = time.perf_counter() - t0
    results = list(plan.done.values())
    succ = sum(bool(r["success"]) for r in results)
    summary = {
        "status": status, "root": str(root), "repo_id": args.repo_id, "keep": args.keep,
        "episodes": len(published), "frames": int(sum(e.get("frames", 0) for e in published)),
        "rollouts": len(results), "requested": total, "successes": succ,
        "success_rate": round(succ / len(results), 4) if results else None,
        "per_policy": per_policy(results, paths, n), "wall_s": round(elapsed, 2),
        "env_steps": counters["env_steps"],
        "env_steps_per_s": round(counters["env_steps"] / elapsed, 2) if elapsed > 0 else None,
        "num_envs": args.num_envs, "obs_type": obs_type, "image_size": [height, width] if height else None,
        "dataset_written": bool(published),
    }
    spath = Path(args.summary).expanduser().absolute() if args.summary else summary_path(root)
    spath.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(spath, summary)
    rate = f"{summary['success_rate']:.1%}" if results else "n/a"
    for row in summary["per_policy"]:
        print(f"juicer-augment harvest: policy {row['path']}: {row['successes']}/{row['episodes']} successes",
              file=sys.stderr)
    print(f"juicer-augment harvest: {status}: {len(results)}/{total} rollouts, success rate {rate}, kept "
          f"{len(published)} episodes ({summary['frames']} frames), {elapsed:.1f} s -> {root}; summary {spath}",
          file=sys.stderr)
    summary["summary_path"] = str(spath)
    summary["pushed"] = None
    if status == "done" and not published:
        print("juicer-augment harvest: error: no rollout was kept (no success with --keep success), so no dataset "
              f"was written at {root}; see {spath}", file=sys.stderr)
        print(json.dumps(summary))
        return 1
    if status == "done" and args.push_to_hub:
        summary["pushed"] = hub.push_dataset(args.repo_id, root, private=args.private,
                                             tags=["lerobot-juicer", "juicer-harvest", "rollout", args.task])
        print(f"juicer-augment harvest: pushed to {summary['pushed']}", file=sys.stderr)
    print(json.dumps(summary))
    return {"done": 0, "interrupted": 130}.get(status, 1)
