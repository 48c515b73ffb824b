"""Shards, seeds and publishing: how parallel, interruptible recording ends in one LeRobotDataset.

Layout, for a dataset at `ROOT` (`--root`):

    ROOT/                              the published dataset: complete episodes only, loads with LeRobotDataset;
      meta/juicer_demos.json           provenance: the run's settings, each episode's seed/success, seeds tried
    ROOT/../.ROOT.juicer-work/         the work dir of an unfinished run (deleted when a run ends normally)
      lock                             flock'ed by the running coordinator: one writer per dataset
      tmp/                             episodes being recorded (deleted at every start)
      episodes/seed-000000012/         complete single-episode shards, not yet published
      rejected/seed-000000013.json     tried seeds that are not kept (failures with --keep success)
      publish/                         the next version of ROOT, built by `aggregate_datasets`, then swapped in

Seeds. Seed `s` is tried at most once. Workers take the lowest untried seed (so different workers never share a
seed), and the dataset is always *the first N kept seeds in seed order*: only the gap-free prefix of tried seeds
is published. The result is therefore the same for any number of workers (same episodes, same order) and for
any kill/`--resume` history.

Publishing builds the next version in `publish/next`, writes `publish/next.complete`, and swaps it with ROOT
in one atomic `renameat2(RENAME_EXCHANGE)` (Linux); where that is unsupported it uses two renames
(ROOT -> publish/old, publish/next -> ROOT), and `recover()` at the next start (or publish) completes or rolls
back a swap that a kill cut short. So ROOT is always the previous or the next complete version.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import shutil
import sys
import types
from dataclasses import dataclass, field
from pathlib import Path

from lerobot_juicer.augment.writer import EPISODE_META, fsync_dir, read_episode_meta, write_json_atomic

SIDECAR = "juicer_demos.json"
WORK_SUFFIX = ".juicer-work"


class JuicerDataError(RuntimeError):
    """A user-facing error about the output/work directories (printed without a traceback)."""


def work_dir_for(root: Path) -> Path:
    root = Path(root).absolute()
    return root.parent / f".{root.name}{WORK_SUFFIX}"


def shard_name(seed: int) -> str:
    return f"seed-{seed:09d}"


def read_sidecar(root: Path, name: str = SIDECAR) -> dict | None:
    path = Path(root) / "meta" / name
    if not path.exists():
        return None
    return json.loads(path.read_text())


def write_sidecar(root: Path, sidecar: dict, name: str = SIDECAR) -> None:
    write_json_atomic(Path(root) / "meta" / name, sidecar)


def dataset_exists(root: Path) -> bool:
    return (Path(root) / "meta" / "info.json").exists()


# --- the work dir ---------------------------------------------------------------------------------------------


class WorkDir:
    def __init__(self, root: Path):
        self.root = Path(root).absolute()
        self.path = work_dir_for(self.root)
        self.tmp = self.path / "tmp"
        self.episodes = self.path / "episodes"
        self.rejected = self.path / "rejected"
        self.publish = self.path / "publish"
        self._lock_fd: int | None = None

    def exists(self) -> bool:
        return self.path.exists()

    def create(self) -> None:
        for d in (self.tmp, self.episodes, self.rejected, self.publish):
            d.mkdir(parents=True, exist_ok=True)

    def lock(self) -> None:
        self.path.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path / "lock", os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise JuicerDataError(f"another juicer-augment run is writing {self.root} (it holds {self.path / 'lock'})")
        self._lock_fd = fd

    def unlock(self) -> None:
        if self._lock_fd is not None:
            with contextlib.suppress(OSError):
                fcntl.flock(self._lock_fd, fcntl.LOCK_UN)
                os.close(self._lock_fd)
            self._lock_fd = None

    def remove(self) -> None:
        self.unlock()
        shutil.rmtree(self.path, ignore_errors=True)

    def clean_tmp(self) -> None:
        shutil.rmtree(self.tmp, ignore_errors=True)
        self.tmp.mkdir(parents=True, exist_ok=True)

    def recover(self) -> None:
        """Finish or roll back a publish that a kill interrupted, so that ROOT is a complete version."""
        nxt, old, marker = self.publish / "next", self.publish / "old", self.publish / "next.complete"
        if not self.root.exists():
            if nxt.exists() and marker.exists():
                os.rename(nxt, self.root)
            elif old.exists():
                os.rename(old, self.root)
        for p in (nxt, old):
            shutil.rmtree(p, ignore_errors=True)
        marker.unlink(missing_ok=True)

    def shard(self, seed: int) -> Path:
        return self.episodes / shard_name(seed)

    def write_rejected(self, seed: int, result: dict) -> None:
        write_json_atomic(self.rejected / f"{shard_name(seed)}.json", result)

    def scan(self) -> dict[int, dict]:
        """Results of the seeds tried in this work dir: complete shards (kept) and rejected seeds."""
        results: dict[int, dict] = {}
        if self.rejected.exists():
            for p in sorted(self.rejected.glob("seed-*.json")):
                r = json.loads(p.read_text())
                results[int(r["seed"])] = {**r, "kept": False}
        if self.episodes.exists():
            for p in sorted(self.episodes.glob("seed-*")):
                if not (p / "meta" / EPISODE_META).exists() or not dataset_exists(p):
                    shutil.rmtree(p, ignore_errors=True)  # not complete (cannot happen with the rename protocol)
                    continue
                r = read_episode_meta(p)
                results[int(r["seed"])] = {**r, "kept": True}
        return results


# --- the seed plan ------------------------------------------------------------------------------------------------


@dataclass
class SeedPlan:
    """Which seed to try next and which episodes the dataset holds, independent of worker count and order.

    `done` maps seed -> result (with "kept"); `in_flight` holds the seeds being recorded.
    """

    seed0: int
    target: int
    max_tries: int
    done: dict[int, dict] = field(default_factory=dict)
    in_flight: set[int] = field(default_factory=set)

    def frontier(self) -> int:
        """The lowest seed (>= seed0) without a result: every seed below it is resolved."""
        s = self.seed0
        while s in self.done:
            s += 1
        return s

    def resolved(self) -> list[dict]:
        return [self.done[s] for s in range(self.seed0, self.frontier())]

    def kept_prefix(self) -> list[dict]:
        """The dataset's episodes: the first `target` kept seeds of the resolved prefix, in seed order."""
        return [r for r in self.resolved() if r["kept"]][: self.target]

    def finished(self) -> bool:
        return len(self.kept_prefix()) >= self.target

    def kept_anywhere(self) -> int:
        return sum(1 for s, r in self.done.items() if r["kept"] and s >= self.seed0)

    def tried(self) -> int:
        return sum(1 for s in self.done if s >= self.seed0)

    def capped(self) -> bool:
        return not self.finished() and not self.in_flight and self.tried() >= self.max_tries

    def next_seed(self) -> int | None:
        """The seed to dispatch now, or None (enough kept or in flight, or the try cap is reached)."""
        if self.finished():
            return None
        # Every in-flight seed might be kept: do not start more than could still be needed.
        if len(self.in_flight) >= self.target - min(self.kept_anywhere(), self.target):
            return None
        if self.tried() + len(self.in_flight) >= self.max_tries:
            return None
        s = self.seed0
        while s in self.done or s in self.in_flight:
            s += 1
        return s

    def start(self, seed: int) -> None:
        self.in_flight.add(seed)

    def finish(self, seed: int, result: dict) -> None:
        self.in_flight.discard(seed)
        self.done[seed] = result

    def abandon(self, seed: int) -> None:
        self.in_flight.discard(seed)

    def sidecar_tried(self) -> list[dict]:
        """Resolved results up to (not including) the first kept seed that is not in the dataset."""
        out, kept = [], 0
        for r in self.resolved():
            if r["kept"]:
                if kept >= self.target:
                    break
                kept += 1
            out.append(r)
        return out


