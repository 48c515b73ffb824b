"""`juicer-augment demos`: scripted-expert demonstrations written as a LeRobotDataset v3 (DESIGN.md §3).

    juicer-augment demos --task one_leg --num-episodes 50 --randomness low --obs-type pixels_state \\
        --repo-id local/one_leg_scripted [--root DIR] [--num-workers N] [--keep success|all] [--seed S] \\
        [--resume] [--push-to-hub] [--private]

Seeds `S, S+1, ...` are tried in order (each worker takes the lowest untried one) until `--num-episodes`
episodes are kept; the dataset holds the first N kept seeds in seed order, whatever the number of workers.
Every episode is recorded into its own shard and only complete shards are merged into `--root`
(see `shards.py`), so Ctrl-C or a kill leaves a dataset of complete episodes, and `--resume` goes on from
where the run stopped without repeating a seed.
"""

from __future__ import annotations

import argparse
import json
import shutil
import signal
import sys
import time
from pathlib import Path

NAME = "demos"
CONFIG_KEYS = ("task", "randomness", "obs_type", "image_height", "image_width", "episode_length", "noise", "keep",
               "seed", "source", "vcodec", "crf")
SIDECAR_FORMAT = "juicer-augment demos"


# --- the per-worker job --------------------------------------------------------------------------------------------


def make_demo_job(cfg: dict):
    """Build the env and expert once (per worker); return `job(seed) -> result`. Runs in worker processes."""
    import gymnasium as gym

    import lerobot_juicer  # noqa: F401  (registers the gym ids)
    from lerobot_juicer.augment.features import env_features
    from lerobot_juicer.augment.shards import WorkDir
    from lerobot_juicer.augment.writer import EpisodeShardWriter
    from lerobot_juicer.envs import GYM_IDS
    from lerobot_juicer.envs.expert import make_expert, run_episode

    _quiet_hf()
    env = gym.make(GYM_IDS[cfg["task"]], obs_type=cfg["obs_type"], randomness=cfg["randomness"],
                   image_height=cfg["image_height"], image_width=cfg["image_width"],
                   episode_length=cfg["episode_length"])
    u = env.unwrapped
    expert = make_expert(cfg["task"], noise=cfg["noise"])
    features = env_features(env)
    work = WorkDir(Path(cfg["root"]))

    def job(seed: int) -> dict:
        t0 = time.perf_counter()
        with EpisodeShardWriter(work.tmp, work.shard(seed), cfg["repo_id"], features, u.task_description, seed,
                                source=cfg["source"], vcodec=cfg["vcodec"], crf=cfg["crf"],
                                encoding=cfg.get("encoding", "streaming")) as writer:
            def on_step(obs, action, bottleneck, info):
                writer.add(obs, action, u.get_state(), bottleneck)

            r = run_episode(env, expert, seed, on_step=on_step)
            kept = cfg["keep"] == "all" or r["success"]
            result = {"seed": int(seed), "success": r["success"], "frames": writer.n,
                      "bottleneck_frames": writer.bottlenecks, "physics_unstable": r["physics_unstable"]}
            if kept:
                writer.commit(r["success"], {"physics_unstable": r["physics_unstable"]})
            else:
                writer.discard()
                work.write_rejected(seed, result)
        return {**result, "kept": kept, "wall_s": round(time.perf_counter() - t0, 3)}

    return job


def _quiet_hf() -> None:
    """`datasets` draws a progress bar for every episode it converts; ours is the one that matters."""
    import datasets

    datasets.disable_progress_bars()


# --- CLI ------------------------------------------------------------------------------------------------------------


def _positive(name):
    def parse(text):
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be an integer, got {text!r}")
        if v <= 0:
            raise argparse.ArgumentTypeError(f"{name} must be positive, got {v}")
        return v
    return parse


