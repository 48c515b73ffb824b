"""`juicer-augment backward`: backward trajectory augmentation (JUICER Algorithm 1) from a demo LeRobotDataset.

    juicer-augment backward --dataset-repo-id ID [--dataset-root DIR] --num-trajectories N --repo-id OUT \\
        [--root DIR] [--num-workers K] [--resume] [--push-to-hub] [--private] [--seed S] [--max-candidates M] \\
        [--radius MIN MAX] [--cone-deg MIN MAX] [--rot-deg D] [--max-lifts L] [--check-offset C] [--pos-tol M] ...

Candidates 0, 1, 2, ... are tried until N are accepted (or --max-candidates were tried). Candidate k picks a
demo uniformly and one of its bottleneck frames with probability proportional to 1 / (1 + accepted so far at
that bottleneck ordinal) -- counting the candidates before k - 16, so that the choice, and with the candidate's
own random stream (seed S, k) the whole dataset, are the same for any number of workers (up to 16 busy) and
any kill / --resume history. Kept trajectories are episodes with the demos' features (the cameras rendered at
the demos' size, `sim_state`, `bottleneck` on the frame where the way back reaches the bottleneck,
`source` = `augmentation`, `seed` = the origin demo's seed, `origin_episode` / `origin_frame` = the demo
episode and its bottleneck frame). The dataset holds the first N accepted candidates in candidate order;
`meta/juicer_backward.json` lists them and every candidate tried (origin, distances, errors at the check).
Episodes from `source` = `augmentation` in the input are not used as origins.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict
from pathlib import Path

NAME = "backward"
SIDECAR_NAME = "juicer_backward.json"
SIDECAR_FORMAT = "juicer-augment backward"
LAG = 16  # candidate k's bottleneck weights count the results of candidates < k - LAG
BIG_EPISODE = 10 ** 9  # the envs never truncate on their own within a candidate


def _error(msg: str):
    from lerobot_juicer.augment.shards import JuicerDataError

    return JuicerDataError(msg)


# --- reading the demos ----------------------------------------------------------------------------------------


def task_of(meta, flag: str) -> str:
    """The juicer task whose description is the dataset's task string."""
    from lerobot_juicer.envs import GYM_IDS
    from lerobot_juicer.envs.furniture import make_task

    names = set() if meta.tasks is None else {str(t) for t in meta.tasks.index}
    descriptions = {}
    for task in GYM_IDS:
        try:
            descriptions[make_task(task).task_description] = task
        except Exception:  # noqa: BLE001  (tasks that are not built yet)
            continue
    found = {descriptions[n] for n in names if n in descriptions}
    if len(found) != 1:
        raise _error(f"{flag}: the dataset's task {sorted(names)} is not one juicer task "
                     f"(known: {sorted(descriptions.values())})")
    return found.pop()


def obs_settings(features: dict) -> tuple[str, int | None, int | None]:
    """(obs_type, image_height, image_width) that reproduce a dataset's observation features."""
    cams = [k for k, f in features.items() if f["dtype"] in ("video", "image")]
    if not cams:
        return "state", None, None
    h, w = tuple(features[cams[0]]["shape"])[:2]
    return ("pixels_state" if "observation.environment_state" in features else "pixels_agent_pos"), int(h), int(w)