# --- merging --------------------------------------------------------------------------------------------------------


@contextlib.contextmanager
def _quiet_aggregate():
    """aggregate_datasets draws its own tqdm bar per call, and FFmpeg logs every video it concatenates; keep
    our progress bar the only output."""
    import av
    from lerobot.datasets import aggregate

    av.logging.set_level(av.logging.ERROR)
    av.logging.set_libav_level(av.logging.ERROR)  # FFmpeg's own logger, which upstream restores after its calls
    saved = aggregate.tqdm
    aggregate.tqdm = types.SimpleNamespace(tqdm=lambda it, **kw: it)
    try:
        yield aggregate.aggregate_datasets
    finally:
        aggregate.tqdm = saved


def _exchange(a: Path, b: Path) -> bool:
    """Atomically swap two directories (Linux renameat2 RENAME_EXCHANGE); False where unsupported."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    at_fdcwd, rename_exchange = -100, 2
    return fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0


def aggregate_into(sources: list[Path], repo_id: str, dest: Path) -> None:
    """Merge finalized datasets `sources` (in order) into a new dataset at `dest` (must not exist)."""
    if not sources:
        raise ValueError("nothing to merge")
    missing = [str(s) for s in sources if not dataset_exists(s)]
    if missing:  # LeRobotDatasetMetadata would fall back to a Hub download: say what is wrong instead
        raise JuicerDataError(f"cannot merge: no finalized dataset at {', '.join(missing)}")
    with _quiet_aggregate() as aggregate_datasets:
        aggregate_datasets(repo_ids=[repo_id] * len(sources), aggr_repo_id=repo_id,
                           roots=[Path(s) for s in sources], aggr_root=Path(dest))


def merge_datasets(sources: list[Path], repo_id: str, dest: Path) -> Path:
    """Merge `sources` into a new dataset at `dest`, all-or-nothing (built next to it, then renamed)."""
    dest = Path(dest).absolute()
    if dest.exists():
        raise JuicerDataError(f"output {dest} already exists; choose another --root or delete it")
    tmp = dest.parent / f".{dest.name}.merge-tmp-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        aggregate_into(sources, repo_id, tmp)
        _normal_permissions(tmp)
        fsync_dir(tmp)
        os.rename(tmp, dest)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return dest


def _normal_permissions(root: Path) -> None:
    """Upstream writes concatenated videos through 0600 temp files; give them the usual umask-based mode."""
    umask = os.umask(0)
    os.umask(umask)
    for p in root.rglob("*"):
        if p.is_file():
            with contextlib.suppress(OSError):
                p.chmod(0o666 & ~umask)


def publish(work: WorkDir, repo_id: str, sidecar: dict, new_shards: list[Path], sidecar_name: str = SIDECAR) -> None:
    """Make ROOT = ROOT (if any) + `new_shards` with `sidecar`, atomically as seen by readers of ROOT.

    With no new shard, only the sidecar is replaced (one atomic file replace).
    """
    root = work.root
    work.recover()  # an earlier publish cut short (e.g. by Ctrl-C) must not lose ROOT's episodes
    if not new_shards:
        if dataset_exists(root):
            write_sidecar(root, sidecar, sidecar_name)
        return
    nxt, old, marker = work.publish / "next", work.publish / "old", work.publish / "next.complete"
    work.publish.mkdir(parents=True, exist_ok=True)
    for p in (nxt, old):
        shutil.rmtree(p, ignore_errors=True)
    marker.unlink(missing_ok=True)
    sources = ([root] if dataset_exists(root) else []) + list(new_shards)
    aggregate_into(sources, repo_id, nxt)
    _normal_permissions(nxt)
    write_sidecar(nxt, sidecar, sidecar_name)
    fsync_dir(nxt / "meta")
    marker.write_text("complete\n")
    fsync_dir(work.publish)
    if root.exists():
        if _exchange(nxt, root):  # one atomic step: ROOT is the new version, publish/next the old one
            os.rename(nxt, old)
        else:  # two renames; `recover()` completes them if a kill falls in between
            os.rename(root, old)
            os.rename(nxt, root)
    else:
        os.rename(nxt, root)
    fsync_dir(root.parent)
    marker.unlink(missing_ok=True)
    shutil.rmtree(old, ignore_errors=True)
    for shard in new_shards:  # now in ROOT
        shutil.rmtree(shard, ignore_errors=True)