def add_parser(sub) -> argparse.ArgumentParser:
    from lerobot_juicer.envs import GYM_IDS

    p = sub.add_parser(NAME, help="record scripted-expert demonstrations into a LeRobotDataset",
                       description=__doc__.split("\n\n")[0] + " Writes observation.images.{front,wrist} (video), "
                       "observation.state, observation.environment_state, action, bottleneck, source, sim_state, "
                       "seed, episode_success and the task string; see docs/datasets.md.",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--task", default="one_leg", choices=sorted(GYM_IDS), help="furniture task")
    p.add_argument("--num-episodes", type=_positive("--num-episodes"), required=True,
                   help="episodes the dataset ends up with (kept ones)")
    p.add_argument("--randomness", default="low", choices=["low", "med", "high"], help="initial-pose randomness")
    p.add_argument("--obs-type", default="pixels_state", choices=["pixels_state", "pixels_agent_pos", "state"],
                   help="what is recorded; `state` leaves the cameras out, `pixels_agent_pos` the part poses")
    p.add_argument("--repo-id", required=True, help="dataset name '<user_or_org>/<name>' (the Hub repo with --push-to-hub)")
    p.add_argument("--root", default=None, help="dataset directory (default: $HF_LEROBOT_HOME/REPO_ID)")
    p.add_argument("--num-workers", type=_positive("--num-workers"), default=1,
                   help="recording processes (one env each); the result does not depend on it")
    p.add_argument("--keep", default="success", choices=["success", "all"],
                   help="keep only successful episodes, or all (failures flagged by episode_success=False)")
    p.add_argument("--seed", type=int, default=0, help="first seed; seeds SEED, SEED+1, ... are tried in order")
    p.add_argument("--resume", action="store_true", help="continue an existing or interrupted dataset at --root")
    p.add_argument("--push-to-hub", action="store_true", help="push the finished dataset to the Hub as --repo-id")
    p.add_argument("--private", action="store_true", help="with --push-to-hub: create a private repo")
    p.add_argument("--image-height", type=_positive("--image-height"), default=240)
    p.add_argument("--image-width", type=_positive("--image-width"), default=320)
    p.add_argument("--episode-length", type=_positive("--episode-length"), default=None,
                   help="step limit per episode (default: the task's, 1000 for one_leg)")
    p.add_argument("--noise", type=float, default=1.0, help="expert demonstration variation (0: none)")
    p.add_argument("--max-tries", type=_positive("--max-tries"), default=None,
                   help="give up after this many seeds in all (default: 3 * num-episodes + 10)")
    p.add_argument("--vcodec", default="h264", choices=["h264", "libsvtav1", "hevc"], help="camera video codec")
    p.add_argument("--crf", type=int, default=30, help="video quality (lower: better, bigger)")
    p.add_argument("--encoding", default="streaming", choices=["streaming", "png"],
                   help="streaming: encode frames in background threads while recording; png: upstream "
                        "lerobot-record's PNG files + encode at the end of each episode")
    p.add_argument("--publish-every", type=float, default=60.0,
                   help="seconds between merges of finished episodes into --root while recording (0: after every "
                        "episode; otherwise at least 5x the last merge's duration); the merge at the end, on Ctrl-C and on "
                        "errors always happens")
    p.set_defaults(run=run)
    return p


def _config(args) -> dict:
    return {"task": args.task, "randomness": args.randomness, "obs_type": args.obs_type,
            "image_height": args.image_height if args.obs_type != "state" else None,
            "image_width": args.image_width if args.obs_type != "state" else None,
            "episode_length": args.episode_length, "noise": float(args.noise), "keep": args.keep, "seed": args.seed,
            "source": "scripted", "vcodec": args.vcodec, "crf": args.crf}


def _check_compatible(existing: dict, now: dict, where: Path) -> None:
    diffs = [f"{k}: {existing.get(k)!r} there, {now.get(k)!r} now" for k in CONFIG_KEYS if existing.get(k) != now.get(k)]
    if diffs:
        raise _error(f"--resume with settings that differ from {where}: " + "; ".join(diffs)
                     + ". Use the same options, or another --root.")


def _error(msg: str):
    from lerobot_juicer.augment.shards import JuicerDataError

    return JuicerDataError(msg)


class _Terminated(KeyboardInterrupt):
    pass


def run(args) -> int:
    from lerobot_juicer.augment.pool import WorkerError

    try:
        return _run(args)
    except WorkerError as e:
        print(f"juicer-augment demos: error: {e}\nThe finished episodes are kept; fix the cause and run the same "
              "command with --resume.", file=sys.stderr)
        return 1


def _run(args) -> int:
    from lerobot.utils.constants import HF_LEROBOT_HOME
    from tqdm import tqdm

    from lerobot_juicer.augment import hub
    from lerobot_juicer.augment.pool import run_plan
    from lerobot_juicer.augment.shards import SeedPlan, WorkDir, dataset_exists, publish, read_sidecar
    from lerobot_juicer.augment.writer import write_json_atomic
    from lerobot_juicer.envs.expert import EXPERTS

    hub.check_repo_id(args.repo_id)
    _quiet_hf()
    if args.task not in EXPERTS:
        raise _error(f"--task {args.task}: no scripted expert for it yet (available: {sorted(EXPERTS)})")
    if args.private and not args.push_to_hub:
        raise _error("--private only makes sense with --push-to-hub")
    if args.noise < 0:
        raise _error(f"--noise must be >= 0, got {args.noise}")
    if args.obs_type != "state" and (args.image_height < 16 or args.image_width < 16
                                     or args.image_height % 2 or args.image_width % 2):
        raise _error(f"--image-height/--image-width must be even (yuv420p video) and at least 16, got "
                     f"{args.image_height}x{args.image_width}")
    root = Path(args.root).expanduser().absolute() if args.root else (HF_LEROBOT_HOME / args.repo_id).absolute()
    work = WorkDir(root)
    config = _config(args)
    target = args.num_episodes
    max_tries = args.max_tries or 3 * target + 10

    if not args.resume:
        if dataset_exists(root):
            sc = read_sidecar(root)
            n = len(sc["episodes"]) if sc else "?"
            raise _error(f"{root} already holds a dataset ({n} episodes). Pass --resume to continue it up to "
                         "--num-episodes, or choose another --root/--repo-id, or delete it. Nothing was written.")
        if root.exists():
            raise _error(f"{root} already exists (not a finished dataset). Choose another --root, or delete it.")
        if work.exists():
            raise _error(f"an interrupted run left {work.path}: pass --resume to continue it, or delete it.")

    work.lock()
    try:
        work.recover()
        sidecar = read_sidecar(root) if dataset_exists(root) else None
        if root.exists() and sidecar is None:
            raise _error(f"{root} exists but was not written by `juicer-augment demos` (no meta/juicer_demos.json); "
                         "choose another --root.")
        if sidecar is not None:
            _check_compatible(sidecar["config"], config, root)
        cfg_path = work.path / "config.json"
        if cfg_path.exists():
            _check_compatible(json.loads(cfg_path.read_text()), config, work.path)
        work.create()
        work.clean_tmp()
        write_json_atomic(cfg_path, config)

        published = list(sidecar["episodes"]) if sidecar else []
        done = {int(r["seed"]): dict(r) for r in (sidecar["tried"] if sidecar else [])}
        published_seeds = {int(r["seed"]) for r in published}
        for seed, r in work.scan().items():
            if seed in published_seeds:  # merged already (killed before its shard was removed)
                shutil.rmtree(work.shard(seed), ignore_errors=True)
                continue
            done.setdefault(seed, r)
        if len(published) >= target:
            print(f"juicer-augment demos: {root} already has {len(published)} episodes (>= --num-episodes "
                  f"{target}); nothing to record.", file=sys.stderr)
            plan = SeedPlan(args.seed, len(published), max_tries, done)
            return _finish(work, args, plan, time.perf_counter(), 0, status="done")

        plan = SeedPlan(args.seed, target, max_tries, done)
        t0 = time.perf_counter()
        frames_this_run = [0]
        state = {"published": published, "last": time.monotonic(), "merge_s": 0.0}

        def do_publish(force: bool = False) -> None:
            # ROOT's own sidecar says what ROOT holds (an interrupted publish may have landed or not).
            work.recover()
            sc_now = read_sidecar(root) if dataset_exists(root) else None
            pub = sc_now["episodes"] if sc_now else []
            state["published"] = pub
            kept = plan.kept_prefix()
            if [r["seed"] for r in kept[: len(pub)]] != [r["seed"] for r in pub]:
                raise _error(f"{root}'s episodes {[r['seed'] for r in pub]} are not the first kept seeds of this "
                             "run; was it written with other settings?")
            new = kept[len(pub):]
            if not new and not force:
                return
            # merging rewrites ROOT, which grows: keep it to a small share of the run
            interval = args.publish_every and max(args.publish_every, 5 * state["merge_s"])
            if not force and time.monotonic() - state["last"] < interval:
                return
            for r in pub:  # merged already; a kill may have left their shards behind
                shutil.rmtree(work.shard(r["seed"]), ignore_errors=True)
            sc = _sidecar(config, kept, plan, target, args.repo_id)
            t_merge = time.monotonic()
            publish(work, args.repo_id, sc, [work.shard(r["seed"]) for r in new])
            state["published"] = sc["episodes"]
            state["last"] = time.monotonic()
            state["merge_s"] = state["last"] - t_merge

        bar = tqdm(total=target, initial=min(plan.kept_anywhere(), target), unit="ep", desc=f"demos {args.task}",
                   file=sys.stderr, dynamic_ncols=True)

        def on_result(seed: int, r: dict) -> None:
            frames_this_run[0] += r.get("frames", 0)
            bar.n = min(plan.kept_anywhere(), target)
            ok = [x["success"] for s, x in plan.done.items() if s >= args.seed]
            bar.set_postfix(tried=plan.tried(), success=f"{sum(ok) / max(len(ok), 1):.0%}", refresh=False)
            bar.refresh()

        cfg = {**config, "root": str(root), "repo_id": args.repo_id, "image_height": args.image_height,
               "image_width": args.image_width, "encoding": args.encoding}
        old_term = signal.signal(signal.SIGTERM, _raise_terminated)
        status = "done"
        try:
            run_plan(plan, args.num_workers, "lerobot_juicer.augment.demos:make_demo_job", cfg, on_result,
                     poll=do_publish)
        except KeyboardInterrupt:
            status = "interrupted"
        except BaseException:
            status = "failed"
            bar.close()
            _safe_publish(do_publish)
            if not work.scan() and not dataset_exists(root):  # nothing recorded: leave nothing behind
                work.remove()
            raise
        finally:
            signal.signal(signal.SIGTERM, old_term)
            bar.close()
        if status == "done" and not plan.finished():
            status = "capped"
        if status == "interrupted":
            _safe_publish(do_publish)
        else:
            do_publish(force=True)
        return _finish(work, args, plan, t0, frames_this_run[0], status)
    finally:
        work.unlock()


def _raise_terminated(signum, frame):
    raise _Terminated()


def _safe_publish(do_publish) -> None:
    """Publish what is complete while handling an interrupt or error; a second Ctrl-C here aborts it
    (the work dir keeps everything, --resume merges it)."""
    try:
        do_publish(force=True)
    except BaseException as e:  # noqa: BLE001
        print(f"juicer-augment demos: could not merge the finished episodes ({type(e).__name__}: {e}); "
              "they are kept in the work dir, --resume merges them", file=sys.stderr)


def _sidecar(config: dict, kept: list[dict], plan, target: int, repo_id: str) -> dict:
    episodes = [{"episode_index": i, **{k: r[k] for k in ("seed", "success", "frames", "bottleneck_frames",
                                                           "physics_unstable") if k in r}}
                for i, r in enumerate(kept)]
    tried = [{k: r[k] for k in ("seed", "success", "frames", "bottleneck_frames", "physics_unstable", "kept") if k in r}
             for r in plan.sidecar_tried()]
    from lerobot_juicer import __version__

    return {"format": SIDECAR_FORMAT, "lerobot_juicer_version": __version__, "repo_id": repo_id, "config": config,
            "num_episodes_requested": target, "episodes": episodes, "tried": tried}


def _finish(work, args, plan, t0, frames_this_run, status) -> int:
    from lerobot_juicer.augment.shards import dataset_exists, read_sidecar

    root = work.root
    work.recover()
    published = read_sidecar(root)["episodes"] if dataset_exists(root) else []
    elapsed = time.perf_counter() - t0
    tried = [r for r in plan.resolved()]
    successes = sum(1 for r in tried if r["success"])
    summary = {
        "status": status, "root": str(root), "repo_id": args.repo_id, "episodes": len(published),
        "requested": args.num_episodes, "tried": len(tried), "successes": successes,
        "success_rate": round(successes / len(tried), 4) if tried else None,
        "frames": int(sum(r.get("frames", 0) for r in published)),
        "seeds": [min((r["seed"] for r in tried), default=None), max((r["seed"] for r in tried), default=None)],
        "wall_s": round(elapsed, 2), "frames_recorded_per_s": round(frames_this_run / elapsed, 2) if elapsed else None,
    }
    rate = f"{summary['success_rate']:.1%}" if tried else "n/a"
    print(f"juicer-augment demos: {status}: kept {summary['episodes']}/{args.num_episodes} episodes, tried "
          f"{summary['tried']} seeds (success rate {rate}), {summary['frames']} frames, {elapsed:.1f} s -> {root}",
          file=sys.stderr)
    if status in ("done", "capped"):
        work.remove()  # everything is in ROOT (episodes, and tried seeds in meta/juicer_demos.json)
    if status == "interrupted":
        print(f"juicer-augment demos: interrupted; {root} holds {len(published)} complete episodes. Run the same "
              "command with --resume to continue.", file=sys.stderr)
    if status == "capped":
        print(f"juicer-augment demos: error: only {len(published)} of {args.num_episodes} episodes were kept after "
              f"{summary['tried']} tries (seeds {summary['seeds'][0]}..{summary['seeds'][1]}, success rate {rate}). "
              f"{root} holds the kept ones. Raise --max-tries and --resume, use --keep all, or lower --randomness.",
              file=sys.stderr)
    push_url = None
    if status == "done" and args.push_to_hub:
        from lerobot_juicer.augment import hub

        push_url = hub.push_dataset(args.repo_id, root, private=args.private, tags=["lerobot-juicer", args.task,
                                                                                   "scripted"])
        print(f"juicer-augment demos: pushed to {push_url}", file=sys.stderr)
    summary["pushed"] = push_url
    print(json.dumps(summary))
    return {"done": 0, "capped": 1, "interrupted": 130}[status]