def demo_bottlenecks(root: Path, episodes: list[int] | None) -> tuple[dict[int, list[int]], dict[int, int], dict]:
    """({episode: bottleneck frames}, {episode: seed}, notes) over the dataset's eligible episodes."""
    import pyarrow.parquet as pq

    frames: dict[int, list[int]] = {}
    seeds: dict[int, int] = {}
    sources: dict[int, str] = {}
    for path in sorted((Path(root) / "data").glob("*/*.parquet")):
        cols = [c for c in ("episode_index", "frame_index", "bottleneck", "source", "seed")
                if c in pq.read_schema(path).names]
        t = pq.read_table(path, columns=cols).to_pydict()
        for i, ep in enumerate(t["episode_index"]):
            ep = int(ep)
            frames.setdefault(ep, [])
            b = t["bottleneck"][i]
            if (b[0] if isinstance(b, list) else b):
                frames[ep].append(int(t["frame_index"][i]))
            if "source" in t:
                sources.setdefault(ep, str(t["source"][i]))
            if "seed" in t:
                s = t["seed"][i]
                seeds.setdefault(ep, int(s[0] if isinstance(s, list) else s))
    all_eps = sorted(frames)
    if episodes is not None:
        bad = sorted(set(episodes) - set(all_eps))
        if bad:
            raise _error(f"--episodes {bad}: not in the dataset (it has episodes 0..{len(all_eps) - 1})")
        all_eps = sorted(set(episodes))
    skipped_aug = [e for e in all_eps if sources.get(e) == "augmentation"]
    without = [e for e in all_eps if not frames[e] and e not in skipped_aug]
    eligible = {e: sorted(frames[e]) for e in all_eps if frames[e] and e not in skipped_aug}
    return eligible, {e: seeds.get(e, -1) for e in eligible}, {"without_bottleneck": without,
                                                               "augmentation_skipped": skipped_aug}


# --- the plan: which bottleneck each candidate uses -----------------------------------------------------------


def pick_for(k: int, seed: int, bottlenecks: dict[int, list[int]], done: dict[int, dict]) -> dict:
    """Candidate k's origin, from the accepted counts per bottleneck ordinal of candidates < k - LAG."""
    import numpy as np

    from lerobot_juicer.augment.backward import pick_origin

    successes: dict[int, int] = {}
    for j, r in done.items():
        if j < k - LAG and r.get("kept"):
            successes[int(r["ordinal"])] = successes.get(int(r["ordinal"]), 0) + 1
    episode, frame, ordinal = pick_origin(bottlenecks, successes, np.random.default_rng([seed, k, 1]))
    return {"candidate": k, "episode": episode, "frame": frame, "ordinal": ordinal}


def _picks_dir(root: Path) -> Path:
    from lerobot_juicer.augment.shards import work_dir_for

    return work_dir_for(root) / "picks"


def make_plan(target: int, max_tries: int, done: dict, seed: int, bottlenecks, root: Path):
    from lerobot_juicer.augment.shards import SeedPlan
    from lerobot_juicer.augment.writer import write_json_atomic

    class BackwardPlan(SeedPlan):
        """SeedPlan over candidate indices that writes each candidate's origin before it is dispatched and
        waits (dispatches nothing) while a candidate below k - LAG is unresolved."""

        def next_seed(self):
            k = super().next_seed()
            if k is not None and self.frontier() < k - LAG:
                return None
            return k

        def start(self, k: int) -> None:
            pick = pick_for(k, seed, bottlenecks, self.done)
            write_json_atomic(_picks_dir(root) / f"cand-{k:09d}.json", pick)
            super().start(k)

    return BackwardPlan(0, target, max_tries, done)


# --- the per-worker job -----------------------------------------------------------------------------------------


