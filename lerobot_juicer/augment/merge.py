"""`juicer-augment merge`: join demos, augmentation and rollouts into one LeRobotDataset for `lerobot-train`.

    juicer-augment merge --inputs DIR_OR_REPO_ID ... --repo-id OUT [--root DIR] \\
        [--max-episodes SOURCE=N ...] [--push-to-hub] [--private]

Each input is a dataset directory, or a repo id (looked up under $HF_LEROBOT_HOME/REPO_ID, else downloaded from
the Hub). Inputs must agree on fps, robot type, task and features (names, dtypes, shapes, video codec); the
first difference found is named and nothing is written. `--max-episodes rollout=50` keeps the first 50
episodes whose `source` is `rollout`, in input order (JUICER's cap on harvested rollouts); sources without a
cap are kept whole. Episodes keep their `source`, `seed`, `origin_episode`/`origin_frame` columns; the output's
`meta/juicer_merge.json` says which input episode each output episode is, and carries the inputs' own
provenance files. Upstream `aggregate_datasets` does the joining; the statistics of every numeric feature are
then recomputed over all the frames of the union (the video statistics are upstream's frame-weighted
aggregate of the inputs'). The output is built next to `--root` and renamed into place when complete.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import sys
import time
from pathlib import Path

NAME = "merge"
SIDECAR_NAME = "juicer_merge.json"
SIDECAR_FORMAT = "juicer-augment merge"
# The provenance files the juicer-augment tools write into meta/ (carried over into the merge's sidecar).
PROVENANCE_FILES = ("juicer_demos.json", "juicer_backward.json", "juicer_harvest.json", SIDECAR_NAME)


def _error(msg: str):
    from lerobot_juicer.augment.shards import JuicerDataError

    return JuicerDataError(msg)


# --- inputs -----------------------------------------------------------------------------------------------------


def resolve_dataset(spec: str, root: str | Path | None = None, flag: str = "--inputs") -> Path:
    """The local directory of dataset `spec`: a directory, or a repo id (under `root`, or
    $HF_LEROBOT_HOME/<repo_id>, else downloaded from the Hub). Errors name `flag` and the value."""
    from lerobot.utils.constants import HF_LEROBOT_HOME

    from lerobot_juicer.augment.shards import dataset_exists

    if root is not None:
        path = Path(root).expanduser().absolute()
        if dataset_exists(path):
            return path
        raise _error(f"{flag} {spec}: no dataset at {path} (no meta/info.json)")
    path = Path(spec).expanduser()
    if dataset_exists(path):
        return path.absolute()
    if path.exists():
        raise _error(f"{flag} {spec}: {path.absolute()} is not a LeRobotDataset (no meta/info.json)")
    parts = spec.split("/")
    if len(parts) != 2 or not all(parts) or spec.startswith((".", "~")):
        raise _error(f"{flag} {spec}: no such dataset directory (and it is not a '<user>/<name>' repo id)")
    local = (HF_LEROBOT_HOME / spec).absolute()
    if dataset_exists(local):
        return local
    try:  # a Hub dataset: download it (data, videos and meta) into the LeRobot cache
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        ds = LeRobotDataset(spec, video_backend="pyav")
        return Path(ds.root).absolute()
    except Exception as e:  # noqa: BLE001
        raise _error(f"{flag} {spec}: no dataset directory {spec!r}, none at {local}, and downloading the Hub "
                     f"dataset {spec!r} failed ({type(e).__name__}: {str(e)[:300]})") from e


def _norm_feature(ft: dict) -> dict:
    out = {"dtype": ft.get("dtype"), "shape": tuple(ft.get("shape") or ()), "names": ft.get("names")}
    if ft.get("dtype") == "video":
        out["codec"] = (ft.get("info") or {}).get("video.codec")
    return out


def feature_differences(a: dict, b: dict, name_a: str = "first", name_b: str = "second") -> list[str]:
    """What differs between two feature dicts, ignoring LeRobot's default columns and video encoder
    settings other than the codec (which concatenated videos must share)."""
    from lerobot.utils.constants import DEFAULT_FEATURES

    keys_a, keys_b = set(a) - set(DEFAULT_FEATURES), set(b) - set(DEFAULT_FEATURES)
    out = []
    if keys_a - keys_b:
        out.append(f"features {sorted(keys_a - keys_b)} are in {name_a} but not in {name_b}")
    if keys_b - keys_a:
        out.append(f"features {sorted(keys_b - keys_a)} are in {name_b} but not in {name_a}")
    for key in sorted(keys_a & keys_b):
        fa, fb = _norm_feature(a[key]), _norm_feature(b[key])
        for field in ("dtype", "shape", "codec", "names"):
            if field == "codec" and (fa.get(field) is None or fb.get(field) is None):
                continue  # a feature dict that is not from a written dataset has no encoder info
            if fa.get(field) != fb.get(field):
                va, vb = fa.get(field), fb.get(field)
                if field == "names" and isinstance(va, list) and isinstance(vb, list) and len(va) == len(vb):
                    i = next(i for i, (x, y) in enumerate(zip(va, vb)) if x != y)
                    va, vb = f"...{va[i]!r} (at {i})", f"...{vb[i]!r}"
                out.append(f"{key} {field}: {va} in {name_a}, {vb} in {name_b}")
    return out


def dataset_differences(meta_a, meta_b, name_a: str, name_b: str) -> list[str]:
    """fps, robot type, task strings and features (see `feature_differences`) of two datasets' metadata."""
    out = []
    if meta_a.fps != meta_b.fps:
        out.append(f"fps: {meta_a.fps} in {name_a}, {meta_b.fps} in {name_b}")
    if meta_a.robot_type != meta_b.robot_type:
        out.append(f"robot_type: {meta_a.robot_type!r} in {name_a}, {meta_b.robot_type!r} in {name_b}")
    ta, tb = _tasks(meta_a), _tasks(meta_b)
    if ta != tb:
        out.append(f"task: {sorted(ta)} in {name_a}, {sorted(tb)} in {name_b}")
    return out + feature_differences(meta_a.features, meta_b.features, name_a, name_b)


