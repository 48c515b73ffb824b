"""`juicer-view`: look at a JUICER dataset episode, or a live scripted-expert rollout, in rerun.

    juicer-view --repo-id local/one_leg_scripted [--root DIR] --episode 0 [--save out.rrd | --serve]
    juicer-view --task one_leg --expert [--seed 0] [--save out.rrd | --serve]

Both modes log the same views (see `lerobot_juicer/viz/log.py`): the two cameras, observation.state and
action as named scalar plots, the 3-D scene (EE frame, commanded EE frame, every part at its pose), and the
bottleneck frames and the episode's source/seed/success as markers. `--save` writes an .rrd file and needs
no display (open it with `rerun out.rrd`); `--serve` serves it to a browser (gRPC + web viewer) until
Ctrl-C; with neither, a native rerun viewer is spawned.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="juicer-view", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    src = p.add_argument_group("dataset mode")
    src.add_argument("--repo-id", default=None, help="dataset repo id (local with --root, else the Hub/cache)")
    src.add_argument("--root", default=None, help="dataset directory")
    src.add_argument("--episode", type=int, default=None, help="episode index to show")
    live = p.add_argument_group("live mode")
    live.add_argument("--expert", action="store_true", help="run the scripted expert in the env and stream it")
    live.add_argument("--task", default=None, help="task for --expert (e.g. one_leg)")
    live.add_argument("--seed", type=int, default=0, help="env/expert seed for --expert")
    live.add_argument("--randomness", default="low", choices=["low", "med", "high"])
    live.add_argument("--noise", type=float, default=1.0, help="expert variation (0: none)")
    live.add_argument("--episode-length", type=int, default=None, help="step limit for --expert")
    live.add_argument("--image-height", type=int, default=240)
    live.add_argument("--image-width", type=int, default=320)
    out = p.add_argument_group("output")
    g = out.add_mutually_exclusive_group()
    g.add_argument("--save", default=None, metavar="OUT.rrd", help="write a rerun recording file (headless)")
    g.add_argument("--serve", action="store_true", help="serve to a web browser until Ctrl-C")
    out.add_argument("--grpc-port", type=int, default=9876)
    out.add_argument("--web-port", type=int, default=9090)
    out.add_argument("--jpeg-quality", type=int, default=80, help="camera image compression in the recording")
    return p


def _open_recording(args, name: str, cameras: list[str]):
    import rerun as rr

    from lerobot_juicer.viz.log import blueprint

    rec = rr.RecordingStream("juicer-view", recording_id=name)
    bp = blueprint(cameras)
    if args.save:
        Path(args.save).expanduser().absolute().parent.mkdir(parents=True, exist_ok=True)
        rec.save(args.save, default_blueprint=bp)
    elif args.serve:
        url = rec.serve_grpc(grpc_port=args.grpc_port, default_blueprint=bp)
        rr.serve_web_viewer(web_port=args.web_port, open_browser=False, connect_to=url)
        print(f"juicer-view: serving at http://localhost:{args.web_port}/?url={url} (or `rerun --connect {url}`); "
              "Ctrl-C to stop", file=sys.stderr)
    else:
        try:
            rec.spawn(default_blueprint=bp)
        except Exception as e:  # noqa: BLE001
            raise SystemExit(f"juicer-view: could not start a rerun viewer ({e}); use --save OUT.rrd or --serve")
    return rec


def _close(rec, args) -> None:
    rec.flush()
    if args.serve:
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
    rec.disconnect()


# --- dataset mode ---------------------------------------------------------------------------------------------


def _decode_episode_frames(path: Path, from_ts: float, n: int, fps: int):
    """Yield `n` RGB frames (H, W, 3) of the video at `path` starting at `from_ts` seconds (sequential decode)."""
    import av

    half = 0.5 / fps
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        container.seek(max(int(round(from_ts / stream.time_base)) - 1, 0), backward=True, any_frame=False,
                       stream=stream)
        count = 0
        for frame in container.decode(stream):
            if frame.pts is None or float(frame.pts * stream.time_base) < from_ts - half:
                continue
            yield frame.to_ndarray(format="rgb24")
            count += 1
            if count >= n:
                return
    if count < n:
        raise RuntimeError(f"{path}: expected {n} frames from t={from_ts:.3f}s, decoded {count}")


def view_dataset(args) -> int:
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_juicer.augment.episodes import load_episode
    from lerobot_juicer.augment.features import parts_from_names
    from lerobot_juicer.viz.log import EpisodeLogger

    root = Path(args.root).expanduser() if args.root else None
    if root is not None and not (root / "meta" / "info.json").exists():
        raise SystemExit(f"juicer-view: no dataset at --root {root} (missing meta/info.json)")
    meta = LeRobotDatasetMetadata(args.repo_id, root=root)
    if not 0 <= args.episode < meta.total_episodes:
        raise SystemExit(f"juicer-view: --episode {args.episode} out of range (the dataset has "
                         f"{meta.total_episodes} episodes: 0..{meta.total_episodes - 1})")
    # Loads (or, without --root, downloads) just this episode's files.
    ds = LeRobotDataset(args.repo_id, root=root, episodes=[args.episode], video_backend="pyav")
    meta = ds.meta
    ep = load_episode(ds.root, args.episode)
    n = len(ep["frame_index"])
    feats = meta.features
    parts = parts_from_names(feats["observation.environment_state"]["names"]) \
        if "observation.environment_state" in feats else []
    cams = [k for k in meta.video_keys]
    rec = _open_recording(args, f"{args.repo_id}/episode_{args.episode}", [k.rsplit(".", 1)[-1] for k in cams])
    logger = EpisodeLogger(rec, parts, fps=meta.fps, jpeg_quality=args.jpeg_quality,
                           state_names=feats["observation.state"].get("names"),
                           action_names=feats["action"].get("names"))
    source = str(ep["source"][0]) if "source" in ep else "?"
    seed = int(ep["seed"][0]) if "seed" in ep else None
    success = bool(ep["episode_success"][0]) if "episode_success" in ep else None
    task = meta.tasks.index[int(ep["task_index"][0])] if "task_index" in ep else ""
    logger.event(0, f"episode {args.episode}: source={source} seed={seed} success={success} frames={n}; task: {task}",
                 level="INFO" if success is not False else "WARN")
    e = meta.episodes[args.episode]
    streams = {k.rsplit(".", 1)[-1]: _decode_episode_frames(ds.root / meta.get_video_file_path(args.episode, k),
                                                             float(e[f"videos/{k}/from_timestamp"]), n, meta.fps)
               for k in cams}
    for t in range(n):
        images = {cam: next(it) for cam, it in streams.items()}
        logger.log_frame(int(ep["frame_index"][t]), ep["observation.state"][t], ep["action"][t],
                         ep["observation.environment_state"][t] if parts else None, images,
                         bool(ep["bottleneck"][t]) if "bottleneck" in ep else False, success)
    logger.event(n - 1, f"end of episode {args.episode}: success={success}",
                 level="INFO" if success is not False else "WARN")
    _close(rec, args)
    print(f"juicer-view: logged episode {args.episode} ({n} frames)" + (f" to {args.save}" if args.save else ""),
          file=sys.stderr)
    return 0


# --- live mode ---------------------------------------------------------------------------------------------------


def view_expert(args) -> int:
    import gymnasium as gym

    import lerobot_juicer  # noqa: F401
    from lerobot_juicer.envs import GYM_IDS
    from lerobot_juicer.envs.expert import make_expert, run_episode
    from lerobot_juicer.viz.log import EpisodeLogger

    task = args.task or "one_leg"
    if task not in GYM_IDS:
        raise SystemExit(f"juicer-view: unknown --task {task!r} (tasks: {sorted(GYM_IDS)})")
    env = gym.make(GYM_IDS[task], obs_type="pixels_state", randomness=args.randomness,
                   image_height=args.image_height, image_width=args.image_width, episode_length=args.episode_length)
    try:
        expert = make_expert(task, noise=args.noise)
    except NotImplementedError as e:
        raise SystemExit(f"juicer-view: {e}")
    u = env.unwrapped
    rec = _open_recording(args, f"{task}_expert_seed{args.seed}", ["front", "wrist"])
    logger = EpisodeLogger(rec, list(u.task.parts), fps=u.metadata["render_fps"], jpeg_quality=args.jpeg_quality)
    logger.event(0, f"live {task} expert: source=scripted seed={args.seed} randomness={args.randomness}; "
                    f"task: {u.task_description}")
    step = [0]

    def on_step(obs, action, bottleneck, info):
        logger.log_frame(step[0], obs["agent_pos"], action, obs["environment_state"], obs["pixels"], bottleneck,
                         bool(info["is_success"]))
        step[0] += 1

    r = run_episode(env, expert, args.seed, on_step=on_step)
    logger.event(max(step[0] - 1, 0), f"end: success={r['success']} steps={r['steps']} "
                 f"physics_unstable={r['physics_unstable']}", level="INFO" if r["success"] else "WARN")
    env.close()
    _close(rec, args)
    print(f"juicer-view: expert seed {args.seed}: success={r['success']}, {r['steps']} steps"
          + (f" -> {args.save}" if args.save else ""), file=sys.stderr)
    return 0


def main(argv: list[str] | None = None) -> int:
    p = build_parser()
    args = p.parse_args(argv)
    if args.expert:
        if args.repo_id or args.root or args.episode is not None:
            p.error("--expert runs a live rollout; it does not take --repo-id/--root/--episode")
        return view_expert(args)
    if args.task:
        p.error("--task is for the live mode: add --expert")
    if not args.repo_id or args.episode is None:
        p.error("give --repo-id ID --episode K (dataset mode) or --task TASK --expert (live mode)")
    return view_dataset(args)


if __name__ == "__main__":
    sys.exit(main())