def make_backward_job(cfg: dict):
    """Build the envs once (per worker); return `job(candidate) -> result`. Runs in worker processes."""
    import gymnasium as gym
    import numpy as np

    import lerobot_juicer  # noqa: F401  (registers the gym ids)
    from lerobot_juicer.augment.backward import BackwardParams, render_candidate, run_candidate
    from lerobot_juicer.augment.demos import _quiet_hf
    from lerobot_juicer.augment.episodes import load_episode
    from lerobot_juicer.augment.features import env_features
    from lerobot_juicer.augment.shards import WorkDir
    from lerobot_juicer.augment.writer import EpisodeShardWriter
    from lerobot_juicer.envs import GYM_IDS

    _quiet_hf()
    root = Path(cfg["root"])
    work = WorkDir(root)
    sim = gym.make(GYM_IDS[cfg["task"]], obs_type="state", episode_length=BIG_EPISODE)
    rec = None
    if cfg["obs_type"] != "state":
        rec = gym.make(GYM_IDS[cfg["task"]], obs_type=cfg["obs_type"], image_height=cfg["image_height"],
                       image_width=cfg["image_width"], episode_length=BIG_EPISODE)
    features = env_features(rec or sim)
    task_description = sim.unwrapped.task_description
    params = BackwardParams(**{k: tuple(v) if isinstance(v, list) else v for k, v in cfg["params"].items()})
    demos: dict[int, dict] = {}

    def demo(ep: int) -> dict:
        if ep not in demos:
            demos[ep] = load_episode(cfg["dataset_root"], ep, ["sim_state", "action"])
        return demos[ep]

    def job(k: int) -> dict:
        t0 = time.perf_counter()
        pick = json.loads((_picks_dir(root) / f"cand-{k:09d}.json").read_text())
        ep, frame = int(pick["episode"]), int(pick["frame"])
        rng = np.random.default_rng([cfg["seed"], k])
        cand = run_candidate(sim, demo(ep), frame, rng, params)
        finite = lambda x: None if not np.isfinite(x) else round(float(x), 6)  # noqa: E731
        info = {"origin_episode": ep, "origin_frame": frame, "origin_seed": int(cfg["seeds"][str(ep)]),
                "ordinal": int(pick["ordinal"]), "check_frame": int(cand.check_frame),
                "start_distance": finite(cand.start_distance), "end_distance": finite(cand.end_distance),
                "pos_err": finite(cand.errors[0]), "rot_err_deg": finite(cand.errors[1]),
                "gripper_err": finite(cand.errors[2]), "unstable": bool(cand.unstable), "steps": int(cand.steps)}
        result = {"seed": k, "success": bool(cand.accepted), "frames": len(cand.frames),
                  "bottleneck_frames": int(sum(f.bottleneck for f in cand.frames)), **info}
        if cand.accepted:
            with EpisodeShardWriter(work.tmp, work.shard(k), cfg["repo_id"], features, task_description, k,
                                    source="augmentation", vcodec=cfg["vcodec"], crf=cfg["crf"],
                                    encoding=cfg["encoding"],
                                    episode_columns={"seed": info["origin_seed"], "origin_episode": ep,
                                                     "origin_frame": frame}) as writer:
                if rec is None:
                    for f in cand.frames:
                        writer.add(f.obs, f.action, f.sim_state, f.bottleneck)
                else:
                    render_candidate(rec, cand, writer.add)
                writer.commit(True, info)
        else:
            work.write_rejected(k, result)
        return {**result, "kept": bool(cand.accepted), "wall_s": round(time.perf_counter() - t0, 3)}

    return job


# --- CLI ------------------------------------------------------------------------------------------------------


def _positive(name):
    from lerobot_juicer.augment.demos import _positive as positive

    return positive(name)