def _tasks(meta) -> set[str]:
    return set() if meta.tasks is None else {str(t) for t in meta.tasks.index}


def episode_sources(root: Path, meta) -> list[str]:
    """The `source` of each episode (its first frame's), in episode order ("" without a source column)."""
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    if "source" not in meta.features:
        return [""] * meta.total_episodes
    out = [""] * meta.total_episodes
    for path in sorted((Path(root) / "data").glob("*/*.parquet")):
        t = pq.read_table(path, columns=["episode_index", "frame_index", "source"])
        t = t.filter(pc.equal(t["frame_index"], 0))
        for ep, src in zip(t["episode_index"].to_pylist(), t["source"].to_pylist()):
            out[int(ep)] = str(src)
    return out


def parse_caps(items: list[str] | None) -> dict[str, int]:
    from lerobot_juicer.augment.features import SOURCES

    caps: dict[str, int] = {}
    for item in items or []:
        src, sep, n = item.partition("=")
        if not sep or not src:
            raise _error(f"--max-episodes {item!r}: expected SOURCE=N, e.g. rollout=50")
        if src not in SOURCES:
            raise _error(f"--max-episodes {item!r}: unknown source {src!r} (sources: {', '.join(SOURCES)})")
        try:
            caps[src] = int(n)
        except ValueError:
            raise _error(f"--max-episodes {item!r}: N must be an integer, got {n!r}") from None
        if caps[src] < 0:
            raise _error(f"--max-episodes {item!r}: N must be >= 0")
    return caps


def select_episodes(sources_per_input: list[list[str]], caps: dict[str, int]) -> list[list[int]]:
    """Episode indices kept from each input: the first `caps[source]` of each capped source, in input order."""
    used: dict[str, int] = {}
    out = []
    for sources in sources_per_input:
        keep = []
        for ep, src in enumerate(sources):
            if src in caps:
                if used.get(src, 0) >= caps[src]:
                    continue
                used[src] = used.get(src, 0) + 1
            keep.append(ep)
        out.append(keep)
    return out


# --- statistics ---------------------------------------------------------------------------------------------