def add_parser(sub) -> argparse.ArgumentParser:
    from lerobot_juicer.augment.backward import BackwardParams

    d = BackwardParams()
    p = sub.add_parser(NAME, help="backward trajectory augmentation around the demos' bottleneck states",
                       description=" ".join(__doc__.split("\n\n")[2].split()),
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--dataset-repo-id", required=True,
                   help="the demo dataset (with sim_state and bottleneck): a repo id, or a directory")
    p.add_argument("--dataset-root", default=None, help="its directory (default: $HF_LEROBOT_HOME/ID)")
    p.add_argument("--num-trajectories", type=_positive("--num-trajectories"), required=True,
                   help="accepted trajectories the dataset ends up with")
    p.add_argument("--repo-id", required=True, help="output dataset name '<user_or_org>/<name>'")
    p.add_argument("--root", default=None, help="output directory (default: $HF_LEROBOT_HOME/REPO_ID)")
    p.add_argument("--num-workers", type=_positive("--num-workers"), default=1,
                   help="simulation processes; the result does not depend on it")
    p.add_argument("--resume", action="store_true", help="continue an existing or interrupted dataset at --root")
    p.add_argument("--push-to-hub", action="store_true", help="push the finished dataset to the Hub as --repo-id")
    p.add_argument("--private", action="store_true", help="with --push-to-hub: create a private repo")
    p.add_argument("--seed", type=int, default=0, help="random stream of the candidates")
    p.add_argument("--max-candidates", type=_positive("--max-candidates"), default=None,
                   help="give up after this many candidates (default: 5 * num-trajectories + 20)")
    p.add_argument("--episodes", type=int, nargs="+", default=None,
                   help="use only these demo episodes as origins (default: all with a bottleneck frame)")
    g = p.add_argument_group("perturbation and acceptance (defaults: the original implementation's)")
    g.add_argument("--radius", type=float, nargs=2, default=list(d.radius), metavar=("MIN", "MAX"),
                   help="m, distance of the perturbed end-effector position")
    g.add_argument("--cone-deg", type=float, nargs=2, default=list(d.cone_deg), metavar=("MIN", "MAX"),
                   help="polar angle of the offset from +z (0: straight up, 180: straight down)")
    g.add_argument("--rot-deg", type=float, default=d.rot_deg, help="bound of the roll/pitch/yaw change")
    g.add_argument("--max-lifts", type=int, default=d.max_lifts, help="straight lifts before the offset: 0..L")
    g.add_argument("--lift-step", type=float, default=d.lift_step, help="m per lift")
    g.add_argument("--pos-step", type=float, default=d.pos_step, help="m per linear waypoint")
    g.add_argument("--max-axis-step", type=float, default=d.max_axis_step, help="m per axis per step")
    g.add_argument("--rot-step-deg", type=float, default=d.rot_step_deg, help="degrees per slerp step")
    g.add_argument("--check-offset", type=int, default=d.check_offset,
                   help="steps after the first gripper change past the bottleneck where the scene is checked")
    g.add_argument("--pos-tol", type=float, default=d.pos_tol, help="m, part position tolerance")
    g.add_argument("--rot-tol-deg", type=float, default=d.rot_tol_deg, help="part rotation tolerance")
    g.add_argument("--gripper-tol", type=float, default=d.gripper_tol, help="m, gripper width tolerance")
    p.add_argument("--vcodec", default=None, choices=["h264", "libsvtav1", "hevc"],
                   help="camera video codec (default: the demo dataset's)")
    p.add_argument("--crf", type=int, default=30, help="video quality (lower: better, bigger)")
    p.add_argument("--encoding", default="streaming", choices=["streaming", "png"], help="as for `demos`")
    p.add_argument("--publish-every", type=float, default=60.0,
                   help="seconds between merges of finished episodes into --root while running (0: after each)")
    p.set_defaults(run=run)  # JuicerDataError -> exit 2: handled once in cli.main
    return p


def _params(args):
    from lerobot_juicer.augment.backward import BackwardParams

    try:
        return BackwardParams(radius=tuple(args.radius), cone_deg=tuple(args.cone_deg), rot_deg=args.rot_deg,
                              max_lifts=args.max_lifts, lift_step=args.lift_step, pos_step=args.pos_step,
                              max_axis_step=args.max_axis_step, rot_step_deg=args.rot_step_deg,
                              check_offset=args.check_offset, pos_tol=args.pos_tol, rot_tol_deg=args.rot_tol_deg,
                              gripper_tol=args.gripper_tol)
    except ValueError as e:
        flag = str(e).split(" ", 1)[0].replace("_", "-")
        raise _error(f"--{flag}: {e}") from None


def _codec_of(features: dict) -> str:
    cams = [f for f in features.values() if f["dtype"] == "video"]
    codec = ((cams[0].get("info") or {}).get("video.codec") if cams else None) or "h264"
    return {"av1": "libsvtav1", "libsvtav1": "libsvtav1", "hevc": "hevc", "h265": "hevc"}.get(codec, "h264")


def per_bottleneck(results: list[dict]) -> list[dict]:
    table: dict[tuple[int, int], dict] = {}
    for r in results:
        key = (int(r["origin_episode"]), int(r["origin_frame"]))
        row = table.setdefault(key, {"episode": key[0], "frame": key[1], "ordinal": int(r["ordinal"]),
                                     "tried": 0, "kept": 0})
        row["tried"] += 1
        row["kept"] += bool(r["kept"])
    for row in table.values():
        row["acceptance_rate"] = round(row["kept"] / row["tried"], 4)
    return [table[k] for k in sorted(table)]


def run(args) -> int:
    import gymnasium as gym
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata
    from tqdm import tqdm

    import lerobot_juicer  # noqa: F401
    from lerobot_juicer import __version__
    from lerobot_juicer.augment import hub
    from lerobot_juicer.augment.demos import _quiet_hf
    from lerobot_juicer.augment.features import env_features
    from lerobot_juicer.augment.merge import feature_differences, resolve_dataset
    from lerobot_juicer.augment.pool import run_plan
    from lerobot_juicer.augment.runs import KeyedRun, output_root
    from lerobot_juicer.envs import GYM_IDS

    hub.check_repo_id(args.repo_id)
    _quiet_hf()
    if args.private and not args.push_to_hub:
        raise _error("--private only makes sense with --push-to-hub")
    params = _params(args)
    if args.crf < 0:
        raise _error(f"--crf must be >= 0, got {args.crf}")
    dataset_root = resolve_dataset(args.dataset_repo_id, args.dataset_root, flag="--dataset-repo-id")
    root = output_root(args.root, args.repo_id)
    if root == dataset_root:
        raise _error(f"--root {root} is the demo dataset itself; write the augmentation to another directory")
    meta = LeRobotDatasetMetadata("local/demos", root=dataset_root)
    missing = [k for k in ("sim_state", "action", "bottleneck") if k not in meta.features]
    if missing:
        raise _error(f"--dataset-repo-id {args.dataset_repo_id}: the dataset at {dataset_root} has no {missing} "
                     "column(s); backward augmentation needs demos recorded by `juicer-augment demos`")
    task = task_of(meta, "--dataset-repo-id " + args.dataset_repo_id)
    obs_type, height, width = obs_settings(meta.features)
    probe = gym.make(GYM_IDS[task], obs_type=obs_type, image_height=height or 240, image_width=width or 320)
    diffs = feature_differences(env_features(probe), meta.features, "what this version writes", str(dataset_root))
    probe.close()
    if diffs:
        raise _error(f"--dataset-repo-id {args.dataset_repo_id}: its features are not the ones `juicer-augment` "
                     "writes now, so the augmentation could not be merged with it: " + "; ".join(diffs))
    bottlenecks, seeds, notes = demo_bottlenecks(dataset_root, args.episodes)
    if not bottlenecks:
        raise _error(f"--dataset-repo-id {args.dataset_repo_id}: no bottleneck frames in "
                     f"{'episodes ' + str(args.episodes) if args.episodes else 'any episode'} of {dataset_root} "
                     "(the `bottleneck` column is False everywhere"
                     + (f"; episodes {notes['augmentation_skipped']} are augmentation and not used"
                        if notes["augmentation_skipped"] else "") + ")")
    if notes["without_bottleneck"]:
        print(f"juicer-augment backward: episodes {notes['without_bottleneck']} have no bottleneck frame; not used",
              file=sys.stderr)
    vcodec = args.vcodec or _codec_of(meta.features)
    config = {"dataset_root": str(dataset_root), "dataset_episodes": meta.total_episodes,
              "dataset_frames": meta.total_frames, "origins": {str(e): f for e, f in bottlenecks.items()},
              "task": task, "obs_type": obs_type, "image_height": height, "image_width": width,
              "seed": args.seed, "params": {k: list(v) if isinstance(v, tuple) else v
                                            for k, v in asdict(params).items()},
              "vcodec": vcodec if obs_type != "state" else None, "crf": args.crf if obs_type != "state" else None}
    target = args.num_trajectories
    max_tries = args.max_candidates or 5 * target + 20
    run_ = KeyedRun(NAME, root, args.repo_id, config, SIDECAR_NAME, "candidate", args.resume, args.publish_every)
    done = run_.open()
    try:
        plan = make_plan(target, max_tries, done, args.seed, bottlenecks, root)
        (run_.work.path / "picks").mkdir(exist_ok=True)

        def make_sidecar(episodes, tried):
            rows = per_bottleneck([r for r in plan.done.values()])
            return {"format": SIDECAR_FORMAT, "lerobot_juicer_version": __version__, "repo_id": args.repo_id,
                    "dataset": {"input": args.dataset_repo_id, "root": str(dataset_root)}, "config": config,
                    "num_trajectories_requested": target, "per_bottleneck": rows, "episodes": episodes,
                    "tried": tried}

        t0 = time.perf_counter()
        this_run = {"tried": 0, "kept": 0}
        if len(run_.published) >= target:
            print(f"juicer-augment backward: {root} already has {len(run_.published)} trajectories (>= "
                  f"--num-trajectories {target}); nothing to do.", file=sys.stderr)
            status = "done"
            plan.target = len(run_.published)
        else:
            bar = tqdm(total=target, initial=min(plan.kept_anywhere(), target), unit="traj",
                       desc=f"backward {task}", file=sys.stderr, dynamic_ncols=True)

            def on_result(k: int, r: dict) -> None:
                this_run["tried"] += 1
                this_run["kept"] += bool(r["kept"])
                bar.n = min(plan.kept_anywhere(), target)
                tried = plan.tried()
                bar.set_postfix(tried=tried, kept=f"{plan.kept_anywhere() / max(tried, 1):.0%}", refresh=False)
                bar.refresh()

            cfg = {**config, "root": str(root), "repo_id": args.repo_id, "encoding": args.encoding,
                   "seeds": {str(e): s for e, s in seeds.items()}, "vcodec": vcodec, "crf": args.crf}
            try:
                status = run_.drive(plan, make_sidecar, lambda: run_plan(
                    plan, args.num_workers, "lerobot_juicer.augment.backward_cmd:make_backward_job", cfg,
                    on_result, poll=lambda: run_.publish(plan, make_sidecar)))
            finally:
                bar.close()
        published = run_.finish(status)
    except BaseException:
        run_.close()
        raise
    return _report(args, plan, run_, published, status, time.perf_counter() - t0, this_run, target)