def recompute_numeric_stats(root: Path) -> list[str]:
    """Replace the stats of every numeric feature with ones computed over all frames of the dataset at `root`
    (upstream's aggregate combines per-input quantiles approximately); video/image stats are left as they are."""
    import numpy as np
    import pyarrow.parquet as pq
    from lerobot.datasets.compute_stats import compute_episode_stats
    from lerobot.datasets.io_utils import load_stats, write_stats
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata
    from lerobot.utils.constants import DEFAULT_FEATURES

    meta = LeRobotDatasetMetadata("local/merge", root=root)
    numeric = {k: ft for k, ft in meta.features.items()
               if ft["dtype"] not in ("video", "image", "string") and k not in DEFAULT_FEATURES}
    columns: dict[str, list] = {k: [] for k in numeric}
    for path in sorted((Path(root) / "data").glob("*/*.parquet")):
        t = pq.read_table(path, columns=list(numeric))
        for k in numeric:
            col = t[k].to_numpy(zero_copy_only=False)
            columns[k].append(np.stack(col) if col.dtype == object else col)
    data = {k: np.concatenate(v) for k, v in columns.items() if v}
    for k, v in data.items():
        if v.ndim == 1:
            data[k] = v[:, None]
    new = compute_episode_stats(data, numeric)
    stats = load_stats(root) or {}
    stats.update(new)
    write_stats(stats, root)
    return sorted(new)


# --- the merge --------------------------------------------------------------------------------------------------


@contextlib.contextmanager
def _quiet_dataset_tools():
    """`delete_episodes` draws tqdm bars and reopens the result with the default video backend, whose
    torchcodec probe logs a long warning where torchcodec cannot load: keep the merge's output readable."""
    import logging

    from lerobot.datasets import dataset_tools

    saved_tqdm = dataset_tools.tqdm
    log = logging.getLogger("lerobot.utils.import_utils")
    level = log.level
    dataset_tools.tqdm = lambda it, **kw: it
    log.setLevel(logging.ERROR)
    try:
        yield
    finally:
        dataset_tools.tqdm = saved_tqdm
        log.setLevel(level)


def _provenance(root: Path) -> dict:
    out = {}
    for name in PROVENANCE_FILES:
        p = Path(root) / "meta" / name
        if p.exists():
            out[name] = json.loads(p.read_text())
    return out


def merge(inputs: list[str], repo_id: str, dest: Path, caps: dict[str, int] | None = None,
          log=lambda msg: None) -> dict:
    """Merge `inputs` (dirs or repo ids) into a new dataset at `dest`; returns the summary."""
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata

    from lerobot_juicer.augment.shards import aggregate_into, dataset_exists
    from lerobot_juicer.augment.writer import fsync_dir, write_json_atomic

    caps = dict(caps or {})
    if not inputs:
        raise _error("--inputs: give at least one dataset")
    dest = Path(dest).absolute()
    if dest.exists():
        raise _error(f"output {dest} already exists; choose another --root/--repo-id, or delete it")
    roots = [resolve_dataset(spec) for spec in inputs]
    dup = {str(r) for r in roots if roots.count(r) > 1}
    if dup:
        raise _error(f"--inputs: {sorted(dup)} given more than once")
    if any(dest == r or dest in r.parents or r in dest.parents for r in roots):
        raise _error(f"output {dest} overlaps an input")
    metas = [LeRobotDatasetMetadata("local/input", root=r) for r in roots]
    for spec, meta in zip(inputs, metas):
        if meta.total_episodes == 0:
            raise _error(f"--inputs {spec}: the dataset has no episodes")
    for spec, meta in zip(inputs[1:], metas[1:]):
        diffs = dataset_differences(metas[0], meta, inputs[0], spec)
        if diffs:
            raise _error(f"cannot merge {spec} with {inputs[0]}: " + "; ".join(diffs) + ". Nothing was written.")
    sources = [episode_sources(r, m) for r, m in zip(roots, metas)]
    keep = select_episodes(sources, caps)
    if not any(keep):
        raise _error("no episode left to merge after --max-episodes " + " ".join(f"{k}={v}" for k, v in caps.items()))

    tmp = dest.parent / f".{dest.name}.merge-tmp-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    dest.parent.mkdir(parents=True, exist_ok=True)
    try:
        tmp.mkdir()
        parts = []
        for i, (spec, root, meta, kept) in enumerate(zip(inputs, roots, metas, keep)):
            if not kept:
                continue
            if len(kept) == meta.total_episodes:
                parts.append(root)
                continue
            from lerobot.datasets.dataset_tools import delete_episodes
            from lerobot.datasets.lerobot_dataset import LeRobotDataset

            log(f"selecting {len(kept)} of {meta.total_episodes} episodes of {spec}")
            drop = sorted(set(range(meta.total_episodes)) - set(kept))
            sub = tmp / f"input-{i}"
            with _quiet_dataset_tools():
                delete_episodes(LeRobotDataset("local/input", root=root, video_backend="pyav"), drop,
                                output_dir=sub, repo_id=repo_id)
            parts.append(sub)
        out = tmp / "dataset"
        log(f"aggregating {len(parts)} datasets")
        aggregate_into(parts, repo_id, out)
        recomputed = recompute_numeric_stats(out)
        episodes, counts = [], {}
        for i, kept in enumerate(keep):
            for ep in kept:
                src = sources[i][ep]
                counts[src] = counts.get(src, 0) + 1
                episodes.append({"episode_index": len(episodes), "input": i, "input_episode_index": ep,
                                 "source": src})
        from lerobot_juicer import __version__

        sidecar = {
            "format": SIDECAR_FORMAT, "lerobot_juicer_version": __version__, "repo_id": repo_id,
            "max_episodes": caps, "episodes_by_source": counts, "stats_recomputed": recomputed,
            "inputs": [{"input": spec, "root": str(r), "episodes": m.total_episodes, "episodes_kept": len(k),
                        "provenance": _provenance(r)} for spec, r, m, k in zip(inputs, roots, metas, keep)],
            "episodes": episodes,
        }
        write_json_atomic(out / "meta" / SIDECAR_NAME, sidecar)
        if not dataset_exists(out):
            raise RuntimeError(f"aggregation left no dataset at {out}")
        fsync_dir(out / "meta")
        os.rename(out, dest)
        fsync_dir(dest.parent)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    meta = LeRobotDatasetMetadata(repo_id, root=dest)
    return {"status": "done", "root": str(dest), "repo_id": repo_id, "episodes": meta.total_episodes,
            "frames": meta.total_frames, "episodes_by_source": counts, "inputs": len(inputs),
            "episodes_dropped": sum(m.total_episodes for m in metas) - meta.total_episodes}


# --- CLI --------------------------------------------------------------------------------------------------------


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser(NAME, help="join demos, augmentation and rollouts into one LeRobotDataset",
                       description=__doc__.split("\n\n")[0] + " " + " ".join(__doc__.split("\n\n")[2].split()),
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--inputs", nargs="+", required=True, metavar="DIR_OR_REPO_ID",
                   help="datasets to join, in this order (directories or repo ids)")
    p.add_argument("--repo-id", required=True, help="output dataset name '<user_or_org>/<name>'")
    p.add_argument("--root", default=None, help="output directory (default: $HF_LEROBOT_HOME/REPO_ID)")
    p.add_argument("--max-episodes", nargs="+", default=None, metavar="SOURCE=N",
                   help="keep at most N episodes of a source (scripted, teleop, augmentation, rollout), the "
                        "first ones in input order")
    p.add_argument("--push-to-hub", action="store_true", help="push the merged dataset to the Hub as --repo-id")
    p.add_argument("--private", action="store_true", help="with --push-to-hub: create a private repo")
    p.set_defaults(run=run)  # JuicerDataError -> exit 2: handled once in cli.main
    return p


def run(args) -> int:
    from lerobot_juicer.augment import hub
    from lerobot_juicer.augment.demos import _quiet_hf
    from lerobot_juicer.augment.runs import output_root

    hub.check_repo_id(args.repo_id)
    if args.private and not args.push_to_hub:
        raise _error("--private only makes sense with --push-to-hub")
    _quiet_hf()
    caps = parse_caps(args.max_episodes)
    dest = output_root(args.root, args.repo_id)
    t0 = time.perf_counter()
    summary = merge(args.inputs, args.repo_id, dest, caps,
                    log=lambda m: print(f"juicer-augment merge: {m}", file=sys.stderr))
    summary["wall_s"] = round(time.perf_counter() - t0, 2)
    by = ", ".join(f"{n} {s or '(no source)'}" for s, n in summary["episodes_by_source"].items())
    print(f"juicer-augment merge: done: {summary['episodes']} episodes ({by}), {summary['frames']} frames from "
          f"{summary['inputs']} inputs -> {dest}", file=sys.stderr)
    summary["pushed"] = None
    if args.push_to_hub:
        summary["pushed"] = hub.push_dataset(args.repo_id, dest, private=args.private,
                                             tags=["lerobot-juicer", "juicer-merge"])
        print(f"juicer-augment merge: pushed to {summary['pushed']}", file=sys.stderr)
    print(json.dumps(summary))
    return 0