def _report(args, plan, run_, published, status, elapsed, this_run, target) -> int:
    resolved = [r for r in plan.done.values()]
    kept = sum(bool(r["kept"]) for r in resolved)
    rows = per_bottleneck(resolved)
    for row in rows:
        print(f"juicer-augment backward: bottleneck episode {row['episode']} frame {row['frame']} "
              f"(#{row['ordinal']}): tried {row['tried']}, kept {row['kept']} ({row['acceptance_rate']:.0%})",
              file=sys.stderr)
    summary = {
        "status": status, "root": str(run_.root), "repo_id": args.repo_id, "episodes": len(published),
        "requested": target, "tried": len(resolved), "accepted": kept,
        "acceptance_rate": round(kept / len(resolved), 4) if resolved else None,
        "frames": int(sum(e.get("frames", 0) for e in published)),
        "wall_s": round(elapsed, 2),
        "accepted_per_min": round(this_run["kept"] / elapsed * 60, 2) if elapsed > 0 else None,
        "candidates_per_min": round(this_run["tried"] / elapsed * 60, 2) if elapsed > 0 else None,
        "per_bottleneck": rows,
    }
    rate = f"{summary['acceptance_rate']:.1%}" if resolved else "n/a"
    print(f"juicer-augment backward: {status}: kept {len(published)}/{target} trajectories, tried "
          f"{len(resolved)} candidates (acceptance {rate}), {summary['frames']} frames, {elapsed:.1f} s -> "
          f"{run_.root}", file=sys.stderr)
    if status == "capped":
        print(f"juicer-augment backward: error: only {len(published)} of {target} trajectories were accepted "
              f"after {len(resolved)} candidates (acceptance {rate}). "
              + (f"{run_.root} holds the accepted ones. " if published else "Nothing was written. ")
              + "Raise --max-candidates and --resume, or use a smaller perturbation (--radius, --rot-deg) or "
              "looser tolerances.", file=sys.stderr)
    summary["pushed"] = None
    if status == "done" and args.push_to_hub:
        from lerobot_juicer.augment import hub

        summary["pushed"] = hub.push_dataset(args.repo_id, run_.root, private=args.private,
                                             tags=["lerobot-juicer", "juicer-backward", "augmentation"])
        print(f"juicer-augment backward: pushed to {summary['pushed']}", file=sys.stderr)
    print(json.dumps(summary))
    return {"done": 0, "capped": 1, "interrupted": 130}[status]
